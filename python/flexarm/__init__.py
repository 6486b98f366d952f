"""flexarm from Python: finite element models of flexible robot arms under
the pinned-free and clamped-free joint conditions.

    >>> import flexarm
    >>> s = flexarm.Scenario.default().with_(**{"payload.mass": 0.1})
    >>> modes = flexarm.modes(s)["clamped_free"]
    >>> r = flexarm.run(s, bc="clamped-free")["clamped_free"]
    >>> r["y3"]            # numpy array, m
    >>> r.to_pandas()      # a DataFrame with the CSV's columns (needs pandas)

Units are SI throughout (m, s, rad, N m, J, Hz). Everything runs in the
same Rust core as the `flexarm` command; results equal its CSV exactly.
"""

from __future__ import annotations

import io
import numbers
from typing import Any, Dict, Iterable, List, Mapping, NamedTuple, Optional, Sequence, Tuple, Union

from . import _flexarm

__all__ = [
    "Scenario",
    "ConfigError",
    "ModelError",
    "Columns",
    "Modes",
    "StateSpace",
    "modes",
    "run",
    "statespace",
    "fmu",
    "lqr",
    "kalman",
    "shaper",
    "locus",
    "fit",
    "FitResult",
    "sweep",
    "__version__",
]

__version__: str = _flexarm.version()

ConfigError = _flexarm.ConfigError
"""A scenario that is not valid. ``.key`` is the scenario key at fault (or None)."""
ConfigError.key = property(lambda self: self.args[1] if len(self.args) > 1 else None)
ConfigError.__str__ = lambda self: str(self.args[0]) if self.args else ""

ModelError = _flexarm.ModelError
"""A model that cannot be built or run."""


def _toml_value(value: Any) -> str:
    """A Python value as the TOML text ``--set`` takes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        # An inline table, its keys quoted (any string is a key so).
        return "{" + ", ".join(f"{_toml_value(str(k))} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"{value!r}: a bool, number, string, or a list or dict of them")


class Scenario:
    """A validated scenario (the TOML keys of ``flexarm``'s scenario files).

    Build one with :meth:`default`, :meth:`from_toml` or :meth:`from_str`,
    and change keys with :meth:`with_`. Invalid values raise
    :class:`ConfigError` naming the key and the allowed range.
    """

    __slots__ = ("_inner",)

    def __init__(self, inner: "_flexarm.Scenario"):
        self._inner = inner

    @staticmethod
    def default() -> "Scenario":
        """The built-in default scenario: the three-link lab arm."""
        return Scenario(_flexarm.Scenario.default())

    @staticmethod
    def from_toml(path: "str | Any") -> "Scenario":
        """Reads a scenario file, as ``flexarm --config FILE`` does."""
        return Scenario(_flexarm.Scenario.from_toml(str(path)))

    @staticmethod
    def from_str(text: str, source: str = "<string>") -> "Scenario":
        """Scenario TOML from a string; ``source`` names it in messages."""
        return Scenario(_flexarm.Scenario.from_str(text, source))

    def with_(self, **keys: Any) -> "Scenario":
        """The same scenario with keys changed, as ``--set KEY=VALUE``:
        ``s.with_(**{"payload.mass": 0.1, "link.2.elements": 16})``; a dict
        is an inline table, a list of dicts an array of tables
        (``{"control.sensor": [{"kind": "encoder", "joint": 1}]}``)."""
        return Scenario(self._inner.with_overrides([f"{k}={_toml_value(v)}" for k, v in keys.items()]))

    name = property(lambda self: self._inner.name, doc="Its title.")
    source = property(lambda self: self._inner.source, doc="Where it came from, with its overrides.")
    joints = property(lambda self: self._inner.joints, doc="Number of joints (= links).")
    duration = property(lambda self: self._inner.duration, doc="Simulated time, s.")
    sample_interval = property(lambda self: self._inner.sample_interval, doc="Sample interval, s.")
    samples = property(lambda self: self._inner.samples, doc="Samples of a run, t = 0 included.")

    @staticmethod
    def example(name: str) -> "Scenario":
        """A scenario shipped with flexarm: ``"default"``, ``"single-link"``,
        ``"nonlinear-move"``, ``"large-deflection"``, ``"paper-tables"``."""
        return Scenario(_flexarm.Scenario.example(name))

    @staticmethod
    def from_dict(tables: Mapping[str, Any], source: str = "<dict>") -> "Scenario":
        """A scenario from the file's tables as dicts and lists (as
        :meth:`to_dict` gives them), checked as a file is."""
        return Scenario(_flexarm.Scenario.from_dict(tables, source))

    def to_dict(self) -> Dict[str, Any]:
        """The scenario's tables as dicts and lists: the keys its file sets,
        overrides applied (a key not set keeps its default)."""
        return self._inner.to_dict()

    def to_toml(self) -> str:
        """The scenario as a TOML file, overrides applied: ``flexarm run
        --config`` reads it back to the same scenario."""
        return self._inner.to_toml()

    def __getitem__(self, key: str) -> Any:
        """A key's value as the file sets it, ``s["payload.mass"]`` or
        ``s["link.2.length"]`` (``link[2].length`` too; array tables are
        1-based). A key the scenario does not set raises KeyError (its
        default applies: ``flexarm check`` prints the effective values)."""
        import re

        node: Any = self.to_dict()
        path = re.sub(r"\[(\d+)\]", r".\1", key).split(".")
        for i, part in enumerate(path):
            if isinstance(node, list) and part.isdigit() and 1 <= int(part) <= len(node):
                node = node[int(part) - 1]
            elif isinstance(node, dict) and part in node:
                node = node[part]
            else:
                where = ".".join(path[:i]) or "the scenario"
                raise KeyError(f"{key}: {where} sets no {part!r} (a key not set keeps its default)")
        return node

    def __eq__(self, other: object) -> bool:
        """Equal when their tables are (where they came from aside)."""
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return repr(self._inner)

    def __reduce__(self):
        return (Scenario, (self._inner,))


class Columns(dict):
    """One condition's run: numpy arrays keyed by the CSV column names, in
    the CSV's order (``t``, ``theta1``, ..., ``energy``), with each
    column's unit and description from the output schema (``units``,
    ``descriptions``) and the sample times as ``time``."""

    condition: Optional[str] = None
    summary: Dict[str, Any] = {}
    """The condition's entry of ``summary.json``, as ``flexarm run`` writes it:
    ``modes``, ``joints`` (per joint its peaks, spectrum peaks, decay and
    settling), and where they apply ``integration``, ``control`` (the loop's
    stability, peak and RMS torque, time saturated, control energy),
    ``residual`` and ``warnings``."""

    @property
    def time(self):
        """The sample times, s (the ``t`` column)."""
        return self["t"]

    @property
    def units(self) -> Dict[str, str]:
        """Each column's SI unit (``"rad"``, ``"m/s^2"``, ``"N m"``, ...)."""
        schema = self._schema()
        return {c: schema[c][0] for c in self if c in schema}

    @property
    def descriptions(self) -> Dict[str, str]:
        """What each column is, in words."""
        schema = self._schema()
        return {c: schema[c][1] for c in self if c in schema}

    def _schema(self) -> Dict[str, Tuple[str, str]]:
        """The output schema with this run's sensor columns (``sensor1``,
        ``sensor1_clean``, ...: their unit is their kind's, named in the
        summary's ``control.sensors``)."""
        schema = dict(_schema())
        for s in (self.summary.get("control") or {}).get("sensors", []):
            what = f"{s['kind']} sensor on joint {s['joint']}"
            schema[s["column"]] = (s["unit"], f"the {what}: the reading the controller got (noise, quantisation and delay included)")
            schema[s["clean"]] = (s["unit"], f"the {what}: what it measured at the tick, before its noise, quantisation and delay")
        return schema

    def to_pandas(self):
        """A pandas DataFrame with the CSV's columns (needs pandas)."""
        pandas = _extra("pandas", "pandas", "Columns.to_pandas")
        return pandas.DataFrame(dict(self))

    def to_xarray(self):
        """An xarray Dataset over the time coordinate ``t``, each column's
        ``units`` and ``description`` in its attributes (needs xarray)."""
        xarray = _extra("xarray", "xarray", "Columns.to_xarray")
        units, what = self.units, self.descriptions
        data = {
            c: ("t", v, {"units": units.get(c, ""), "description": what.get(c, "")})
            for c, v in self.items()
            if c != "t"
        }
        coords = {"t": ("t", self["t"], {"units": "s", "description": "sample time"})}
        return xarray.Dataset(data, coords=coords, attrs={"condition": self.condition or ""})

    def _span(self) -> str:
        t = self.get("t")
        if t is None or len(t) == 0:
            return "no samples"
        return f"{len(t)} samples, t = {t[0]:g} to {t[-1]:g} s"

    def __repr__(self) -> str:
        names = list(self)
        shown = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
        return f"Columns({self.condition or 'run'}: {self._span()}; {len(names)} columns: {shown})"

    def _repr_html_(self) -> str:
        import html

        units, what = self.units, self.descriptions
        rows = "".join(
            f"<tr><td><code>{html.escape(c)}</code></td><td>{html.escape(units.get(c, ''))}</td>"
            f"<td>{float(v.min()):.6g}</td><td>{float(v.max()):.6g}</td><td>{html.escape(what.get(c, ''))}</td></tr>"
            for c, v in self.items()
            if len(v)
        )
        head = html.escape(f"{self.condition or 'run'}: {self._span()}")
        return (
            f"<p><b>{head}</b></p><table><tr><th>column</th><th>unit</th><th>min</th><th>max</th>"
            f"<th>what</th></tr>{rows}</table>"
        )


_SCHEMA: Optional[Dict[str, Tuple[str, str]]] = None


def _schema() -> Dict[str, Tuple[str, str]]:
    global _SCHEMA
    if _SCHEMA is None:
        _SCHEMA = {k: tuple(v) for k, v in _flexarm.columns_schema().items()}
    return _SCHEMA


def _columns(condition: str, run: Tuple[Mapping[str, Any], str]) -> Columns:
    import json

    arrays, summary = run
    c = Columns(arrays)
    c.condition = condition.replace("_", "-")
    c.summary = json.loads(summary)
    return c


class StateSpace(NamedTuple):
    """``x' = A x + B u``, ``y = C x + D u`` with ``x = [q; q']``, the joint
    torques as inputs and the CSV's joint columns as outputs."""

    a: Any
    b: Any
    c: Any
    d: Any
    states: List[str]
    inputs: List[str]
    outputs: List[str]

    def to_control(self):
        """python-control's ``StateSpace`` (needs the ``control`` package)."""
        control = _extra("control", "control", "StateSpace.to_control")
        return control.ss(self.a, self.b, self.c, self.d, states=self.states, inputs=self.inputs, outputs=self.outputs)


_CONDITIONS = ("both", "all", "pinned-free", "clamped-free", "servo")


def _as_scenario(scenario: Any) -> "Scenario":
    """A Scenario, or a path to a scenario file read as one."""
    import os

    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return Scenario.from_toml(scenario)
    raise TypeError(
        f"expected a flexarm.Scenario or the path of a scenario file, got {type(scenario).__name__}"
    )


def _as_bc(bc: Any) -> str:
    if not isinstance(bc, str):
        raise TypeError(f"bc must be one of {', '.join(repr(c) for c in _CONDITIONS)}, got {type(bc).__name__} {bc!r}")
    return bc


def modes(scenario: Scenario, bc: str = "both") -> Dict[str, "Modes"]:
    """The modes of the conditions ``bc`` (``"both"``, ``"all"`` or one of
    ``"pinned-free"``, ``"servo"``, ``"clamped-free"``):
    ``{"pinned_free": [...], "clamped_free": [...]}``,
    each mode a dict of ``frequency_hz`` (the undamped natural frequency,
    of the stiffness and mass alone), and of the mode's pole ``s`` (an
    eigenvalue of the state matrix ``statespace`` gives) ``damping_ratio``
    (``-Re s/|s|``) and ``damped_frequency_hz`` (``Im s/2pi``, the
    frequency a free vibration shows). So ``s = -zeta wn + i wd`` with
    ``wd = 2pi damped_frequency_hz`` and ``wn = wd/sqrt(1 - zeta^2) = |s|``;
    ``|s|`` equals ``2pi frequency_hz`` only where the damping is
    proportional: the hub friction is not, and moves ``|s|`` of the default
    arm's pinned-free modes by up to 0.5 %. Also ``rigid``, ``retained``,
    ``time_constants_s`` (an overdamped mode's two real poles as ``-1/s``,
    slower first, its ``damping_ratio`` then 1; else None) and ``shape``
    (``(x, y)`` arrays along the arm, m and normalised, for the first
    flexible modes of the finite element model; else None)."""
    return {k: Modes(v) for k, v in _flexarm.modes(_as_scenario(scenario)._inner, _as_bc(bc)).items()}


class Modes(list):
    """One condition's modes (a list of dicts, see :func:`modes`)."""

    def to_pandas(self):
        """A DataFrame, a row per mode: ``frequency_hz``, ``damping_ratio``,
        ``damped_frequency_hz``, ``rigid``, ``retained`` and the two time
        constants of an overdamped mode (NaN for the others); the shapes
        are left out (needs pandas)."""
        pandas = _extra("pandas", "pandas", "Modes.to_pandas")
        rows = []
        for m in self:
            tc = m.get("time_constants_s") or [float("nan"), float("nan")]
            rows.append(
                {
                    "frequency_hz": m["frequency_hz"],
                    "damping_ratio": m["damping_ratio"],
                    "damped_frequency_hz": m["damped_frequency_hz"],
                    "rigid": m["rigid"],
                    "retained": m["retained"],
                    "time_constant_slow_s": tc[0],
                    "time_constant_fast_s": tc[1],
                }
            )
        return pandas.DataFrame(rows)


def _input_table(inputs: Any, name: str = "inputs") -> Tuple[List[float], List[List[float]]]:
    """``(times, columns)`` of a table: a DataFrame or a mapping whose
    first column is the time (s), then one column per joint; or a 2-D
    array of rows ``[t, x1, ..., xN]``."""
    import numpy as np

    if hasattr(inputs, "columns") and hasattr(inputs, "to_numpy"):  # a DataFrame
        table = inputs.to_numpy(dtype=float)
    elif isinstance(inputs, Mapping):
        table = np.column_stack([np.asarray(v, dtype=float) for v in inputs.values()])
    else:
        table = np.asarray(inputs, dtype=float)
    if table.ndim != 2 or table.shape[1] < 2:
        raise ValueError(f"{name}: a table of a time column then one column per joint")
    return [float(t) for t in table[:, 0]], [[float(x) for x in table[:, j]] for j in range(1, table.shape[1])]


def run(
    scenario: Scenario,
    bc: str = "both",
    controller: Optional[Any] = None,
    inputs: Optional[Any] = None,
    commands: Optional[Any] = None,
) -> Dict[str, Columns]:
    """Runs the scenario: per condition (``pinned_free``, ``clamped_free``)
    its :class:`Columns`. ``bc``: ``"both"``, ``"all"``, ``"pinned-free"``,
    ``"servo"`` or ``"clamped-free"``. The GIL is released while the model runs.

    ``inputs``: joint torques to add, as a table (a DataFrame or a mapping
    whose first column is the time in s, then one column per joint in N m,
    or a 2-D array of such rows), interpolated and held at each sample as
    ``[[input]] kind = "csv"`` plays a file, up to the run's end.

    ``commands``: the joint servos' commanded angles (rad), a table of the
    same form, as ``[[input]] kind = "csv", signal = "command"`` plays a
    file: on the servo condition each adds ``kp θc + kd θc'`` (``θc'`` the
    slope between rows), the torque a servo following ``θc`` adds. Only
    ``bc="servo"`` has servos to command; the others refuse it.

    ``scenario`` may be a path to a scenario file. ``controller``: a callable
    ``f(t, readings) -> torques`` run in the loop (of the linear model, or
    of the nonlinear model on pinned-free and servo) at each tick (``t`` in s, ``readings`` a numpy
    array of the scenario's ``[[control.sensor]]`` readings, or, where none
    is listed, every joint's angle then every joint's rate; one torque per
    joint in N m). The scenario's ``[control]`` table gives its rate,
    sensors, noise, limits and seed (every sample, ideal sensors and no
    limits where it has none), and replaces its law. An exception in
    ``f`` stops the run with a ModelError. Cost: one Python call per tick,
    about 1 us plus the function's own time (10 s at 1 kHz: 0.11 s with
    a function that returns a constant, 0.2 s with a PD written in Python).

    Memory: the arrays returned, 8 bytes per sample of each column (about
    280 MB per condition and million samples of a three-joint arm), asked
    of the allocator before the run starts: a run that cannot be held
    raises MemoryError then (``flexarm run`` on the command line streams
    any run to files instead)."""
    if controller is not None and not callable(controller):
        raise TypeError(f"controller must be a callable f(t, readings) -> torques, got {type(controller).__name__}")
    table = None if inputs is None else _input_table(inputs)
    command = None if commands is None else _input_table(commands, "commands")
    runs = _flexarm.run(_as_scenario(scenario)._inner, _as_bc(bc), controller, table, command)
    return {k: _columns(k, v) for k, v in runs.items()}


def statespace(scenario: Scenario, bc: str) -> StateSpace:
    """The physical state space of one condition of a linear scenario:
    ``x = [q; q']`` over every coordinate of the mesh, the joint torques
    as inputs, the CSV's joint columns as outputs.

    Its poles (``eig(a)``) are those of :func:`modes` (each mode's complex
    pair, or its two real poles; a rigid mode's rotation at 0 and its rate
    decaying by the hub friction, a real pole below 0) and, on
    clamped-free, two more per joint: the held joints' angle and rate
    states follow the servo reference model ``R theta'' + b theta' = u``
    (docs/physics.md §2.2 and the ``sim`` module), so each joint adds a
    pole at 0 and one at ``-b/R``, with ``b`` the hub friction reflected to
    the link side (``N^2 motor_damping + shaft_damping``) and ``R`` the
    joint's reference inertia. They are not vibration modes, so
    :func:`modes` does not list them; with no hub friction both sit at 0.
    A mode's pole is ``s = -zeta wn + i wd`` from its ``damping_ratio``
    and ``damped_frequency_hz`` (see :func:`modes`)."""
    return StateSpace(*_flexarm.statespace(_as_scenario(scenario)._inner, _as_bc(bc)))


def fmu(scenario: Scenario, bc: str, path: "str | Any") -> Dict[str, List[str]]:
    """Writes the FMI 2.0 co-simulation unit (``.fmu``) of one condition of
    ``scenario`` to ``path``, as ``flexarm fmu`` does, and returns its
    variable names (``inputs``, ``outputs``, ``parameters``). The unit
    carries flexarm's FMU library (``libflexarm_fmi2.so`` on Linux), looked
    for at ``$FLEXARM_FMU_LIBRARY``, beside this package, and beside the
    ``flexarm`` program (``$FLEXARM_BIN``, or ``flexarm`` on PATH); a source
    checkout builds it with ``cargo build --release -p flexarm-fmi2``."""
    import os
    import shutil
    from pathlib import Path

    dirs = [Path(__file__).resolve().parent]
    for exe in (os.environ.get("FLEXARM_BIN"), shutil.which("flexarm")):
        if exe:
            dirs.append(Path(exe).resolve().parent)
    # A source checkout: the package's folder is python/flexarm.
    dirs.append(Path(__file__).resolve().parents[2] / "target" / "release")
    scenario = _as_scenario(scenario)
    inputs, outputs, parameters = _flexarm.fmu(scenario._inner, _as_bc(bc), str(path), [str(d) for d in dirs])
    return {"inputs": inputs, "outputs": outputs, "parameters": parameters}


def lqr(
    scenario: Scenario,
    bc: str,
    q_angle: float = 100.0,
    q_rate: float = 1.0,
    q_modes: float = 100.0,
    r: float = 1.0,
    rate_hz: Optional[float] = None,
    max_frequency_hz: Optional[float] = None,
) -> Dict[str, Any]:
    """The LQR state feedback ``u = -K x`` of ``flexarm design lqr`` on one
    condition's design model (its joint coordinates and retained modes up
    to ``max_frequency_hz``, default the Nyquist frequency): continuous, or
    discrete at ``rate_hz`` (a whole number of sample intervals). Weights:
    ``Q = q_angle C_theta' C_theta + q_rate (rates) + q_modes`` on the
    flexible modes' states, ``R = r I``. Returns ``k``, ``a``, ``b``, ``q``,
    ``r``, ``riccati`` (numpy arrays), ``poles`` (closed loop, complex),
    ``states``, ``inputs`` and ``rate_hz``: python-control's
    ``lqr(a, b, q, r)`` (or ``dlqr``) gives the same ``k``."""
    return _flexarm.lqr(
        _as_scenario(scenario)._inner,
        _as_bc(bc),
        float(q_angle),
        float(q_rate),
        float(q_modes),
        float(r),
        None if rate_hz is None else float(rate_hz),
        None if max_frequency_hz is None else float(max_frequency_hz),
    )


def kalman(
    scenario: Scenario,
    bc: str,
    sensors: Mapping[str, float],
    torque_noise: float = 0.01,
    rate_hz: Optional[float] = None,
    max_frequency_hz: Optional[float] = None,
) -> Dict[str, Any]:
    """The steady-state Kalman filter of ``flexarm design kalman``:
    ``sensors`` maps output columns (``statespace(...).outputs``) to their
    noise standard deviations, white torque noise of ``torque_noise`` N m
    on every joint enters through B; continuous, or discrete at ``rate_hz``
    (the predictor gain). Returns ``l``, ``a``, ``g``, ``c``, ``qn``,
    ``rn``, ``riccati``, ``poles``, ``states``, ``outputs``, ``rate_hz``:
    python-control's ``lqe(a, g, c, qn, rn)`` (or ``dlqe``) gives ``l``."""
    if not isinstance(sensors, Mapping):
        raise TypeError("kalman: sensors maps output columns to noise standard deviations, e.g. {\"theta1\": 1e-3}")
    return _flexarm.kalman(
        _as_scenario(scenario)._inner,
        _as_bc(bc),
        [(str(k), float(v)) for k, v in sensors.items()],
        float(torque_noise),
        None if rate_hz is None else float(rate_hz),
        None if max_frequency_hz is None else float(max_frequency_hz),
    )


def shaper(scenario: Scenario, bc: str, kind: str = "zv", modes: int = 1, tolerance: float = 0.05) -> Dict[str, Any]:
    """The input shaper of ``flexarm design shaper``: ``kind`` ``"zv"``,
    ``"zvd"`` or ``"ei"`` (``tolerance``: EI's residual vibration at the
    design frequency) on the first ``modes`` flexible modes of one
    condition, convolved. Returns ``impulses`` (an array of ``(time s,
    amplitude)`` rows, amplitudes summing to 1) and ``duration_s``."""
    import numpy as np

    impulses, duration = _flexarm.shaper(_as_scenario(scenario)._inner, _as_bc(bc), str(kind), int(modes), float(tolerance))
    return {"impulses": np.array(impulses, dtype=float).reshape(-1, 2), "duration_s": duration}


def locus(
    scenario: Scenario,
    gains: Optional[Sequence[float]] = None,
    kd: Optional[float] = None,
    kd_ratio: Optional[float] = None,
) -> Dict[str, Any]:
    """The root locus of the servo condition (as ``flexarm locus``): every
    joint's servo at each gain of ``gains`` (N m/rad; the default range
    spanning pinned-free to clamped-free when None), the rate gain ``kd``
    fixed or ``kd_ratio`` of the rigid servo modes (default ratio 0.7).
    Returns ``kp``, ``kd``, per gain the poles as lists of ``re``/``im``
    arrays, ``frequency_hz`` and ``damping_ratio`` (gains x modes) and the
    limits ``pinned_free``/``clamped_free`` as ``(re, im)``."""
    return _flexarm.locus(_as_scenario(scenario)._inner, None if gains is None else [float(g) for g in gains], kd, kd_ratio)


class FitResult:
    """The result of :func:`fit`, with the fields of scipy's
    ``least_squares`` result where they apply (``x``, ``cost``, ``nfev``,
    ``nit``, ``success``, ``message``) and the statistics at the optimum.

    ``keys``, ``units``, ``start``, ``x``: per free key (and ``"offset"``,
    s, last where it was estimated). ``std_errors``, ``intervals``
    (``(low, high)`` rows, 95 %) and ``correlation``: NaN where a key is not
    identifiable (``identifiable`` False; its ``x`` is then its start
    value). ``residual_rms``: per signal, in its unit. ``scenario``: the
    scenario with the identified estimates in place. ``interrupted``: Ctrl-C
    ended it (the best estimate so far, without intervals).
    """

    def __init__(self, report: Dict[str, Any], scenario: "Scenario"):
        import numpy as np

        est = report["estimates"]
        nan = float("nan")
        self.keys: List[str] = [e["key"] for e in est]
        self.units: List[str] = [e["unit"] for e in est]
        self.start = np.array([e["start"] for e in est], dtype=float)
        self.x = np.array([e["value"] for e in est], dtype=float)
        self.std_errors = np.array([nan if e["std_error"] is None else e["std_error"] for e in est], dtype=float)
        self.intervals = np.array(
            [[nan, nan] if e["interval_95"] is None else list(e["interval_95"]) for e in est], dtype=float
        ).reshape(-1, 2)
        self.identifiable = np.array([bool(e["identifiable"]) for e in est], dtype=bool)
        self.correlation = np.array(
            [[nan if c is None else c for c in row] for row in report["correlation"]], dtype=float
        ).reshape(len(est), len(est))
        self.residual_rms: Dict[str, float] = {name: rms for name, rms in report["residual_rms"]}
        self.residuals: int = report["residuals"]
        self.cost: float = 0.5 * report["cost"]
        self.nfev: int = report["evaluations"]
        self.nit: int = report["iterations"]
        self.interrupted: bool = report["interrupted"]
        self.success: bool = not self.interrupted and report["message"].startswith("converged")
        self.message: str = report["message"]
        self.warnings: List[str] = list(report["warnings"])
        self.condition: str = report["bc"]
        self.scenario = scenario

    def to_pandas(self):
        """The estimates as a DataFrame, a row per key (needs pandas)."""
        pandas = _extra("pandas", "pandas", "FitResult.to_pandas")
        return pandas.DataFrame(
            {
                "key": self.keys,
                "unit": self.units,
                "start": self.start,
                "estimate": self.x,
                "std_error": self.std_errors,
                "low_95": self.intervals[:, 0],
                "high_95": self.intervals[:, 1],
                "identifiable": self.identifiable,
            }
        ).set_index("key")

    def __repr__(self) -> str:
        rows = ", ".join(
            f"{k}={v:.6g}" + (f"\u00b1{1.96 * e:.2g}" if e == e else " (not identifiable)")
            for k, v, e in zip(self.keys, self.x, self.std_errors)
        )
        return f"FitResult({self.condition}: {rows}; {self.nfev} simulations; {self.message})"


def fit(
    scenario: Scenario,
    data: Any = None,
    free: Sequence[str] = (),
    signals: Optional[Sequence[str]] = None,
    bc: str = "clamped-free",
    offset: Union[float, str] = 0.0,
    frequencies: Optional[Sequence[float]] = None,
    damping_ratios: Optional[Sequence[float]] = None,
) -> FitResult:
    """Estimates the scenario keys ``free`` from measured data, as
    ``flexarm fit`` does: nonlinear least squares (MINPACK's
    Levenberg-Marquardt) of the simulated response to the measured one,
    within the bounds the config checks.

    ``data``: a DataFrame, a mapping of columns, or a path to a CSV file;
    the first column is the time (``t`` or ``time``, s), then the measured
    signals named as :func:`run`'s columns (``y3``, ``theta1``, ...) and
    optionally the measured input as ``input_torque1..N`` (N m) or
    ``command_angle1..N`` (rad, ``bc="servo"``), which drives the
    simulation. ``signals``: the columns to fit (default: every column
    that is a run output). ``offset``: the measured signals' time offset
    (s; simulated at ``t - offset``), or ``"estimate"``. Or, instead of
    ``data``, ``frequencies``: the measured natural frequencies (Hz) of the
    lowest flexible modes, with ``damping_ratios`` if known.

    Returns a :class:`FitResult`. The GIL is released while it runs;
    Ctrl-C ends it with the best estimate so far (``interrupted``)."""
    import os

    if isinstance(free, str):
        free = [k.strip() for k in free.split(",")]
    keys = [str(k) for k in free]
    if isinstance(signals, str):
        signals = [c.strip() for c in signals.split(",")]
    names = [] if signals is None else [str(c) for c in signals]
    if offset == "estimate":
        shift = None
    elif isinstance(offset, str) or not isinstance(offset, numbers.Real):
        raise TypeError(f"fit: offset is a time in s or \"estimate\", got {offset!r}")
    else:
        shift = float(offset)
    path = table = None
    if isinstance(data, (str, os.PathLike)):
        path = os.fspath(data)
    elif data is not None:
        import numpy as np

        if hasattr(data, "columns") and hasattr(data, "to_numpy"):  # a DataFrame
            header = [str(c) for c in data.columns]
            values = data.to_numpy(dtype=float)
            columns = [[float(x) for x in values[:, j]] for j in range(values.shape[1])]
        elif isinstance(data, Mapping):
            header = [str(c) for c in data]
            columns = [[float(x) for x in np.asarray(v, dtype=float)] for v in data.values()]
        else:
            raise TypeError("fit: data is a DataFrame, a mapping of columns or a CSV path")
        table = (header, columns)
    report, fitted = _flexarm.fit(
        _as_scenario(scenario)._inner,
        _as_bc(bc),
        keys,
        path,
        table,
        names,
        shift,
        None if frequencies is None else [float(f) for f in frequencies],
        None if damping_ratios is None else [float(z) for z in damping_ratios],
    )
    import json

    return FitResult(json.loads(report), Scenario(fitted))


# A range (START, STOP, COUNT) as a tuple or "START:STOP:COUNT", or the
# values themselves as a list or numpy array.
VarySpec = Union[str, Tuple[float, float, int], Sequence[float]]


def _extra(module: str, extra: str, what: str):
    """Imports an optional dependency, or says which extra installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            f"{what} needs {module}: pip install {module} (or pip install 'flexarm[{extra}]')", name=module
        ) from e


def _number(key: str, x: Any) -> str:
    """A value as the sweep's text reads it: numpy scalars included, by
    their float value (numpy 2 writes ``np.float64(0.5)`` as its repr)."""
    if isinstance(x, (bool, str)) or not isinstance(x, numbers.Real):
        raise TypeError(f"sweep: {key}: {x!r} is not a number")
    return repr(float(x))


def _vary_args(vary: Mapping[str, VarySpec]) -> List[str]:
    if not isinstance(vary, Mapping):
        raise TypeError("sweep: vary must be a mapping of scenario keys to values, e.g. {\"payload.mass\": [0.0, 0.1]}")
    out = []
    for key, spec in vary.items():
        if isinstance(spec, str):
            out.append(f"{key}={spec}")
        elif isinstance(spec, tuple):
            # A range: (START, STOP, COUNT).
            if len(spec) != 3:
                raise TypeError(
                    f"sweep: {key}: a tuple is a range (START, STOP, COUNT); give the values as a list"
                )
            start, stop, count = spec
            if isinstance(count, bool) or not isinstance(count, numbers.Integral):
                raise TypeError(f"sweep: {key}: COUNT {count!r} is not a whole number")
            out.append(f"{key}={_number(key, start)}:{_number(key, stop)}:{int(count)}")
        else:
            # The values themselves: a list, a numpy array, any iterable.
            try:
                values = list(spec)
            except TypeError:
                raise TypeError(
                    f"sweep: {key}: {spec!r} is neither a range (START, STOP, COUNT), a \"START:STOP:COUNT\" text, nor a list of values"
                ) from None
            if not values:
                raise ValueError(f"sweep: {key}: no values")
            out.append(f"{key}=" + ",".join(_number(key, v) for v in values))
    return out


def _rows(args):
    """One task of a distributed sweep (runs in a worker process, on one
    of its threads: one core)."""
    from . import _flexarm as native

    return native.sweep_rows(*args, threads=1)


def sweep(
    scenario: Scenario,
    vary: Mapping[str, VarySpec],
    client: Optional[Any] = None,
    tasks: Optional[int] = None,
):
    """The cartesian product of ``vary`` over the scenario: per key a range,
    ``(0, 0.2, 11)`` or ``"0:0.2:11"`` (START, STOP, COUNT), or the values
    themselves, ``[4, 8, 16]`` or a numpy array (numpy scalars accepted): one pandas DataFrame row per case, the columns of ``flexarm
    sweep``'s CSV (read as ``pandas.read_csv`` reads that file, but for the
    ``error`` column: text, empty where the case ran).

    Without ``client`` the cases run here, on every core. With a Dask
    ``client`` they are split into ``tasks`` slices (default: 4 per worker)
    mapped over the cluster's workers and gathered in order.
    """
    pandas = _extra("pandas", "pandas", "flexarm.sweep (it returns a DataFrame)")
    args = _vary_args(vary)
    inner = _as_scenario(scenario)._inner
    header, total = _flexarm.sweep_plan(inner, args)
    base = (inner.text, inner.source, inner.overrides, args)
    if client is None:
        texts = [_flexarm.sweep_rows(*base, 0, total)]
    else:
        info = client.scheduler_info().get("workers", {})
        cores = max(1, sum(w.get("nthreads", 1) for w in info.values()))
        n = max(1, min(total, tasks or 4 * cores))
        bounds = [(k * total // n, (k + 1) * total // n) for k in range(n)]
        futures = client.map(_rows, [base + b for b in bounds], pure=False)
        texts = client.gather(futures)
    csv = texts[0] + "".join(t.split("\n", 1)[1] for t in texts[1:])
    # The error column as text: empty strings where the case ran (read as
    # NaN floats otherwise when no case failed).
    df = pandas.read_csv(io.StringIO(csv))
    df["error"] = ["" if pandas.isna(e) else str(e) for e in df["error"]]
    return df
