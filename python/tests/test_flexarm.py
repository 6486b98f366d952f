"""The Python package against the command line: the same scenarios give
the same numbers, errors name their keys, the GIL is released, and sweeps
run locally, on a Dask cluster and in shards alike."""

import os
import pathlib
import pickle
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

import flexarm

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = os.environ.get("FLEXARM_BIN", str(ROOT / "target" / "release" / "flexarm"))
NONLINEAR = ROOT / "configs" / "nonlinear-move.toml"


def cli(*args, cwd=None):
    """Runs the command line; the comparisons with it are skipped, with the
    reason, where it is not built (a failure where FLEXARM_REQUIRE_PYTHON=1)."""
    if not os.path.exists(BIN):
        message = f"the flexarm binary is not at {BIN} (cargo build --release, or set FLEXARM_BIN)"
        if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
            pytest.fail(message)
        pytest.skip(message)
    out = subprocess.run([BIN, *args], capture_output=True, text=True, cwd=cwd)
    assert out.returncode == 0, out.stderr
    return out


def scenarios():
    return {
        "default": (flexarm.Scenario.default().with_(**{"simulation.duration": 1.0}), []),
        "nonlinear": (
            flexarm.Scenario.from_toml(NONLINEAR).with_(**{"simulation.duration": 0.5}),
            ["--config", str(NONLINEAR)],
        ),
    }


def test_scenarios_build_change_and_pickle():
    s = flexarm.Scenario.default()
    assert s.name == "three-link lab arm" and s.joints == 3
    assert s.samples == 10_001 and s.sample_interval == 0.001
    t = s.with_(**{"payload.mass": 0.1, "link.2.elements": 16, "excitation.kind": "torque-pulse"})
    assert "payload.mass=0.1" in t.source and t.samples == s.samples
    n = flexarm.Scenario.from_toml(NONLINEAR)
    assert n.joints == 3
    back = pickle.loads(pickle.dumps(t))
    assert back.source == t.source
    one = flexarm.Scenario.from_str('[[link]]\nlength = 0.3\n', "inline.toml")
    assert one.joints == 1


@pytest.mark.parametrize(
    "keys, key, words",
    [
        ({"link.1.length": -1.0}, "link[1].length", "> 0"),
        ({"damping.ratio": 1.5}, "damping.ratio", "0 <= ratio < 1"),
        ({"link.1.elements": 500}, "link[1].elements", "1 to 200"),
        ({"payload.mass": float("nan")}, "payload.mass", "finite"),
    ],
)
def test_errors_carry_the_key(keys, key, words):
    with pytest.raises(flexarm.ConfigError) as e:
        flexarm.Scenario.default().with_(**keys)
    assert e.value.key == key, e.value
    assert key in str(e.value) and words in str(e.value)


def test_a_bad_file_names_the_file():
    with pytest.raises(flexarm.ConfigError) as e:
        flexarm.Scenario.from_toml("/nonexistent/scenario.toml")
    assert "/nonexistent/scenario.toml" in str(e.value) and e.value.key is None


def test_modes_match_the_cli():
    for name, (s, args) in scenarios().items():
        m = flexarm.modes(s)
        import json

        expected = json.loads(cli("modes", "--json", *args, "--set", "simulation.duration=1.0").stdout)
        for bc in ("pinned_free", "clamped_free"):
            keys = ("frequency_hz", "damping_ratio", "rigid", "retained")
            got = [tuple(x[k] for k in keys) for x in m[bc]]
            want = [tuple(x[k] for k in keys) for x in expected[bc]["modes"]]
            assert got == want, (name, bc)
    fem = flexarm.modes(scenarios()["default"][0])
    assert [x["rigid"] for x in fem["pinned_free"][:3]] == [True, True, True]
    x, y = fem["clamped_free"][0]["shape"]
    assert isinstance(x, np.ndarray) and x.shape == y.shape and np.max(np.abs(y)) == pytest.approx(1.0)
    assert all(m["shape"] is None for m in flexarm.modes(scenarios()["nonlinear"][0])["clamped_free"])
    # A fine mesh keeps the modes up to the cutoff (20 kHz at 1 ms) and
    # reports the first few above it as not retained.
    fine = flexarm.Scenario.default().with_(**{f"link.{l}.elements": 64 for l in (1, 2, 3)})
    cf = flexarm.modes(fine)["clamped_free"]
    kept = [x for x in cf if x["retained"]]
    assert 0 < len(kept) < len(cf) and max(x["frequency_hz"] for x in kept) <= 2e4


def test_servo_condition_and_locus_match_the_cli(tmp_path):
    import json

    s = flexarm.Scenario.default().with_(**{"joint.1.servo_kp": 20, "joint.2.servo_kp": 5})
    m = flexarm.modes(s, bc="all")
    assert list(m) == ["pinned_free", "servo", "clamped_free"]
    expected = json.loads(
        cli("modes", "--json", "--bc", "all", "--set", "joint.1.servo_kp=20", "--set", "joint.2.servo_kp=5").stdout
    )
    assert [x["frequency_hz"] for x in m["servo"]] == [x["frequency_hz"] for x in expected["servo"]["modes"]]
    out = tmp_path / "l.csv"
    cli("locus", "--kp", "0.1:1000:20", "--out", str(out))
    table = pd.read_csv(out)
    servo = table[table.condition == "servo"]
    got = flexarm.locus(flexarm.Scenario.default(), gains=sorted(set(servo.kp)))
    assert np.allclose(got["kp"], sorted(set(servo.kp)), rtol=1e-12)
    for k, kp in enumerate(got["kp"]):
        rows = servo[np.isclose(servo.kp, kp, rtol=1e-12)]
        assert np.array_equal(rows.re.to_numpy(), got["re"][k])
        assert np.array_equal(rows.im.to_numpy(), got["im"][k])
    assert got["frequency_hz"].shape == (20, len(m["pinned_free"]))
    with pytest.raises(ValueError):
        flexarm.locus(flexarm.Scenario.default(), kd=0.1, kd_ratio=0.5)


def test_run_equals_the_cli_csv_exactly(tmp_path):
    for name, (s, args) in scenarios().items():
        duration = str(s.duration)
        cli("run", *args, "--set", f"simulation.duration={duration}", "--out", str(tmp_path / name))
        runs = flexarm.run(s)
        assert list(runs) == ["pinned_free", "clamped_free"]
        for bc in ("pinned-free", "clamped-free"):
            csv = pd.read_csv(tmp_path / name / f"{bc}.csv")
            got = runs[bc.replace("-", "_")]
            assert list(got) == list(csv.columns)
            assert all(isinstance(v, np.ndarray) and v.dtype == np.float64 for v in got.values())
            pd.testing.assert_frame_equal(got.to_pandas(), csv, check_exact=True)
    single = flexarm.run(scenarios()["default"][0], bc="clamped-free")
    assert list(single) == ["clamped_free"]
    with pytest.raises(ValueError):
        flexarm.run(scenarios()["default"][0], bc="sideways")


def test_statespace_matches_the_cli_and_python_control():
    import json

    s = flexarm.Scenario.default()
    for bc in ("pinned-free", "clamped-free"):
        ss = flexarm.statespace(s, bc)
        want = json.loads(cli("statespace", "--bc", bc, "--json").stdout)
        for k in "abcd":
            np.testing.assert_array_equal(getattr(ss, k), np.array(want[k]).reshape(getattr(ss, k).shape))
        assert ss.states == want["states"] and ss.inputs == want["inputs"] and ss.outputs == want["outputs"]
        control = pytest.importorskip("control") if os.environ.get("FLEXARM_REQUIRE_PYTHON") != "1" else __import__("control")
        sys = ss.to_control()
        assert isinstance(sys, control.StateSpace)
        assert sys.nstates == ss.a.shape[0] and sys.ninputs == 3 and sys.noutputs == 30
    with pytest.raises(flexarm.ModelError) as e:
        flexarm.statespace(flexarm.Scenario.from_toml(NONLINEAR), "clamped-free")
    assert "linear" in str(e.value)


def long_scenario():
    return flexarm.Scenario.default().with_(**{"simulation.duration": 400.0})


def test_the_gil_is_released_while_the_model_runs():
    s = long_scenario()
    done = threading.Event()

    def work():
        flexarm.run(s, bc="clamped-free")
        done.set()

    t = threading.Thread(target=work)
    t.start()
    ticks = 0
    while not done.is_set():
        ticks += 1
        time.sleep(0)
    t.join()
    # Held for the whole run, the GIL would leave this loop a few turns.
    assert ticks > 1000, ticks


def test_two_threads_run_faster_than_one_after_the_other():
    s = long_scenario()
    best = None
    for _ in range(3):
        t0 = time.perf_counter()
        flexarm.run(s, bc="pinned-free")
        flexarm.run(s, bc="pinned-free")
        serial = time.perf_counter() - t0
        threads = [threading.Thread(target=flexarm.run, args=(s, "pinned-free")) for _ in range(2)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        concurrent = time.perf_counter() - t0
        best = min(best or 9e9, concurrent / serial)
        if best < 0.85:
            break
    assert best < 0.85, f"concurrent/serial = {best:.2f}"


VARY = {"payload.mass": (0.0, 0.2, 10), "damping.ratio": "0.005:0.05:20"}
VARY_CLI = ["--vary", "payload.mass=0.0:0.2:10", "--vary", "damping.ratio=0.005:0.05:20"]
SHORT = {"simulation.duration": 0.2}


def read_sweep(path):
    """A sweep file as flexarm.sweep returns it: pandas.read_csv, the error
    column as text."""
    df = pd.read_csv(path)
    df["error"] = ["" if pd.isna(e) else str(e) for e in df["error"]]
    return df


def cli_sweep(tmp_path):
    out = tmp_path / "cli-sweep.csv"
    cli("sweep", *VARY_CLI, "--set", "simulation.duration=0.2", "--out", str(out), "-q")
    return read_sweep(out)


def test_sweep_here_equals_the_cli(tmp_path):
    s = flexarm.Scenario.default().with_(**SHORT)
    df = flexarm.sweep(s, VARY)
    assert len(df) == 200
    pd.testing.assert_frame_equal(df, cli_sweep(tmp_path), check_exact=True)


def test_sweep_on_a_dask_cluster_equals_here_and_the_cli(tmp_path):
    distributed = pytest.importorskip("dask.distributed") if os.environ.get("FLEXARM_REQUIRE_PYTHON") != "1" else __import__("dask.distributed").distributed
    s = flexarm.Scenario.default().with_(**SHORT)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        remote = flexarm.sweep(s, VARY, client=client)
    pd.testing.assert_frame_equal(remote, flexarm.sweep(s, VARY), check_exact=True)
    pd.testing.assert_frame_equal(remote, cli_sweep(tmp_path), check_exact=True)


def test_sweep_errors():
    s = flexarm.Scenario.default()
    with pytest.raises(flexarm.ConfigError):
        flexarm.sweep(s, {"payload.nonsense": (0, 1, 3)})
    with pytest.raises(ValueError):
        flexarm.sweep(s, {"payload.mass": (0, 1, 10**9)})


def test_sweep_of_the_nonlinear_model_equals_the_cli(tmp_path):
    s = flexarm.Scenario.from_toml(NONLINEAR).with_(**{"simulation.duration": 0.2})
    df = flexarm.sweep(s, {"joint.1.servo_kp": (0.0, 2.0, 3), "payload.mass": "0:0.1:2"})
    out = tmp_path / "nl.csv"
    cli(
        "sweep",
        "--config",
        str(NONLINEAR),
        "--set",
        "simulation.duration=0.2",
        "--vary",
        "joint.1.servo_kp=0.0:2.0:3",
        "--vary",
        "payload.mass=0:0.1:2",
        "--out",
        str(out),
        "-q",
    )
    assert len(df) == 6 and (df["error"] == "").all(), df["error"]
    pd.testing.assert_frame_equal(df, read_sweep(out), check_exact=True)


PD_GAINS = {
    "joint.1.servo_kp": 30.0,
    "joint.1.servo_kd": 0.5,
    "joint.2.servo_kp": 7.0,
    "joint.2.servo_kd": 0.01,
    "joint.3.servo_kp": 1.0,
    "joint.3.servo_kd": 0.002,
}


def test_a_run_carries_the_summary_the_cli_writes(tmp_path):
    """Columns.summary is the condition's entry of summary.json, field for
    field and number for number (both are built by the library layer from
    the same run), for the linear model under LQR and the nonlinear model
    with its warnings."""
    import json

    cases = {
        "lqr": (
            flexarm.Scenario.default().with_(**{"simulation.duration": 1.0, "control.kind": "lqr"}),
            ["--set", "simulation.duration=1.0", "--set", 'control.kind="lqr"'],
        ),
        "nonlinear": scenarios()["nonlinear"],
    }
    for name, (s, args) in cases.items():
        if name == "nonlinear":
            args = [*args, "--set", f"simulation.duration={s.duration}"]
        cli("run", *args, "--out", str(tmp_path / name))
        written = json.loads((tmp_path / name / "summary.json").read_text())
        for bc, got in flexarm.run(s).items():
            assert got.summary == written[bc], (name, bc)
            assert set(got.summary) >= {"modes", "joints"}
    lqr = flexarm.run(cases["lqr"][0], "pinned-free")["pinned_free"].summary
    assert lqr["control"]["controller"] == "lqr" and lqr["control"]["stability"] == "stable"
    assert len(lqr["joints"]) == 3


def test_sensor_columns_carry_their_units():
    """A listed sensor's reading and clean value are columns of the run,
    with the unit of the sensor's kind; equal to the CLI's CSV columns."""
    s = flexarm.Scenario.default().with_(
        **{
            "simulation.duration": 0.2,
            "control.kind": "pd",
            "control.sensor": [
                {"kind": "encoder", "joint": 1, "counts": 4096},
                {"kind": "strain", "joint": 2, "position": 0.05, "thickness": 2e-3},
            ],
        }
    )
    got = flexarm.run(s, "pinned-free")["pinned_free"]
    names = list(got)
    assert names[-5:] == ["sensor1", "sensor1_clean", "sensor2", "sensor2_clean", "energy"], names
    motor = flexarm.run(
        s.with_(**{"control.motor": {"resistance": 2.6, "torque_constant": 0.00768}}), "pinned-free"
    )["pinned_free"]
    assert list(motor)[-4:] == ["voltage1", "voltage2", "voltage3", "energy"]
    assert motor.units["voltage2"] == "V" and len(motor.summary["control"]["peak_voltage"]) == 3
    assert got.units["sensor1"] == "rad" and got.units["sensor2_clean"] == "1"
    assert "encoder sensor on joint 1" in got.descriptions["sensor1"]
    res = 2 * np.pi / 4096
    assert np.all(np.abs(got["sensor1"] - got["sensor1_clean"]) <= res / 2 * (1 + 1e-9))
    assert got.summary["control"]["sensors"][1] == {
        "column": "sensor2",
        "clean": "sensor2_clean",
        "kind": "strain",
        "joint": 2,
        "unit": "1",
    }


def test_a_python_controller_equals_the_built_in_pd():
    """controller=f in the loop: a PD written in Python, reading every
    joint's angle then rate, gives the built-in discrete PD's run to the
    bit (the same IEEE operations on the same readings); the [control]
    table's torque limit applies to what f returns."""
    s = flexarm.Scenario.default().with_(**PD_GAINS, **{"simulation.duration": 2.0})
    kp = [30.0, 7.0, 1.0]
    kd = [0.5, 0.01, 0.002]
    ticks = []

    def pd(t, r):
        ticks.append(t)
        assert isinstance(r, np.ndarray) and r.shape == (6,)
        return [-kp[j] * r[j] - kd[j] * r[3 + j] for j in range(3)]

    mine = flexarm.run(s, "pinned-free", controller=pd)["pinned_free"]
    builtin = flexarm.run(s.with_(**{"control.kind": "pd"}), "pinned-free")["pinned_free"]
    assert len(ticks) == s.samples and ticks[1] == pytest.approx(0.001)
    for name in builtin:
        np.testing.assert_array_equal(mine[name], builtin[name], err_msg=name)
    limited = flexarm.run(s.with_(**{"control.kind": "pd", "control.torque_limit": 0.05}), "pinned-free", controller=pd)
    tau = limited["pinned_free"]["torque1"]
    assert np.abs(tau).max() == pytest.approx(0.05, rel=1e-12)


def test_a_failing_python_controller_says_why():
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 1.0})

    def boom(t, r):
        if t > 0.5:
            raise ValueError("out of range")
        return [0.0, 0.0, 0.0]

    with pytest.raises(flexarm.ModelError, match=r"boom: at t = 0.501 s: ValueError: out of range"):
        flexarm.run(s, "pinned-free", controller=boom)
    with pytest.raises(flexarm.ModelError, match="returned 2 torques"):
        flexarm.run(s, "pinned-free", controller=lambda t, r: [1.0, 2.0])
    with pytest.raises(TypeError, match="a callable"):
        flexarm.run(s, "pinned-free", controller=3)


def test_fmu_is_the_command_lines_unit_and_runs_as_run_does(tmp_path):
    """``flexarm.fmu`` writes the unit ``flexarm fmu`` writes (the same
    model description), and FMPy's simulation of it gives ``flexarm.run``'s
    positions and rates to 1e-9 of each column's peak."""
    require = os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1"
    fmpy = __import__("fmpy") if require else pytest.importorskip("fmpy", reason="fmpy is not installed")
    import zipfile

    s = flexarm.Scenario.default().with_(**{"simulation.duration": 0.5, "payload.mass": 0.1})
    try:
        names = flexarm.fmu(s, "clamped-free", tmp_path / "py.fmu")
    except FileNotFoundError as e:
        if require:
            raise
        pytest.skip(f"the FMU library is not built: {e}")
    assert names["inputs"] == ["input_torque1", "input_torque2", "input_torque3"]
    assert "payload.mass" in names["parameters"] and "y3" in names["outputs"]
    cli("fmu", "--bc", "clamped-free", "--set", "simulation.duration=0.5", "--set", "payload.mass=0.1",
        "--out", str(tmp_path / "cli.fmu"))
    read = lambda f: zipfile.ZipFile(tmp_path / f).read("modelDescription.xml")
    assert read("py.fmu") == read("cli.fmu")
    res = fmpy.simulate_fmu(str(tmp_path / "py.fmu"), stop_time=0.5, step_size=1e-3, output_interval=1e-3,
                            output=["theta1", "y2", "y3", "y3_vel"])
    ref = flexarm.run(s, bc="clamped-free")["clamped_free"]
    assert len(res) == len(ref["t"])
    for c in ["theta1", "y2", "y3", "y3_vel"]:
        peak = max(np.max(np.abs(ref[c])), 1e-300)
        assert np.max(np.abs(np.asarray(res[c], dtype=float) - ref[c])) <= 1e-9 * peak, c
    # The nonlinear clamped-free joints are prescribed: no torque input.
    with pytest.raises(ValueError, match="prescribed"):
        flexarm.fmu(flexarm.Scenario.from_toml(NONLINEAR), "clamped-free", tmp_path / "no.fmu")
    assert not (tmp_path / "no.fmu").exists()


def test_a_sweep_given_a_list_runs_those_values():
    """Issue 29, defects 1 and 2: a list is the values themselves (it was
    read as START, STOP, COUNT: [4, 8, 16] ran 16 cases from 4 to 8), a
    tuple the range, and numpy scalars and arrays are numbers."""
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 0.2})
    df = flexarm.sweep(s, {"link.1.elements": [4, 8, 16]})
    assert list(df["link.1.elements"]) == [4, 8, 16]
    df = flexarm.sweep(s, {"payload.mass": np.array([0.05, 0.1])})
    assert list(df["payload.mass"]) == [0.05, 0.1]
    df = flexarm.sweep(s, {"payload.mass": (np.float64(0), np.float64(0.2), np.int64(3))})
    assert list(df["payload.mass"]) == [0.0, 0.1, 0.2]
    df = flexarm.sweep(s, {"payload.mass": [np.float64(0.05)]})
    assert list(df["payload.mass"]) == [0.05]
    with pytest.raises(TypeError, match="range"):
        flexarm.sweep(s, {"payload.mass": (0, 0.2)})
    with pytest.raises(TypeError, match="not a number"):
        flexarm.sweep(s, {"payload.mass": ["heavy"]})


def test_wrong_types_say_what_is_expected(tmp_path):
    """Issue 29, defects 3 and 4: a path where a scenario is expected is
    read as one; other types get a TypeError naming what is expected; keys
    in the spelling of the messages (`link[2].length`) are accepted; the
    errors are flexarm's own classes."""
    path = tmp_path / "s.toml"
    path.write_text(open(ROOT / "configs" / "single-link.toml").read())
    f = lambda m: [x["frequency_hz"] for x in m["clamped_free"]]
    by_scenario = f(flexarm.modes(flexarm.Scenario.from_toml(path), bc="clamped-free"))
    assert f(flexarm.modes(str(path), bc="clamped-free")) == by_scenario
    assert f(flexarm.modes(path, bc="clamped-free")) == by_scenario
    with pytest.raises(TypeError, match="flexarm.Scenario or the path"):
        flexarm.run(42)
    with pytest.raises(TypeError, match="bc must be one of"):
        flexarm.run(flexarm.Scenario.default(), bc=["pinned-free", "servo"])
    with pytest.raises(TypeError, match="callable"):
        flexarm.run(flexarm.Scenario.default(), controller=3)
    s = flexarm.Scenario.default()
    assert s.with_(**{"link[2].length": 0.5}).with_(**{"simulation.duration": 0.1}).joints == 3
    a = f(flexarm.modes(s.with_(**{"link[2].length": 0.5}), "clamped-free"))
    b = f(flexarm.modes(s.with_(**{"link.2.length": 0.5}), "clamped-free"))
    assert a == b and a != f(flexarm.modes(s, "clamped-free"))
    assert flexarm.ConfigError.__module__ == "flexarm" and flexarm.ConfigError.__name__ == "ConfigError"
    assert flexarm.ModelError.__module__ == "flexarm"


def test_a_missing_extra_is_named(monkeypatch):
    """Issue 29, defect 5: without pandas, sweep and to_pandas say which
    extra installs it."""
    import sys

    # None in sys.modules: `import pandas` raises ModuleNotFoundError.
    monkeypatch.setitem(sys.modules, "pandas", None)
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 0.1})
    with pytest.raises(ModuleNotFoundError, match=r"flexarm\[pandas\]"):
        flexarm.sweep(s, {"payload.mass": [0.1]})
    cols = flexarm.run(s, bc="clamped-free")["clamped_free"]
    with pytest.raises(ModuleNotFoundError, match=r"flexarm\[pandas\]"):
        cols.to_pandas()


def test_scenarios_can_be_inspected(tmp_path):
    """Issue 29: a scenario as TOML and as dicts, back again, indexed by
    its keys, compared, and the shipped examples by name."""
    s = flexarm.Scenario.default().with_(**{"payload.mass": 0.2, "link.2.elements": 12})
    # to_toml reads back to the same scenario, the command line's way too.
    path = tmp_path / "back.toml"
    path.write_text(s.to_toml())
    back = flexarm.Scenario.from_toml(path)
    assert back == s
    d = s.to_dict()
    assert d["payload"]["mass"] == 0.2 and d["link"][1]["elements"] == 12
    assert flexarm.Scenario.from_dict(d) == s
    f = lambda x: [m["frequency_hz"] for m in flexarm.modes(x, "clamped-free")["clamped_free"]]
    assert f(flexarm.Scenario.from_dict(d)) == f(s)
    assert s["payload.mass"] == 0.2
    assert s["link.2.elements"] == 12 and s["link[2].elements"] == 12
    with pytest.raises(KeyError, match="sets no"):
        s["payload.colour"]
    assert s != flexarm.Scenario.default()
    with pytest.raises(flexarm.ConfigError):
        flexarm.Scenario.from_dict({"payload": {"mass": -1.0}})
    with pytest.raises(TypeError, match="not a TOML value"):
        flexarm.Scenario.from_dict({"payload": {"mass": object()}})
    single = flexarm.Scenario.example("single-link")
    assert single.joints == 1
    assert single == flexarm.Scenario.from_toml(ROOT / "configs" / "single-link.toml")
    with pytest.raises(ValueError, match="single-link"):
        flexarm.Scenario.example("two-link")


def test_results_carry_their_units():
    """Issue 29: a run's columns carry the output schema's units and
    descriptions, its time, a compact repr, an HTML table for Jupyter and
    an xarray Dataset with the units in its attributes."""
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 0.1})
    cf = flexarm.run(s, bc="clamped-free")["clamped_free"]
    assert cf.condition == "clamped-free"
    assert np.array_equal(cf.time, cf["t"])
    assert cf.units["t"] == "s" and cf.units["theta1"] == "rad" and cf.units["torque3"] == "N m"
    assert cf.units["energy"] == "J" and set(cf.units) == set(cf)
    assert "tip" in cf.descriptions["y3"] and "link 3" in cf.descriptions["y3"]
    r = repr(cf)
    assert r.startswith("Columns(clamped-free: 101 samples, t = 0 to 0.1 s;") and len(r) < 200, r
    h = cf._repr_html_()
    assert "<table>" in h and "<code>theta1</code>" in h and "rad" in h
    require = os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1"
    xarray = __import__("xarray") if require else pytest.importorskip("xarray", reason="xarray is not installed")
    ds = cf.to_xarray()
    assert isinstance(ds, xarray.Dataset)
    assert ds["y3"].attrs["units"] == "m" and ds["t"].attrs["units"] == "s"
    assert np.array_equal(ds["y3"].values, cf["y3"])


def test_modes_and_sweeps_as_dataframes():
    """Issue 29: modes as a DataFrame; a sweep's error column is text
    (empty strings where the cases ran), not NaN floats."""
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 0.1})
    m = flexarm.modes(s, "clamped-free")["clamped_free"]
    df = m.to_pandas()
    assert list(df["frequency_hz"]) == [x["frequency_hz"] for x in m]
    assert df["frequency_hz"].iloc[0] > 0 and not df["rigid"].any()
    sw = flexarm.sweep(s, {"payload.mass": [0.05, 0.1]})
    assert list(sw["error"]) == ["", ""]
    bad = flexarm.sweep(s, {"link.3.length": [-0.1, 0.3]})
    assert "link[3].length" in bad["error"][0] and bad["error"][1] == ""


def test_run_takes_an_input_table_as_the_cli_takes_a_csv(tmp_path):
    """Issue 29: ``run(s, inputs=...)`` (a DataFrame, a dict or an array)
    plays a torque table as ``[[input]] kind = "csv"`` plays the file: the
    same run, column for column, through the same input layer."""
    t = np.arange(0, 10 + 1e-9, 1e-3)  # the default scenario's 10 s
    table = pd.DataFrame({"t": t, "tau1": 0.02 * np.sin(2 * np.pi * 3 * t), "tau2": 0.0 * t, "tau3": 0.001 * t})
    table.to_csv(tmp_path / "in.csv", index=False, float_format="%.17g")
    text = open(ROOT / "configs" / "default.toml").read() + '\n[[input]]\nkind = "csv"\nfile = "in.csv"\n'
    (tmp_path / "driven.toml").write_text(text)
    s = flexarm.Scenario.default()
    by_file = flexarm.run(flexarm.Scenario.from_toml(tmp_path / "driven.toml"), "pinned-free")
    for given in (table, {c: table[c].to_numpy() for c in table}, table.to_numpy()):
        by_table = flexarm.run(s, "pinned-free", inputs=given)
        for c in ("theta1", "y3", "torque1"):
            assert np.array_equal(by_table["pinned_free"][c], by_file["pinned_free"][c]), c
    plain = flexarm.run(s, "pinned-free")
    assert not np.array_equal(plain["pinned_free"]["theta1"], by_file["pinned_free"]["theta1"])
    with pytest.raises(ValueError, match="run's end"):
        flexarm.run(s, "pinned-free", inputs=table[table["t"] < 0.2])
    with pytest.raises(ValueError, match="one torque column per joint"):
        flexarm.run(s, "pinned-free", inputs=table[["t", "tau1"]])


def test_run_takes_a_command_table_as_the_cli_takes_a_command_csv(tmp_path):
    """Issue 29: ``run(s, "servo", commands=...)`` plays the joint servos'
    commanded angles as ``[[input]] kind = "csv", signal = "command"``
    plays the file (the same run to the bit); the servo condition follows
    them, the others refuse them."""
    s = flexarm.Scenario.default().with_(**PD_GAINS, **{"simulation.duration": 1.0})
    t = np.arange(0, 1 + 1e-9, 1e-3)
    table = pd.DataFrame({"t": t, "c1": 0.2 * np.minimum(t / 0.5, 1.0), "c2": 0.0 * t, "c3": 0.0 * t})
    table.to_csv(tmp_path / "command.csv", index=False, float_format="%.17g")
    text = s.to_toml() + '\n[[input]]\nkind = "csv"\nsignal = "command"\nfile = "command.csv"\n'
    (tmp_path / "commanded.toml").write_text(text)
    by_file = flexarm.run(flexarm.Scenario.from_toml(tmp_path / "commanded.toml"), "servo")["servo"]
    by_table = flexarm.run(s, "servo", commands=table)["servo"]
    for c in by_file:
        assert np.array_equal(by_table[c], by_file[c]), c
    assert by_table["theta1"][-1] > 0.1, "the servo did not follow the command"
    with pytest.raises(flexarm.ModelError, match="--bc servo"):
        flexarm.run(s, "pinned-free", commands=table)
    with pytest.raises(ValueError, match="one command column per joint"):
        flexarm.run(s, "servo", commands=table[["t", "c1"]])


def _extra_poles(s, bc):
    """The eigenvalues of the exported A that no mode of ``modes`` owns."""
    ss = flexarm.statespace(s, bc)
    left = list(np.linalg.eigvals(ss.a))
    floor = 1e-6
    for m in flexarm.modes(s, bc)[bc.replace("-", "_")]:
        if m["time_constants_s"] is not None:
            poles = [-1 / m["time_constants_s"][0], -1 / m["time_constants_s"][1]]
        elif m["rigid"]:
            # Its rotation's pole at 0; its rate's decays by the hub
            # friction (left over here, counted by the caller).
            poles = [0.0]
        else:
            # The pole from its damped frequency and damping ratio
            # (frequency_hz is the undamped one: |s| only where the
            # damping is proportional).
            z, wd = m["damping_ratio"], 2 * np.pi * m["damped_frequency_hz"]
            wn = wd / np.sqrt(1 - z * z)
            poles = [complex(-z * wn, wd), complex(-z * wn, -wd)]
        for p in poles:
            i = int(np.argmin([abs(p - e) for e in left]))
            # 1e-9 of the pole (tests/servo.rs measures 2.9e-10), plus an
            # absolute 1e-6 for the poles at 0, which numpy's unbalanced
            # eig puts up to 3.3e-7 away on this A.
            assert abs(left[i] - p) <= 1e-9 * abs(p) + floor, (bc, p, left[i])
            left.pop(i)
    return sorted(left, key=lambda e: e.real)


def test_the_state_spaces_extra_poles_are_the_servo_reference():
    """Issue 29: what the statespace docstring says of its poles. Beyond
    the modes' own, pinned-free has none; clamped-free has two per joint,
    the servo reference ``R theta'' + b theta' = u`` of each held joint:
    one at 0 and one at -b/R, real and negative, which move to 0 with the
    hub friction."""
    s = flexarm.Scenario.default()
    rigid = [m for m in flexarm.modes(s, "pinned-free")["pinned_free"] if m["rigid"]]
    # Pinned-free: only the rigid modes' rate poles, real and decaying.
    left = _extra_poles(s, "pinned-free")
    assert len(rigid) == s.joints and len(left) == len(rigid)
    assert all(abs(e.imag) < 1e-12 and e.real < -1e-6 for e in left), left
    extra = _extra_poles(s, "clamped-free")
    assert len(extra) == 2 * s.joints
    assert all(abs(e.imag) < 1e-12 for e in extra)
    floor = 1e-6  # (as in _extra_poles)
    at_zero = [e for e in extra if abs(e) < floor]
    decaying = [e.real for e in extra if abs(e) >= floor]
    assert len(at_zero) == s.joints and len(decaying) == s.joints and max(decaying) < 0
    frictionless = s.with_(**{f"joint.{j}.{k}": 0.0 for j in (1, 2, 3) for k in ("motor_damping", "shaft_damping")})
    assert all(abs(e) < floor for e in _extra_poles(frictionless, "clamped-free"))


HIDDEN_ARM = {"link.3.flexural_rigidity": 0.73, "damping.ratio": 0.013, "payload.mass": 0.064}


def test_fit_recovers_a_hidden_arm_as_the_cli_does(tmp_path):
    """Issue 30: flexarm.fit on a DataFrame of a hidden arm's response
    recovers its three keys (to 1e-6), gives the CLI's estimates (the same
    code), and carries the fitted scenario; keys the data cannot see are
    reported as such, and bad data is refused naming the row and column."""
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 2.0})
    rig = flexarm.run(s.with_(**HIDDEN_ARM), "clamped-free")["clamped_free"]
    data = pd.DataFrame({"t": rig["t"], "y3": rig["y3"], "y2": rig["y2"]})
    r = flexarm.fit(s, data, free=list(HIDDEN_ARM), signals=["y3", "y2"])
    assert r.keys == list(HIDDEN_ARM) and r.success, r
    np.testing.assert_allclose(r.x, list(HIDDEN_ARM.values()), rtol=1e-6)
    assert np.all(r.intervals[:, 0] <= r.x) and np.all(r.x <= r.intervals[:, 1])
    assert r.correlation.shape == (3, 3) and np.allclose(np.diag(r.correlation), 1.0)
    assert r.scenario["payload.mass"] == pytest.approx(0.064, rel=1e-6)
    df = r.to_pandas()
    assert list(df.index) == list(HIDDEN_ARM) and df.loc["damping.ratio", "identifiable"]
    # The same fit from the command line, on the same numbers in a file.
    data.to_csv(tmp_path / "rig.csv", index=False, float_format="%.17g")
    out = cli(
        "fit", "--data", str(tmp_path / "rig.csv"), "--free", ",".join(HIDDEN_ARM), "--signals", "y3,y2",
        "--set", "simulation.duration=2.0", "--json",
    )
    import json

    report = json.loads(out.stdout)
    np.testing.assert_allclose([e["value"] for e in report["estimates"]], r.x, rtol=1e-12)
    by_path = flexarm.fit(s, tmp_path / "rig.csv", free=",".join(HIDDEN_ARM), signals="y3,y2")
    np.testing.assert_allclose(by_path.x, r.x, rtol=1e-12)
    # A key the data cannot see: clamped-free holds the hubs.
    blind = flexarm.fit(s, data, free=["link.3.flexural_rigidity", "joint.1.hub_inertia"], signals="y3")
    assert list(blind.identifiable) == [True, False] and np.isnan(blind.std_errors[1])
    assert blind.x[1] == blind.start[1] and any("joint.1.hub_inertia" in w for w in blind.warnings)
    # From measured frequencies.
    hz = [m["frequency_hz"] for m in flexarm.modes(s.with_(**{"link.3.flexural_rigidity": 0.73}), "clamped-free")["clamped_free"] if not m["rigid"]][:2]
    by_hz = flexarm.fit(s, free=["link.3.flexural_rigidity"], frequencies=hz)
    assert by_hz.x[0] == pytest.approx(0.73, rel=1e-6)
    bad = data.copy()
    bad.loc[5, "t"] = bad.loc[3, "t"]
    with pytest.raises(ValueError, match='row 7, column "t"'):
        flexarm.fit(s, bad, free=["payload.mass"])
    with pytest.raises(ValueError, match="not a key the fit can estimate"):
        flexarm.fit(s, data, free=["payload.mas"])


def test_a_deep_or_long_key_is_refused_not_a_crash():
    """Issue 31, item 9: a 60 000-level dotted key segfaulted the
    interpreter; it is now a ConfigError, as is a 70 kB value."""
    s = flexarm.Scenario.default()
    with pytest.raises(flexarm.ConfigError, match="a key of at most 8 parts"):
        s.with_(**{".".join(["a"] * 60_000): 1})
    with pytest.raises(flexarm.ConfigError, match="a value of at most"):
        s.with_(**{"payload.mass": "x" * 70_000})


INTERRUPTED = r'''
import sys, time
import flexarm
# About 2 s of computing at 40 elements per link: Ctrl-C comes mid-run.
s = flexarm.Scenario.default().with_(**{"simulation.duration": 200.0, **{f"link.{i}.elements": 40 for i in (1, 2, 3)}})
what = sys.argv[1]
print("started", flush=True)
t0 = time.monotonic()
try:
    if what == "run":
        flexarm.run(s, "pinned-free")
    else:
        flexarm.sweep(s.with_(**{"simulation.duration": 5.0}), {"payload.mass": (0.0, 0.5, 400)})
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(0)
print("finished", time.monotonic() - t0, flush=True)
sys.exit(1)
'''


@pytest.mark.parametrize("what", ["run", "sweep"])
def test_ctrl_c_interrupts_a_run_and_a_sweep(tmp_path, what):
    """Issue 31, item 10: Ctrl-C during flexarm.run raised a PanicException
    only after the whole run, and during flexarm.sweep a KeyboardInterrupt
    only after every case. Now KeyboardInterrupt comes within a chunk of
    samples (a run, 4096) or the cases running (a sweep) of the signal:
    measured 120 ms from the signal to the child's exit, its interpreter's
    shutdown included; asserted under 1 s."""
    import signal

    script = tmp_path / "interrupted.py"
    script.write_text(INTERRUPTED)
    child = subprocess.Popen([sys.executable, str(script), what], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "started"
    time.sleep(0.5)
    sent = time.monotonic()
    child.send_signal(signal.SIGINT)
    out, _ = child.communicate(timeout=60)
    took = time.monotonic() - sent
    assert "interrupted" in out and child.returncode == 0, out
    assert took < 1.0, f"{what}: {took:.3f} s after Ctrl-C"


TOO_LARGE = r'''
import resource, sys
import flexarm
# The longest legal run (2e7 samples of the default arm: 5.6 GB a
# condition) under a 3 GB address-space limit.
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
s = flexarm.Scenario.default().with_(**{"simulation.duration": 20000.0})
try:
    flexarm.run(s, "pinned-free")
except MemoryError as e:
    print("MemoryError:", e, flush=True)
    # The interpreter goes on: a shorter run fits.
    r = flexarm.run(s.with_(**{"simulation.duration": 1.0}), "pinned-free")
    print("then", len(r["pinned_free"]["t"]), flush=True)
    sys.exit(0)
sys.exit(1)
'''


def test_a_run_too_large_to_hold_is_a_memory_error(tmp_path):
    """Issue 31, item 11: a legal run whose arrays do not fit aborted the
    interpreter ("memory allocation of 160000008 bytes failed"). The whole
    response is now asked of the allocator before the run starts, and a
    refusal is Python's MemoryError naming the size; the interpreter goes
    on. (What a run returns is its arrays: 8 bytes per sample of every
    column, about 280 MB per condition and 1e6 samples of three joints;
    nothing else grows with the run.)"""
    script = tmp_path / "too_large.py"
    script.write_text(TOO_LARGE)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "MemoryError: the whole run needs 5." in out.stdout, out.stdout
    assert "then 1001" in out.stdout, out.stdout
