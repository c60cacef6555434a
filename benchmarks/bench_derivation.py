"""Time to build the symbolic model and derive the DFL law, against n.

Run: python benchmarks/bench_derivation.py
Baseline: the paper's example (n = 2 machines + infinite bus), in the same run.
The symbolic build does not depend on the network values (the network is an
input of the Functions), so "random networks" enter in the evaluation column:
the law evaluated at 1000 random states on a random dense reduced network.
"""

import time

import numpy as np


def fresh(n):
    from symdfl.symbolic import dfl, model
    model.build_model.cache_clear()
    model._swing.cache_clear()
    dfl.derive.cache_clear()
    t = time.perf_counter()
    d = dfl.derive(n)
    return d, time.perf_counter() - t


def evaluate(d, n, rng):
    from symdfl.symbolic.model import MACHINE_FIELDS
    B = rng.uniform(0.1, 1.0, (n + 1, n + 1))
    B = (B + B.T) / 2
    np.fill_diagonal(B, -B.sum(axis=1) - 0.5)
    mach = np.tile([1.0, 4.0, 5.0, 1.8, 0.25, 7.0, 1.0, 0.0, 1.0, 314.159], (n, 1))
    assert mach.shape[1] == len(MACHINE_FIELDS)
    N = 1000
    X = np.vstack([rng.uniform(0, 1, (n, N)), rng.uniform(-1, 1, (n, N)), rng.uniform(0.9, 1.2, (n, N))])
    F = d.law.map(N)
    t = time.perf_counter()
    F(x=X, v=np.zeros((n, N)), mach=mach, G=np.zeros_like(B), B=B, e_inf=[1.0, 0.0])
    return time.perf_counter() - t


def main():
    import casadi  # noqa: F401  (import time is not part of the measurement)
    rng = np.random.default_rng(0)
    rows = []
    for n in (2, 10, 39, 100):
        d, t_build = fresh(n)
        t_eval = evaluate(d, n, rng)
        rows.append((n, t_build, t_eval))
    base = rows[0]
    print(f"{'n':>4s} {'build+derive (s)':>17s} {'ratio':>7s} {'law at 1000 pts (s)':>20s} {'ratio':>7s}")
    for n, tb, te in rows:
        print(f"{n:4d} {tb:17.3f} {tb / base[1]:7.1f} {te:20.4f} {te / base[2]:7.1f}")


if __name__ == "__main__":
    main()
