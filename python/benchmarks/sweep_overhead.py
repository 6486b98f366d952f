"""1000 sweep cases of the default arm (5 s runs): the CLI, flexarm.sweep here,
and through a Dask LocalCluster of 2 single-threaded workers. Best of 3.

    FLEXARM_BIN=target/release/flexarm python python/benchmarks/sweep_overhead.py
"""
import os
import subprocess, time, tempfile
import flexarm
from dask.distributed import LocalCluster, Client

BIN = os.environ.get("FLEXARM_BIN", "target/release/flexarm")
VARY = {"payload.mass": (0, 0.2, 10), "damping.ratio": (0.005, 0.05, 10), "link.3.thickness": (0.001, 0.0015, 10)}
CLI = ["--vary", "payload.mass=0:0.2:10", "--vary", "damping.ratio=0.005:0.05:10", "--vary",
       "link.3.thickness=0.001:0.0015:10", "--set", "simulation.duration=5", "-q", "--force"]


def best(f, n=3):
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t)


if __name__ == "__main__":
    s = flexarm.Scenario.default().with_(**{"simulation.duration": 5.0})
    out = tempfile.mkdtemp() + "/s.csv"
    t_cli = best(lambda: subprocess.run([BIN, "sweep", *CLI, "--out", out], check=True))
    t_py = best(lambda: flexarm.sweep(s, VARY))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as c, Client(c) as client:
        flexarm.sweep(s, {"payload.mass": (0, 0.2, 4)}, client=client)
        t_dask = best(lambda: flexarm.sweep(s, VARY, client=client))
    print(f"1000 cases (5 s runs): cli {t_cli:.2f} s, python {t_py:.2f} s, dask LocalCluster 2 workers {t_dask:.2f} s")
    print(f"per case: cli {t_cli:.2f} ms, python {t_py:.2f} ms, dask {t_dask:.2f} ms")
