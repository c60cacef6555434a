"""SPEC.md's reading of (21)-(23) on the paper's example: which v_i admit a solution, and the gains.

Run: python examples/riccati_reading.py
Paper's choices: v_i = 0.2, lambda = 0.99, Q_1 = diag(500, 10, 2000), Q_2 = diag(500, 10, 3000),
|Pe1|max = 1.4, |Pe2|max = 1.5, T'd0 uncertainty 10 %, E_f ceiling 5 E_q.  Interconnection
weights on x_i: W_i = diag(2, 2, 0) (W1 from i's own and j's Assumption, W2 from j's and the
self term).  Printed gains: [-40.19, -13.24, 84.58], [-31.07, -12.71, 77.89].
"""

import numpy as np

from symdfl.case import load_case
from symdfl.dfl import derive, linear_matrices
from symdfl.errors import RiccatiError
from symdfl.model import machine_params
from symdfl.robust import bounds, gain, riccati_matrices, solve_are


def main():
    case = load_case("wang1997")
    A, B = linear_matrices(derive(case.n), machine_params(case, np.array([1.1, 1.0])))
    Td0 = np.array([m.Td0_p for m in case.machines])
    bd = bounds(list(case.machine_names), Td0, np.array([1.4, 1.5]), Td0_uncertainty=0.1,
                Ef_ceiling_factor=5.0)
    Q = [np.diag([500.0, 10.0, 2000.0]), np.diag([500.0, 10.0, 3000.0])]
    e3 = np.array([[0.0], [0.0], [1.0]])
    print(f"{'machine':8s} {'v':>6s}  result")
    for i, name in enumerate(case.machine_names):
        b = bd[i]
        gsum = sum(g * g for g in b.gamma1.values()) + sum(g * g for g in b.gamma2.values())
        for v in (0.2, 0.1, 0.07, 0.06, 0.05, 0.03):
            Bbar = e3 @ e3.T * (b.mu ** 2 / v ** 2 + gsum / 0.99)
            At, S, Qt = riccati_matrices(A[i], B[i], v, Bbar, Q[i], np.diag([2.0, 2.0, 0.0]))
            try:
                P = solve_are(At, S, Qt, what=name)
            except RiccatiError as exc:
                print(f"{name:8s} {v:6.2f}  {exc}")
                continue
            K = gain(B[i], P, v)
            print(f"{name:8s} {v:6.2f}  K = [{K[0]:.2f}, {K[1]:.2f}, {K[2]:.2f}]  "
                  f"(v^-2 B^T B = {(B[i] @ B[i]) / v ** 2:.3f} vs B-bar_33 = {Bbar[2, 2]:.3f})")
    print("printed: G1 [-40.19, -13.24, 84.58], G2 [-31.07, -12.71, 77.89]")


if __name__ == "__main__":
    main()
