"""Code generation and compilation against n: the closed-loop roll-out (switch-locating RK4)
in three forms, and the Rodas4 roll-out that symdfl uses above SX_MAX_N machines.

Run: python benchmarks/bench_codegen.py [--max-n N]
RK4 forms: the right-hand side as MX matrix-vector products (``MX``), the same expanded to SX
(``SX``: dense scalar sums; symdfl uses it up to n = SX_MAX_N), and the machine-level part built
once for one machine and mapped over n (``map``: what symdfl uses above SX_MAX_N).  Rodas4
(``rodas4``): the mapped loop, its Jacobian by the chain rule, CasADi's QR, 128 attempts per
roll-out.  Compiles into a temporary cache so nothing is reused; -O2.  The first row (n = 2,
MX) is the baseline of the ratio column.
"""

import argparse
import os
import tempfile
import time

import numpy as np


def _rk4_roll(n, form, chunk):
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.steps import switched_step
    from symdfl.symbolic.closedloop import closed_loop
    rhs = closed_loop(n, "dfl", mapped=form == "map")
    step = switched_step(rhs.expand() if form == "SX" else rhs, n,
                         depth=DEFAULT_OPTIONS.switch_depth_for(n))
    return step.mapaccum(f"bench_{form}_{n}", chunk)


def _time_rk4(c, n, chunk):
    from symdfl.symbolic.closedloop import Layout
    rng = np.random.default_rng(0)
    p = rng.uniform(0.1, 1, Layout(n).size)
    x = np.r_[np.full(n, 0.5), np.zeros(n), np.ones(n)]
    hv = np.full((1, chunk), 1e-3)
    c.function(x, hv, p)
    reps = 20
    t = time.perf_counter()
    for _ in range(reps):
        c.function(x, hv, p)
    return (time.perf_counter() - t) / reps / chunk * 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=100)
    args = ap.parse_args()
    os.environ["SYMDFL_CACHE"] = tempfile.mkdtemp(prefix="symdfl-bench-")
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.integrators import rodas_integrator
    from symdfl.symbolic.codegen import compile_function
    chunk = DEFAULT_OPTIONS.chunks[0]
    print(f"{'n':>4s} {'form':>6s} {'codegen+compile (s)':>20s} {'ratio':>6s} {'C bytes':>10s} "
          f"{'us/step':>9s}")
    base = None
    for n in (k for k in (2, 10, 39, 100, 200) if k <= args.max_n):
        for form in ("MX", "SX", "map", "rodas4"):
            if form == "SX" and n > 39:
                print(f"{n:4d} {form:>6s} {'skipped (dense SX sums, see BENCHMARKS.md)':>20s}")
                continue
            if form == "rodas4" and n <= DEFAULT_OPTIONS.sx_max_n:
                continue
            if form in ("MX", "SX", "map") and n > 100:
                continue
            t = time.perf_counter()
            if form == "rodas4":
                c = rodas_integrator(n, "dfl").roll
                us = float("nan")
            else:
                c = compile_function(_rk4_roll(n, form, chunk))
            tc = time.perf_counter() - t
            if form != "rodas4":
                us = _time_rk4(c, n, chunk)
            base = base or tc
            print(f"{n:4d} {form:>6s} {tc:20.2f} {tc / base:6.1f} {c.code_bytes:10d} {us:9.2f}",
                  flush=True)


if __name__ == "__main__":
    main()
