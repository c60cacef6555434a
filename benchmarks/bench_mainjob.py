"""The main job (`symdfl run`) stage by stage, on the local worker processes against one.

Run: python benchmarks/bench_mainjob.py [CASE] [--scenarios X,Y] [--points N]
     (default the built-in example, 12 scenarios x 6 controllers, 10,000 audit points)
Runs the whole job twice in this process, first with every batch in this one process (the
baseline: `symdfl.parallel.default_workers` returning 1), then as `symdfl run` does (one
worker per core), and prints each stage's wall time (the progress lines' times) and the
ratios.  Run it with a warm code cache (a first `symdfl run`), or the first pass also pays
for the code generation.  The two reports must be the same but for the wall-time line: the
script says whether they are.
"""

import re
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path


def _timed_run(case, out: Path, points):
    """(stage name -> seconds) of one main job, from the progress lines it prints."""
    import symdfl.report.mainjob as mj
    marks, original = [], mj._progress

    def progress(msg):
        marks.append((time.perf_counter(), msg.strip()))
    mj._progress = progress
    try:
        t0 = time.perf_counter()
        mj.run(case, out, audit_points=points)
        t1 = time.perf_counter()
    finally:
        mj._progress = original
    stages = [(t, m) for t, m in marks if re.match(r"\[\d/5\]|comparison|certified", m)]
    stages.append((t1, "end"))
    return {m.split(":")[0].split("(")[0].strip(): b - a
            for (a, m), (b, _) in zip(stages[:-1], stages[1:])} | {"whole job": t1 - t0}


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default="wang1997")
    ap.add_argument("--scenarios", default=None)
    ap.add_argument("--points", type=int, default=None)
    args = ap.parse_args()
    import os
    from symdfl import parallel
    from symdfl.data.load import load_case
    case = load_case(args.case)
    if args.scenarios:                      # as `symdfl run --scenarios` does
        case = replace(case, scenarios=tuple(case.scenario(x) for x in args.scenarios.split(",")))
    with tempfile.TemporaryDirectory() as d:
        default = parallel.default_workers
        parallel.default_workers = lambda jobs: 1
        try:
            one = _timed_run(case, Path(d) / "one", args.points)
        finally:
            parallel.default_workers = default
        many = _timed_run(case, Path(d) / "many", args.points)
        same = [ln for ln in (Path(d) / "one" / "report.md").read_text().splitlines()
                if not ln.startswith("Wall time")] == \
               [ln for ln in (Path(d) / "many" / "report.md").read_text().splitlines()
                if not ln.startswith("Wall time")]
    print(f"{case.name}: {len(case.scenarios)} scenarios, {os.cpu_count()} cores")
    print(f"{'stage':48s} {'1 process (s)':>14s} {'workers (s)':>12s} {'ratio':>6s}")
    for k in one:
        print(f"{k:48s} {one[k]:14.1f} {many.get(k, float('nan')):12.1f} "
              f"{one[k] / many[k] if many.get(k) else float('nan'):6.2f}")
    print("reports the same (but the wall-time line):", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
