"""The notebook-style tour (python/examples/tour.py) runs and finds the
physics it should; it passes ``mypy --strict``; and no public name of
flexarm gives mypy an ``Any``.

These need matplotlib, python-control, mypy and pandas-stubs (CI installs
them); elsewhere they are skipped with the reason, and where
FLEXARM_REQUIRE_PYTHON=1 a missing one is a failure."""

import importlib.util
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
TOUR = ROOT / "python" / "examples" / "tour.py"


def need(module):
    if importlib.util.find_spec(module) is None:
        message = f"{module} is not installed (pip install {module})"
        if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
            pytest.fail(message)
        pytest.skip(message)


def need_stubs():
    """pandas-stubs: without it mypy reads pandas as untyped, and the
    DataFrames flexarm returns would be ``Any`` to it."""
    import importlib.metadata

    try:
        importlib.metadata.distribution("pandas-stubs")
    except importlib.metadata.PackageNotFoundError:
        message = "pandas-stubs is not installed (pip install pandas-stubs)"
        if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
            pytest.fail(message)
        pytest.skip(message)


def mypy(*args, cwd):
    need("mypy")
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental", "--cache-dir", os.devnull, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


def test_the_tour_runs_and_finds_the_physics(tmp_path):
    for m in ("matplotlib", "control", "pandas"):
        need(m)
    spec = importlib.util.spec_from_file_location("tour", TOUR)
    tour = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tour)
    figure = tmp_path / "tour.png"
    got = tour.tour(figure)
    assert figure.stat().st_size > 10_000
    assert got["payload"] == 0.2 and got["samples"] == 2001
    # The summary's peak is the run's own.
    assert got["summary_peak_tip_clamped"] == got["peak_tip_clamped"]
    # Pinned joints have rigid modes; the first flexible one is the
    # pinned-pinned-like mode, far above the clamped cantilever's.
    assert got["f1_pinned"] > 2 * got["f1_clamped"] > 0
    # The Bode magnitude peaks at the first mode.
    assert got["gain_at_mode"] > 3 * max(got["gain_below"], got["gain_above"])
    # 100 cases; a heavier payload lowers the first frequency.
    assert got["sweep_cases"] == 100
    assert got["sweep_f1_first"] > got["sweep_f1_last"] > 0


def test_the_tour_passes_mypy_strict(tmp_path):
    need("pandas")
    need_stubs()
    out = mypy("--strict", str(TOUR), cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr


# Every public function, method and attribute of the stubs, called or read
# with arguments of the stubs' types; mypy reveals the type of each.
PROBE = '''
import numpy as np
import flexarm
s = flexarm.Scenario.default()
r = flexarm.run(s)["pinned_free"]
ss = flexarm.statespace(s, "servo")
m = flexarm.modes(s)["pinned_free"]
reveal_type(flexarm.Scenario.from_toml("x.toml"))
reveal_type(flexarm.Scenario.example("default"))
reveal_type(s.to_dict())
reveal_type(s.to_toml())
reveal_type(s["payload.mass"])
reveal_type(s.with_(**{"payload.mass": 0.1}))
reveal_type(s.duration)
reveal_type(flexarm.run(s))
reveal_type(r)
reveal_type(r.time)
reveal_type(r.units)
reveal_type(r.summary)
reveal_type(r.summary["joints"][0]["y_decay"])
reveal_type(r.to_pandas())
reveal_type(r.to_xarray())
reveal_type(m)
reveal_type(m[0])
reveal_type(m.to_pandas())
reveal_type(ss)
reveal_type(ss.a)
reveal_type(flexarm.lqr(s, "pinned-free"))
reveal_type(flexarm.lqr(s, "pinned-free")["k"])
reveal_type(flexarm.kalman(s, "pinned-free", {"theta1": 1e-3}))
reveal_type(flexarm.shaper(s, "servo"))
reveal_type(flexarm.locus(s))
reveal_type(flexarm.sweep(s, {"payload.mass": [0.0, 0.1]}))
reveal_type(flexarm.fmu(s, "servo", "arm.fmu"))
reveal_type(flexarm.ConfigError("x").key)
reveal_type(flexarm.__version__)
reveal_type(flexarm.fit(s, "rig.csv", free=["payload.mass"]))
reveal_type(flexarm.fit(s, "rig.csv", free=["payload.mass"]).x)
reveal_type(flexarm.fit(s, "rig.csv", free=["payload.mass"]).scenario)
reveal_type(flexarm.fit(s, "rig.csv", free=["payload.mass"]).to_pandas())
'''


def test_no_any_leaks_from_flexarm(tmp_path):
    """mypy's revealed type of every public result names no ``Any`` (but
    numpy's ``tuple[Any, ...]``, the shape of an array of any shape;
    ``StateSpace.to_control`` is left out: python-control ships no types,
    so its ``control.StateSpace`` is opaque to mypy whatever flexarm says)."""
    need("pandas")
    need("xarray")
    need_stubs()
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    out = mypy(str(probe), cwd=tmp_path)
    revealed = re.findall(r'Revealed type is "(.*)"', out.stdout)
    calls = PROBE.count("reveal_type(")
    assert len(revealed) == calls, out.stdout + out.stderr
    lines = [l for l in PROBE.splitlines() if "reveal_type" in l]
    # numpy's own shape parameter of an array of any shape is not flexarm's.
    leaks = [(line, t) for line, t in zip(lines, revealed) if "Any" in t.replace("tuple[Any, ...]", "")]
    assert not leaks, "\n".join(f"{line}: {t}" for line, t in leaks)
    errors = [l for l in out.stdout.splitlines() if ": error:" in l]
    assert not errors, "\n".join(errors)
