"""A compiled explicit adaptive integrator: Dormand-Prince 5(4), generated to C.

Where the closed loop is not stiff (the paper's gains on the three-machine example: the
fastest mode allows RK4 steps above 5 ms), a fixed step wastes work on the slow, smooth parts
of the transient.  Dormand & Prince's pair (J. Comput. Appl. Math. 6, 1980, 19-26; the
coefficients of Hairer, Norsett & Wanner, *Solving ODEs I*, 2nd ed., 1993, Table II.5.2) takes
an order-5 step with an embedded order-4 error estimate, seven evaluations of the right-hand
side per attempt (the first-same-as-last evaluation is recomputed at the next attempt's start,
which keeps the carried state that of :mod:`.adaptive`).  Step control and the limiter's kinks
are :mod:`.adaptive`'s; the switching functions are read at the stage points c = 0, 1/5, 3/10,
4/5, 8/9 and at the new state.  Samples inside long steps come from the pair's order-4 dense
output (:data:`P`; cubic Hermite interpolation, which Rodas4 uses, is not accurate enough for
this method's longer steps: 3e-6 rad on the example at 20 ms spacing).
"""

from __future__ import annotations

import casadi as ca

from .adaptive import attempt, start_and_stage

#: Stage times c and the row-wise coefficients a of the Butcher tableau.
C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
A = ((),
     (1 / 5,),
     (3 / 40, 9 / 40),
     (44 / 45, -56 / 15, 32 / 9),
     (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
     (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
     (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
#: The order-5 weights (the last row of A: the seventh stage is at the new state) and the
#: error weights b5 - b4.
B5 = A[6] + (0.0,)
E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
#: The order-4 dense output (Shampine's, as in scipy's RK45): x(t + s h) = x + h sum_j k_j
#: sum_m P[j][m] s^(m+1), m = 0..3; continuous across steps and exact at s = 1.
P = ((1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
     (0.0, 0.0, 0.0, 0.0),
     (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
     (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
     (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632),
     (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
     (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423))
#: The local order of the error estimate (the order-4 solution's local error is O(h^5)).
ORDER_EST = 5.0
#: Stages whose switching functions locate kinks, in time order (stage 6 would repeat stage
#: 5's time; stage 7's point is the new state).
SW_STAGES = (0, 1, 2, 3, 4, 6)


def _core(f: ca.Function) -> ca.Function:
    """(x, p, h) -> [x_new; error estimate; switching functions at the stage points; 0; y_x;
    f0; Q_1 .. Q_4]: the seven stages of one step and its dense output's coefficients."""
    nx, n_p = f.size1_in(0), f.size1_in(1)
    start, stage = start_and_stage(f, with_jacobian=False)
    x, p, h = ca.MX.sym("x", nx), ca.MX.sym("p", n_p), ca.MX.sym("h")
    f0, y0, sw0 = start(x, p)
    K, sws = [f0], {0: sw0}
    for i in range(1, 7):
        xi = x + h * sum(a * K[j] for j, a in enumerate(A[i]) if a != 0.0)
        fi, sws[i] = stage(xi, p)
        K.append(fi)
    x_new = x + h * sum(b * k for b, k in zip(B5, K, strict=True) if b != 0.0)
    err_v = h * sum(e * k for e, k in zip(E, K, strict=True) if e != 0.0)
    Q = [h * sum(P[j][m] * K[j] for j in range(7) if P[j][m] != 0.0) for m in range(4)]
    return ca.Function(f"{f.name()}_dopri5_core", [x, p, h],
                       [ca.vertcat(x_new, err_v, *(sws[i] for i in SW_STAGES), 0, y0, f0, *Q)])


def dopri5_attempt(f: ca.Function, *, stages: int = 1, guard: bool = False) -> ca.Function:
    """(s, p, c) -> (s_next, y): one Dormand-Prince 5(4) step attempt
    (:func:`symdfl.sim.adaptive.attempt`).

    Parameters
    ----------
    f : casadi.Function
        The closed loop ``f(x, p) -> (xdot, y_x, sw)``: its outputs at x and its switching
        functions.
    stages : int
        Network stages per call (:func:`symdfl.sim.adaptive.attempt`).
    guard : bool
        y_x's last entry is the law's guard flag (:func:`symdfl.sim.adaptive.attempt`).
    """
    return attempt(_core(f), nx=f.size1_in(0), ny=f.size1_out(1), nsw=f.size1_out(2),
                   alpha=[C[i] for i in SW_STAGES], order=ORDER_EST, name=f"{f.name()}_dopri5",
                   ndense=4 * f.size1_in(0), stages=stages, guard=guard)
