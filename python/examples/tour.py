"""A tour of flexarm from Python, as a notebook would take it: load a
scenario, change the payload, run both joint conditions, plot the tip,
read the modes, take the state space into python-control for Bode data,
and sweep 100 payloads.

    python python/examples/tour.py [FIGURE.png]

Needs numpy, pandas, matplotlib and python-control (``pip install
'flexarm[pandas]' matplotlib control``). CI runs it as a test
(python/tests/test_example.py) and checks it with ``mypy --strict``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Dict, List

import control  # type: ignore[import-untyped]  # python-control ships no type information
import matplotlib

matplotlib.use("Agg")  # no display needed: the figure goes to a file
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from numpy.typing import NDArray

import flexarm


def tour(figure: Path) -> Dict[str, float]:
    """Runs the tour, draws its figure to ``figure`` and returns the numbers
    it found (the test checks them)."""
    # 1. A scenario shipped with the package, with a heavier payload.
    base = flexarm.Scenario.example("default")
    s = base.with_(**{"payload.mass": 0.2, "simulation.duration": 2.0})
    payload = s["payload.mass"]
    assert isinstance(payload, float)

    # 2. Both joint conditions, and the tip of the last link.
    runs = flexarm.run(s, "both")
    pinned, clamped = runs["pinned_free"], runs["clamped_free"]
    t: NDArray[np.float64] = pinned.time
    tip_pinned: NDArray[np.float64] = pinned["y3"]
    tip_clamped: NDArray[np.float64] = clamped["y3"]
    units = pinned.units["y3"]
    summary = clamped.summary
    peaks: List[float] = [j["peak_y_m"] for j in summary["joints"]]

    # 3. The modes: the first flexible frequency of each condition.
    modes = flexarm.modes(s, "both")
    first = {
        bc: next(m["frequency_hz"] for m in ms if not m["rigid"]) for bc, ms in modes.items()
    }
    table: pd.DataFrame = modes["clamped_free"].to_pandas()

    # 4. The state space in python-control, and its Bode data at the
    # clamped-free first mode (torque 1 to tip 3).
    ss = flexarm.statespace(s, "clamped-free")
    sys_ss = ss.to_control()
    w = 2 * np.pi * np.array([0.5 * first["clamped_free"], first["clamped_free"], 2 * first["clamped_free"]])
    response = control.frequency_response(sys_ss[ss.outputs.index("y3"), 0], w)
    gains: NDArray[np.float64] = np.asarray(response.magnitude, dtype=float).ravel()

    # 5. A sweep of 100 payloads, given as the values themselves.
    masses = np.linspace(0.0, 0.5, 100)
    sweep: pd.DataFrame = flexarm.sweep(s.with_(**{"simulation.duration": 0.5}), {"payload.mass": masses})

    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6))
    a.plot(t, tip_pinned, label="pinned-free")
    a.plot(t, tip_clamped, label="clamped-free")
    a.set_xlabel("t (s)")
    a.set_ylabel(f"tip y3 ({units})")
    a.legend()
    b.plot(sweep["payload.mass"], sweep["clamped_free_f1_hz"], ".")
    b.set_xlabel("payload (kg)")
    b.set_ylabel("clamped-free f1 (Hz)")
    fig.tight_layout()
    fig.savefig(figure)
    plt.close(fig)

    return {
        "payload": payload,
        "samples": float(len(t)),
        "peak_tip_clamped": float(np.abs(tip_clamped).max()),
        "summary_peak_tip_clamped": peaks[-1],
        "f1_pinned": first["pinned_free"],
        "f1_clamped": first["clamped_free"],
        "modes_rows": float(len(table)),
        "gain_below": float(gains[0]),
        "gain_at_mode": float(gains[1]),
        "gain_above": float(gains[2]),
        "sweep_cases": float(len(sweep)),
        "sweep_f1_first": float(sweep["clamped_free_f1_hz"].iloc[0]),
        "sweep_f1_last": float(sweep["clamped_free_f1_hz"].iloc[-1]),
    }


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("tour.png")
    for name, value in tour(out).items():
        print(f"{name:>26} {value:.6g}")
    print(f"wrote {out}")
