"""Code generation and compilation of the closed-loop roll-out (switch-locating RK4), against n.

Run: python benchmarks/bench_codegen.py
Compares the right-hand side as MX matrix-vector products with the same right-hand
side expanded to SX (dense scalar sums; symdfl uses it up to n = SX_MAX_N).
Compiles into a temporary cache so nothing is reused; -O2.
"""

import os
import tempfile
import time

import numpy as np


def main():
    os.environ["SYMDFL_CACHE"] = tempfile.mkdtemp(prefix="symdfl-bench-")
    from symdfl.symbolic.codegen import compile_function
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.steps import switched_step
    from symdfl.symbolic.closedloop import Layout, closed_loop
    CHUNK = DEFAULT_OPTIONS.chunks[0]
    print(f"{'n':>4s} {'form':>4s} {'codegen+compile (s)':>20s} {'C bytes':>10s} {'us/step':>9s}")
    for n in (2, 10, 39, 100):
        for form in ("MX", "SX"):
            if form == "SX" and n > 39:
                print(f"{n:4d} {form:>4s} {'skipped (dense SX sums, see BENCHMARKS.md)':>20s}")
                continue
            rhs = closed_loop(n, "dfl")
            step = switched_step(rhs if form == "MX" else rhs.expand(), n,
                                 depth=DEFAULT_OPTIONS.switch_depth_for(n))
            roll = step.mapaccum(f"bench_{form}_{n}", CHUNK)
            t = time.perf_counter()
            c = compile_function(roll)
            tc = time.perf_counter() - t
            lay = Layout(n)
            rng = np.random.default_rng(0)
            p = rng.uniform(0.1, 1, lay.size)
            x = np.r_[np.full(n, 0.5), np.zeros(n), np.ones(n)]
            hv = np.full((1, CHUNK), 1e-3)
            c.function(x, hv, p)
            reps = 20
            t = time.perf_counter()
            for _ in range(reps):
                c.function(x, hv, p)
            us = (time.perf_counter() - t) / reps / CHUNK * 1e6
            print(f"{n:4d} {form:>4s} {tc:20.2f} {c.code_bytes:10d} {us:9.2f}")


if __name__ == "__main__":
    main()
