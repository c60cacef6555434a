"""CCT batch on a Dask LocalCluster: 1 worker against 2 (issue 17), and local processes.

    python benchmarks/bench_dask.py [CASE] [--scenarios K] [--controllers a,b]

Prints the wall time of each and the ratio against the 1-worker cluster, measured in the
same run.  Needs ``symdfl[dask]``.
"""

import argparse
import time

import distributed

from symdfl import load_case
from symdfl.analysis.cct import batch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default="ieee39")
    ap.add_argument("--scenarios", type=int, default=16, help="the first K scenarios")
    ap.add_argument("--controllers", default="none")
    a = ap.parse_args()
    case = load_case(a.case)
    names = [s.name for s in case.scenarios[:a.scenarios]]
    ctls = a.controllers.split(",")
    batch(case, ctls, scenarios=names[:1], workers=1)          # compile once (disk cache)
    times, rows = {}, {}
    for w in (1, 2):
        with distributed.LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                      dashboard_address=":0") as c:   # a free port (None meant 8787)
            t = time.perf_counter()
            rows[w] = batch(case, ctls, scenarios=names, scheduler=c.scheduler_address)
            times[f"dask, {w} worker(s)"] = time.perf_counter() - t
    t = time.perf_counter()
    local = batch(case, ctls, scenarios=names, workers=2)
    times["local, 2 processes"] = time.perf_counter() - t
    same = all([r["cct_s"] for r in rows[w]] == [r["cct_s"] for r in local] for w in rows)
    base = times["dask, 1 worker(s)"]
    print(f"{a.case}: CCT of {len(names)} scenarios x {ctls}; results identical: {same}")
    for k, v in times.items():
        print(f"  {k:<22s} {v:7.1f} s   ratio to 1 worker {base / v:5.2f}")


if __name__ == "__main__":
    main()
