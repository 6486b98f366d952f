"""Type stubs of ``flexarm`` (units: SI; frequencies in Hz).

No public function returns ``Any``: the designs and the modes are
TypedDicts, the tables pandas and xarray types (pandas-stubs gives them
their members under mypy; without it they are opaque to it, not ``Any``
of flexarm's making)."""

import os
from typing import (
    Any,
    Callable,
    Dict,
    List,
    Literal,
    Mapping,
    NamedTuple,
    Optional,
    Sequence,
    Tuple,
    TypedDict,
    Union,
)

import control
import numpy as np
import pandas as pd
import xarray as xr
from numpy.typing import ArrayLike, NDArray

__version__: str

# The conditions a function takes: one, or "both" (pinned-free and
# clamped-free) or "all" (with servo) where several are computed.
Condition = Literal["pinned-free", "clamped-free", "servo"]
Conditions = Literal["both", "all", "pinned-free", "clamped-free", "servo"]

PathLike = Union[str, "os.PathLike[str]"]
# A scenario value: what a TOML file holds.
TomlValue = Union[bool, int, float, str, List["TomlValue"], Dict[str, "TomlValue"]]
# A table of a time column (s) then one column per joint: a DataFrame, a
# mapping of columns, or a 2-D array of rows.
Table = Union[pd.DataFrame, Mapping[str, ArrayLike], ArrayLike]

class Peak(TypedDict):
    frequency_hz: float
    amplitude: float

class Decay(TypedDict):
    rate_per_s: float
    log_decrement: float
    damping_ratio: float
    frequency_hz: float

class JointSummary(TypedDict):
    joint: int
    peak_theta_rad: float
    peak_w_m: float
    peak_y_m: float
    peak_torque_nm: float
    y_peaks: List[Peak]
    w_peaks: List[Peak]
    y_decay: Optional[Decay]
    w_decay: Optional[Decay]
    y_settling_time_s: Optional[float]
    w_settling_time_s: Optional[float]

class SummaryMode(TypedDict):
    frequency_hz: float
    damping_ratio: float
    damped_frequency_hz: float
    rigid: bool
    retained: bool
    time_constants_s: Optional[List[float]]

class Integration(TypedDict):
    method: str
    spectral_radius: float
    frames_per_link: int
    steps: int
    rejected: int
    newton_iterations: int
    largest_step_s: float
    smallest_step_s: float
    peak_deflection_ratio: float
    frames_error_estimate: float

class SensorColumns(TypedDict):
    column: str
    clean: str
    kind: Literal["encoder", "rate", "tip", "deflection", "accelerometer", "strain", "strain_rate"]
    joint: int
    unit: str

class _ControlBase(TypedDict):
    controller: str
    rate_hz: float
    stability: Literal["stable", "marginal", "unstable", "unknown"]
    spectral_radius: Optional[float]
    peak_torque: List[float]
    rms_torque: List[float]
    time_saturated: List[float]
    control_energy: List[float]
    sensors: List[SensorColumns]

class ControlMetrics(_ControlBase, total=False):
    torque_limit: float
    peak_voltage: List[float]

class Residual(TypedDict):
    from_s: float
    w_m: List[float]

class _SummaryBase(TypedDict):
    modes: List[SummaryMode]
    joints: List[JointSummary]

class Summary(_SummaryBase, total=False):
    """A condition's entry of summary.json; the keys past ``modes`` and
    ``joints`` are there where they apply."""

    integration: Integration
    control: ControlMetrics
    residual: Residual
    warnings: List[str]

class ConfigError(ValueError):
    @property
    def key(self) -> Optional[str]:
        """The scenario key at fault, e.g. ``"link[1].length"``, or None."""

class ModelError(RuntimeError): ...

class Scenario:
    @staticmethod
    def default() -> "Scenario": ...
    @staticmethod
    def from_toml(path: PathLike) -> "Scenario": ...
    @staticmethod
    def from_str(text: str, source: str = "<string>") -> "Scenario": ...
    @staticmethod
    def example(name: str) -> "Scenario": ...
    @staticmethod
    def from_dict(tables: Mapping[str, TomlValue], source: str = "<dict>") -> "Scenario": ...
    def to_dict(self) -> Dict[str, TomlValue]: ...
    def to_toml(self) -> str: ...
    def __getitem__(self, key: str) -> TomlValue: ...
    def __eq__(self, other: object) -> bool: ...
    def with_(self, **keys: TomlValue) -> "Scenario": ...
    @property
    def name(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def joints(self) -> int: ...
    @property
    def duration(self) -> float:
        """Simulated time, s."""
    @property
    def sample_interval(self) -> float:
        """Sample interval, s."""
    @property
    def samples(self) -> int: ...

class Columns(Dict[str, NDArray[np.float64]]):
    condition: Optional[str]
    summary: Summary
    @property
    def time(self) -> NDArray[np.float64]: ...
    @property
    def units(self) -> Dict[str, str]: ...
    @property
    def descriptions(self) -> Dict[str, str]: ...
    def to_pandas(self) -> pd.DataFrame: ...
    def to_xarray(self) -> xr.Dataset: ...
    def _repr_html_(self) -> str: ...

class Mode(TypedDict):
    frequency_hz: float
    damping_ratio: float
    damped_frequency_hz: float
    rigid: bool
    retained: bool
    time_constants_s: Optional[Tuple[float, float]]
    shape: Optional[Tuple[NDArray[np.float64], NDArray[np.float64]]]

class Modes(List[Mode]):
    def to_pandas(self) -> pd.DataFrame: ...

class StateSpace(NamedTuple):
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    states: List[str]
    inputs: List[str]
    outputs: List[str]
    def to_control(self) -> control.StateSpace: ...

VarySpec = Union[str, Tuple[float, float, int], Sequence[float], NDArray[np.float64]]

class LqrDesign(TypedDict):
    k: NDArray[np.float64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    q: NDArray[np.float64]
    r: NDArray[np.float64]
    riccati: NDArray[np.float64]
    poles: NDArray[np.complex128]
    states: List[str]
    inputs: List[str]
    rate_hz: Optional[float]

class KalmanDesign(TypedDict):
    l: NDArray[np.float64]
    a: NDArray[np.float64]
    g: NDArray[np.float64]
    c: NDArray[np.float64]
    qn: NDArray[np.float64]
    rn: NDArray[np.float64]
    riccati: NDArray[np.float64]
    poles: NDArray[np.complex128]
    states: List[str]
    outputs: List[str]
    rate_hz: Optional[float]

class Shaper(TypedDict):
    impulses: NDArray[np.float64]
    duration_s: float

class Locus(TypedDict):
    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    re: List[NDArray[np.float64]]
    im: List[NDArray[np.float64]]
    frequency_hz: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    pinned_free: Tuple[NDArray[np.float64], NDArray[np.float64]]
    clamped_free: Tuple[NDArray[np.float64], NDArray[np.float64]]

def modes(scenario: Scenario, bc: Conditions = "both") -> Dict[str, Modes]: ...
def run(
    scenario: Scenario,
    bc: Conditions = "both",
    controller: Optional[Callable[[float, NDArray[np.float64]], Sequence[float]]] = None,
    inputs: Optional[Table] = None,
    commands: Optional[Table] = None,
) -> Dict[str, Columns]: ...
def statespace(scenario: Scenario, bc: Condition) -> StateSpace: ...
def fmu(scenario: Scenario, bc: Condition, path: PathLike) -> Dict[str, List[str]]: ...
def lqr(
    scenario: Scenario,
    bc: Condition,
    q_angle: float = ...,
    q_rate: float = ...,
    q_modes: float = ...,
    r: float = ...,
    rate_hz: Optional[float] = ...,
    max_frequency_hz: Optional[float] = ...,
) -> LqrDesign: ...
def kalman(
    scenario: Scenario,
    bc: Condition,
    sensors: Mapping[str, float],
    torque_noise: float = ...,
    rate_hz: Optional[float] = ...,
    max_frequency_hz: Optional[float] = ...,
) -> KalmanDesign: ...
def shaper(
    scenario: Scenario, bc: Condition, kind: Literal["zv", "zvd", "ei"] = ..., modes: int = ..., tolerance: float = ...
) -> Shaper: ...
def locus(
    scenario: Scenario,
    gains: Optional[Sequence[float]] = None,
    kd: Optional[float] = None,
    kd_ratio: Optional[float] = None,
) -> Locus: ...
class FitResult:
    keys: List[str]
    units: List[str]
    start: NDArray[np.float64]
    x: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    intervals: NDArray[np.float64]
    identifiable: NDArray[np.bool_]
    correlation: NDArray[np.float64]
    residual_rms: Dict[str, float]
    residuals: int
    cost: float
    nfev: int
    nit: int
    interrupted: bool
    success: bool
    message: str
    warnings: List[str]
    condition: str
    scenario: Scenario
    def to_pandas(self) -> pd.DataFrame: ...

def fit(
    scenario: Scenario,
    data: Optional[Union[pd.DataFrame, Mapping[str, ArrayLike], PathLike]] = None,
    free: Union[str, Sequence[str]] = (),
    signals: Optional[Union[str, Sequence[str]]] = None,
    bc: Condition = "clamped-free",
    offset: Union[float, Literal["estimate"]] = 0.0,
    frequencies: Optional[Sequence[float]] = None,
    damping_ratios: Optional[Sequence[float]] = None,
) -> FitResult: ...
def sweep(
    scenario: Scenario, vary: Mapping[str, VarySpec], client: Optional[Any] = None, tasks: Optional[int] = None
) -> pd.DataFrame: ...
