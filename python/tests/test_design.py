"""`flexarm design` against python-control on flexarm's own design model:
the LQR and Kalman gains and Riccati solutions equal control.lqr, dlqr,
lqe and dlqe to 1e-8 relative, and the reported closed-loop poles are
the eigenvalues of A - B K (or A - L C) to 1e-9, at 8 and 64 elements
per link, continuous and discrete. Tolerances: both sides solve the same
Riccati equation, backward stably, on 20 to 32 states whose solutions
have condition numbers near 1e6; the gains agree to 1e-10 or better
(flexarm's CARE residual is 1e-16, scipy's 1e-11), so 1e-8 holds with
room and still catches a wrong convention (a transpose, a missing A)."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = os.environ.get("FLEXARM_BIN", str(ROOT / "target" / "release" / "flexarm"))

if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
    import control
else:
    control = pytest.importorskip("control", reason="python-control is not installed (pip install control)")

if not os.path.exists(BIN):
    # Where the checks are required (.ci/run), a missing binary is a failure, not a skip.
    if os.environ.get("FLEXARM_REQUIRE_PYTHON") == "1":
        raise RuntimeError(f"FLEXARM_REQUIRE_PYTHON=1 but the flexarm binary is not at {BIN} (set FLEXARM_BIN)")
    pytest.skip(f"the flexarm binary is not built ({BIN}; cargo build --release)", allow_module_level=True)

SENSORS = ["--sensor", "theta1=1e-3", "--sensor", "theta2=1e-3", "--sensor", "theta3=1e-3", "--sensor", "y3=1e-3"]


def design(*args):
    out = subprocess.run([BIN, "design", *args, "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def mesh(n):
    return [a for j in (1, 2, 3) for a in ("--set", f"link.{j}.elements={n}")]


def rel(got, want):
    return np.abs(np.asarray(got) - want).max() / np.abs(want).max()


def pole_error(d, closed):
    eig = np.linalg.eigvals(closed)
    scale = (lambda p: 1.0) if d["time"] == "discrete" else abs
    return max(min(abs(complex(*p) - e) for e in eig) / scale(complex(*p)) for p in d["poles"])


@pytest.mark.parametrize("elements", [8, 64])
@pytest.mark.parametrize("bc", ["pinned-free", "clamped-free", "servo"])
@pytest.mark.parametrize("rate", [None, "1000"])
def test_lqr_equals_python_control(elements, bc, rate):
    args = ["lqr", "--bc", bc, *mesh(elements), "--set", "joint.1.servo_kp=5", "--set", "joint.1.servo_kd=0.1"]
    if rate:
        args += ["--rate-hz", rate]
    d = design(*args)
    a, b, q, r = (np.array(d[k]) for k in "abqr")
    k, x, _ = (control.dlqr if rate else control.lqr)(a, b, q, r)
    assert rel(d["gain"], k) < 1e-8
    assert rel(d["riccati"], x) < 1e-8
    assert pole_error(d, a - b @ np.array(d["gain"])) < 1e-9
    assert len(d["poles"]) == a.shape[0] == len(d["states"])


@pytest.mark.parametrize("elements", [8, 64])
@pytest.mark.parametrize("rate", [None, "500"])
def test_kalman_equals_python_control(elements, rate):
    args = ["kalman", "--bc", "pinned-free", *mesh(elements), *SENSORS, "--torque-noise", "0.01"]
    if rate:
        args += ["--rate-hz", rate]
    d = design(*args)
    a, g, c, qn, rn = (np.array(d[k]) for k in ("a", "g", "c", "q", "r"))
    # python-control checks G Qn G' for exact symmetry, which a product
    # in floating point need not have: pass it symmetrised, with G = I.
    w = g @ qn @ g.T
    w = (w + w.T) / 2
    l, p, _ = (control.dlqe if rate else control.lqe)(a, np.eye(len(a)), c, w, rn)
    assert rel(d["gain"], l) < 1e-8
    assert rel(d["riccati"], p) < 1e-8
    assert pole_error(d, a - np.array(d["gain"]) @ c) < 1e-9
    assert d["outputs"] == ["theta1", "theta2", "theta3", "y3"]


def test_bad_designs_are_refused_by_name():
    def fails(*args):
        out = subprocess.run([BIN, "design", *args], capture_output=True, text=True)
        assert out.returncode == 2, out
        assert out.stdout == ""
        return out.stderr

    assert "--r" in fails("lqr", "--bc", "pinned-free", "--r", "0")
    assert "--q-modes" in fails("lqr", "--bc", "pinned-free", "--q-modes=-1")
    assert "whole number of sample intervals" in fails("lqr", "--bc", "pinned-free", "--rate-hz", "300")
    assert "no output column" in fails("kalman", "--bc", "pinned-free", "--sensor", "nope=1")
    assert "--modes 99" in fails("shaper", "--bc", "clamped-free", "--modes", "99")


def test_the_built_in_designs_from_python_match_python_control_and_the_command_line():
    """``flexarm.lqr``, ``flexarm.kalman`` and ``flexarm.shaper`` are
    ``flexarm design``'s designs (the same numbers as its JSON), and
    python-control's lqr/dlqr and lqe/dlqe give the same gains on the same
    matrices (1e-8 of the gain's
    largest entry: both solve the Riccati equation to round-off; the
    python-control side's residual is the looser, docs/physics.md §11)."""
    import flexarm

    s = flexarm.Scenario.default()
    for rate in (None, 1000.0):
        d = flexarm.lqr(s, "pinned-free", q_modes=1000.0, rate_hz=rate)
        ref = (control.lqr if rate is None else control.dlqr)(d["a"], d["b"], d["q"], d["r"])[0]
        scale = np.max(np.abs(ref))
        assert np.max(np.abs(d["k"] - ref)) <= 1e-8 * scale
        args = ["lqr", "--bc", "pinned-free", "--q-modes", "1000"]
        if rate is not None:
            args += ["--rate-hz", "1000"]
        cli_json = design(*args)
        assert np.array_equal(np.array(cli_json["gain"]), d["k"])
        assert d["rate_hz"] == rate
        assert d["states"] == cli_json["states"]
    for rate in (None, 500.0):
        measured = {"theta1": 1e-3, "theta2": 1e-3, "theta3": 1e-3, "y3": 1e-3}  # SENSORS: every rigid mode seen
        k = flexarm.kalman(s, "pinned-free", measured, torque_noise=0.01, rate_hz=rate)
        # As in test_kalman_equals_python_control: G Qn G' symmetrised, G = I.
        w = k["g"] @ k["qn"] @ k["g"].T
        w = (w + w.T) / 2
        ref = (control.lqe if rate is None else control.dlqe)(k["a"], np.eye(len(k["a"])), k["c"], w, k["rn"])[0]
        assert np.max(np.abs(k["l"] - ref)) <= 1e-8 * np.max(np.abs(ref))
        args = ["kalman", "--bc", "pinned-free", *SENSORS, "--torque-noise", "0.01"]
        if rate is not None:
            args += ["--rate-hz", "500"]
        assert np.array_equal(np.array(design(*args)["gain"]), k["l"])
        assert k["outputs"] == ["theta1", "theta2", "theta3", "y3"]
    with pytest.raises(ValueError, match="no output column"):
        flexarm.kalman(s, "pinned-free", {"nope": 1e-3})
    z = flexarm.shaper(s, "clamped-free", kind="zvd", modes=2)
    cli_json = design("shaper", "--bc", "clamped-free", "--kind", "zvd", "--modes", "2")
    assert np.array_equal(z["impulses"], np.array(cli_json["impulses"]))
    assert abs(z["impulses"][:, 1].sum() - 1.0) < 1e-12
    assert z["duration_s"] == cli_json["duration_s"]
    with pytest.raises(ValueError, match="kind"):
        flexarm.shaper(s, "clamped-free", kind="square")
    with pytest.raises(ValueError, match="q_modes"):
        flexarm.lqr(s, "pinned-free", q_modes=-1)
