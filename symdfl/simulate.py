"""Closed-loop transient simulation with generated C code.

The plant is the *original* model (1)-(10) with saturation where the case has
it; the controller is the derived DFL law (15) fed by the plant's outputs and
the linear loop v = v0 - K z (23), z = [delta - delta0, omega, Pe - Pm0],
with E_f = k_c u clipped to [Ef_min, Ef_max].  ``v0`` makes the start
bumpless: it is the constant that gives E_f = E_f0 at the pre-fault steady
state (zero without saturation; with saturation it is the part of E_f0 that
the law, which ignores saturation, would otherwise miss).

Integration: classical Runge-Kutta 4 with a fixed step, per stage, with the
stage length divided into whole steps so that every event lands exactly on a
step boundary.  The step and a roll-out of ``CHUNK`` steps (``mapaccum``) are
generated to C and compiled once (``symdfl.codegen``).  Padding steps have
h = 0 and leave the state unchanged.

Loss of synchronism: the run stops when two internal nodes (machines or the
infinite bus) are more than ``LOS_DEG`` apart.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from .case import Case
from .codegen import Compiled, compile_function
from .dfl import derive
from .model import MACHINE_FIELDS, build_model, infinite_bus_phasor, machine_params
from .stages import PreparedScenario, prepare

#: RK4 step (s) bound; see BENCHMARKS.md / tests for the accuracy it gives.
H_MAX = 2.0e-3
#: Steps per call of the compiled roll-out.
CHUNK = 250
#: Loss of synchronism: largest angle between two internal nodes (deg).
LOS_DEG = 180.0
#: Guard of the law's singularity: |I_q| is kept at least this (p.u.).
IQ_GUARD = 1e-3
#: Settling: |delta - delta_final| stays below this (deg) from the settling time on.
SETTLE_DEG = 1.0

#: ``robust``: the gains symdfl designs (``symdfl.robust``); ``paper``: the printed
#: gains; ``none``: constant E_f = E_f0.
CONTROLLERS = ("robust", "paper", "none")
#: h * |fastest closed-loop eigenvalue| is kept at or below this (RK4's real-axis
#: stability limit is 2.785; high-gain designs make the loop stiff).
RK4_STAB = 1.0


@dataclass(frozen=True)
class Layout:
    """Positions of the parameters in the packed vector ``p`` of the step function."""

    n: int

    @property
    def parts(self) -> tuple[tuple[str, tuple[int, int]], ...]:
        n, m = self.n, len(MACHINE_FIELDS)
        return (("mach", (n, m)), ("mach_law", (n, m)), ("G", (n + 1, n + 1)),
                ("B", (n + 1, n + 1)), ("e_inf", (2, 1)), ("K", (n, 3)), ("delta_ref", (n, 1)),
                ("v0", (n, 1)), ("u0", (n, 1)), ("Ef_min", (n, 1)), ("Ef_max", (n, 1)))

    @property
    def size(self) -> int:
        return sum(r * c for _, (r, c) in self.parts)

    def unpack(self, p: ca.MX) -> dict[str, ca.MX]:
        out, k = {}, 0
        for name, (r, c) in self.parts:
            out[name] = ca.reshape(p[k:k + r * c], r, c)
            k += r * c
        return out

    def pack(self, **vals: np.ndarray) -> np.ndarray:
        chunks = []
        for name, (r, c) in self.parts:
            a = np.asarray(vals[name], dtype=float).reshape(r, c)
            chunks.append(a.reshape(-1, order="F"))     # CasADi is column-major
        return np.concatenate(chunks)


def _closed_loop(n: int, controller: str) -> ca.Function:
    """rhs(x, p) -> (xdot, Pe, Vt, Ef, guard) for the 'dfl' or 'const' controller."""
    model, deriv, lay = build_model(n), derive(n), Layout(n)
    x, p = ca.MX.sym("x", 3 * n), ca.MX.sym("p", lay.size)
    P = lay.unpack(p)
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    I_re, I_im = model.network(delta, Eq_p, P["G"], P["B"], P["e_inf"])
    kc = P["mach"][:, MACHINE_FIELDS.index("kc")]
    if controller == "dfl":
        Pe = Eq_p * (I_re * ca.cos(delta) + I_im * ca.sin(delta))
        Pm = P["mach_law"][:, MACHINE_FIELDS.index("Pm")]
        z = ca.horzcat(delta - P["delta_ref"], omega, Pe - Pm)
        v = P["v0"] - ca.sum2(P["K"] * z)                         # (23)
        _, b_loc, numer = deriv.law_local(delta, omega, Eq_p, I_re, I_im, v, P["mach_law"])
        kc_l = P["mach_law"][:, MACHINE_FIELDS.index("kc")]
        Td0_l = P["mach_law"][:, MACHINE_FIELDS.index("Td0_p")]
        b_min = kc_l * IQ_GUARD / Td0_l                           # b = k_c I_q / T'd0
        guard = ca.fabs(b_loc) < b_min
        b_g = ca.if_else(guard, ca.if_else(b_loc >= 0, b_min, -b_min), b_loc)
        u_raw = numer / b_g                                       # (15), guarded
        guard_any = ca.mmax(guard)
    else:
        u_raw = P["u0"]
        guard_any = ca.MX(0)
    Ef = ca.fmin(ca.fmax(kc * u_raw, P["Ef_min"]), P["Ef_max"])  # excitation limits
    xdot, Pe, _, _, _, Vt = model.plant(x, Ef / kc, P["mach"], P["G"], P["B"], P["e_inf"])
    return ca.Function(f"rhs_{controller}_{n}", [x, p], [xdot, Pe, Vt, Ef, guard_any],
                       ["x", "p"], ["xdot", "Pe", "Vt", "Ef", "guard"])


def rk4_step(rhs: ca.Function, n: int) -> ca.Function:
    """One RK4 step: (x, h, p) -> (x_next, y) with y = [Pe; Vt; Ef; guard] at x
    (guard: 1 if the singularity guard acted in any of the four stages)."""
    x, h, p = ca.MX.sym("x", 3 * n), ca.MX.sym("h"), ca.MX.sym("p", Layout(n).size)
    k1, Pe, Vt, Ef, g1 = rhs(x, p)
    k2, *_, g2 = rhs(x + h / 2 * k1, p)
    k3, *_, g3 = rhs(x + h / 2 * k2, p)
    k4, *_, g4 = rhs(x + h * k3, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    g = ca.fmax(ca.fmax(g1, g2), ca.fmax(g3, g4)) * (h > 0)
    return ca.Function(f"{rhs.name()}_rk4", [x, h, p], [x_next, ca.vertcat(Pe, Vt, Ef, g)],
                       ["x", "h", "p"], ["x_next", "y"])


@lru_cache(maxsize=32)
def integrator(n: int, controller: str, *, backend: str = "c") -> tuple[Compiled, Compiled]:
    """(roll-out of CHUNK steps, single step), compiled (or VM with ``backend='vm'``)."""
    step = rk4_step(_closed_loop(n, controller), n)
    roll = step.mapaccum(f"{step.name()}_roll{CHUNK}", CHUNK)
    if backend == "vm":
        return (Compiled(roll, "vm", None, False, 0.0, 0), Compiled(step, "vm", None, False, 0.0, 0))
    return compile_function(roll), compile_function(step)


@dataclass
class Trajectory:
    """A simulated run; arrays over time (rows) and machines (columns)."""

    case: str
    scenario: str
    controller: str
    t: np.ndarray
    delta: np.ndarray
    omega: np.ndarray
    Eq_p: np.ndarray
    Pe: np.ndarray
    Vt: np.ndarray
    Ef: np.ndarray
    machines: tuple[str, ...]
    stable: bool
    reason: str
    guard_events: int
    t_end: float
    wall_time_s: float
    backend: str
    v0: np.ndarray
    angle_ref: float
    events: tuple[float, ...] = field(default_factory=tuple)

    def summary(self, case: Case) -> dict:
        """The JSON summary of ``symdfl simulate --json``."""
        deg = np.degrees(self.delta - self.angle_ref)
        dev = np.abs(deg - deg[0])
        dt = np.diff(self.t, append=self.t[-1])
        Efmin = np.array([m.Ef_min for m in case.machines])
        Efmax = np.array([m.Ef_max for m in case.machines])
        at_lim = (np.isclose(self.Ef, Efmin, atol=1e-9) | np.isclose(self.Ef, Efmax, atol=1e-9))
        out = {"scenario": self.scenario, "controller": self.controller, "stable": self.stable,
               "reason": self.reason, "t_end": float(self.t[-1]),
               "max_delta_dev_deg": {m: float(dev[:, i].max()) for i, m in enumerate(self.machines)},
               "settling_time_s": {m: settling_time(self.t, deg[:, i]) if self.stable else None
                                   for i, m in enumerate(self.machines)},
               "Ef_at_limit_s": {m: float((dt * at_lim[:, i]).sum()) for i, m in enumerate(self.machines)},
               "guard_events": self.guard_events, "wall_time_s": self.wall_time_s,
               "backend": self.backend}
        return out


def settling_time(t: np.ndarray, deg: np.ndarray, band: float = SETTLE_DEG) -> float | None:
    """Last time |delta - delta(t_end)| leaves ``band`` degrees (None if never inside)."""
    out = np.flatnonzero(np.abs(deg - deg[-1]) > band)
    if out.size == 0:
        return 0.0
    k = out[-1] + 1
    return float(t[k]) if k < t.size else None


def controller_gains(case: Case, controller: str, K: np.ndarray | None = None) -> np.ndarray:
    """K (n x 3) of a controller: ``K`` if given, else the printed gains (``paper``),
    the robust design of the case (``robust``), or zeros (``none``, unused)."""
    from .errors import DataError
    if K is not None:
        K = np.asarray(K, dtype=float)
        if K.shape != (case.n, 3) or not np.all(np.isfinite(K)):
            raise DataError(f"K: expected a finite {case.n} x 3 gain matrix, got shape {K.shape}")
        return K
    if controller == "paper":
        if case.paper_gains is None:
            raise DataError(f"{case.source}: paper_gains: controller 'paper' needs a "
                            f"[paper_gains] table in the case")
        return np.array(case.paper_gains, dtype=float)
    if controller == "robust":
        from .robust import design_case
        return design_case(case, search=False).K
    return np.zeros((case.n, 3))


def step_bound(case: Case, K: np.ndarray, mach_law: np.ndarray) -> float:
    """Largest RK4 step for the linear closed loop: h |lambda_max(A_i - B_i K_i)| <= RK4_STAB."""
    from .dfl import linear_matrices
    A, B = linear_matrices(derive(case.n), mach_law)
    rho = max(np.abs(np.linalg.eigvals(A[i] - np.outer(B[i], K[i]))).max() for i in range(case.n))
    return RK4_STAB / rho


def simulate(case: Case, scenario: str, controller: str, *, K: np.ndarray | None = None,
             t_end: float | None = None, h_max: float = H_MAX, backend: str = "c",
             prepared: PreparedScenario | None = None,
             Td0_scale: np.ndarray | float = 1.0, saturation: bool = True) -> Trajectory:
    """Simulate one scenario with one controller.

    Parameters
    ----------
    controller : {"robust", "paper", "none"}
    K : ndarray (n, 3), optional
        Gains that replace the controller's own (the DFL law is kept).
    t_end : float, optional
        End time (s); default the scenario's.
    backend : {"c", "vm"}
        Generated C (default) or CasADi's virtual machine.
    Td0_scale, saturation
        Plant perturbations (the law keeps the nominal T'd0 and ignores saturation).
    """
    from .errors import DataError
    if controller not in CONTROLLERS:
        raise DataError(f"controller: unknown controller {controller!r} "
                        f"(choose from {', '.join(CONTROLLERS)})")
    prep = prepared or prepare(case, scenario)
    sc, op, stages = prep.scenario, prep.op, prep.stages
    t_end = sc.t_end if t_end is None else float(t_end)
    if not t_end > 0:
        raise DataError(f"t_end: must be > 0, got {t_end}")
    n = case.n
    Kc = controller_gains(case, controller, K)
    kind = "const" if controller == "none" else "dfl"
    roll, step = integrator(n, kind, backend=backend)
    lay = Layout(n)
    mach = machine_params(case, op.Pm0, saturation=saturation, Td0_scale=Td0_scale)
    mach_law = machine_params(case, op.Pm0, saturation=False)
    kc = np.array([m.kc for m in case.machines])
    common = dict(mach=mach, mach_law=mach_law, e_inf=infinite_bus_phasor(case), K=Kc,
                  delta_ref=op.delta0, u0=op.Ef0 / kc,
                  Ef_min=[m.Ef_min for m in case.machines], Ef_max=[m.Ef_max for m in case.machines])
    x0 = np.r_[op.delta0, np.zeros(n), op.Eq_p0]
    v0 = np.zeros(n)
    if kind == "dfl":
        v0 = _bumpless_v0(case, op, stages[0], mach_law, x0)
        h_max = min(h_max, step_bound(case, Kc, mach_law))
    t0 = time.perf_counter()
    bounds = [s.t_start for s in stages if s.t_start < t_end] + [t_end]
    ts, xs, ys = [], [], []
    x = x0.copy()
    stable, reason, guard = True, "stable to t_end", 0
    for k, st in enumerate(stages[:len(bounds) - 1]):
        ta, tb = bounds[k], bounds[k + 1]
        N = max(1, math.ceil((tb - ta) / h_max - 1e-9))
        h = (tb - ta) / N
        p = lay.pack(G=st.G, B=st.B, v0=v0, **common)
        done = 0
        while done < N:
            m = min(CHUNK, N - done)
            hv = np.zeros((1, CHUNK))
            hv[0, :m] = h
            X, Y = roll.function(x, hv, p)
            X, Y = np.asarray(X)[:, :m], np.asarray(Y)[:, :m]
            ts.append(ta + h * np.arange(done, done + m))
            xs.append(np.column_stack([x, X[:, :-1]]))
            ys.append(Y)
            guard += int(Y[-1].sum())
            x = X[:, -1]
            done += m
            bad = _lost(xs[-1], n, infinite_bus_phasor(case))
            if bad:
                stable, reason = False, bad
                break
        if not stable:
            break
    # the last state reached (t_end, or where the run stopped)
    t_last = ta + h * done
    y_end = np.asarray(step.function(x, 0.0, p)[1]).ravel()
    ts.append(np.array([t_last]))
    xs.append(x[:, None])
    ys.append(y_end[:, None])
    wall = time.perf_counter() - t0
    t = np.concatenate(ts)
    X = np.hstack(xs).T
    Y = np.hstack(ys).T
    if not stable:        # cut at the first sample past the threshold
        k = _first_lost_index(X, n, infinite_bus_phasor(case))
        t, X, Y = t[:k + 1], X[:k + 1], Y[:k + 1]
    return Trajectory(case.name, sc.name, controller, t, X[:, :n], X[:, n:2 * n], X[:, 2 * n:],
                      Y[:, :n], Y[:, n:2 * n], Y[:, 2 * n:3 * n], case.machine_names, stable,
                      reason, guard, float(t[-1]), wall, roll.backend, v0,
                      case.infinite_bus.angle, tuple(bounds[1:-1]))


def _spread_deg(delta_rows: np.ndarray, e_inf: np.ndarray) -> np.ndarray:
    """Largest angle between two internal nodes (machines and infinite bus), per row (deg)."""
    ang = np.column_stack([delta_rows, np.full(delta_rows.shape[0], math.atan2(e_inf[1], e_inf[0]))])
    return np.degrees(ang.max(axis=1) - ang.min(axis=1))


def _lost(Xcols: np.ndarray, n: int, e_inf: np.ndarray) -> str:
    if not np.all(np.isfinite(Xcols)):
        return "integration produced a non-finite state (run stopped)"
    spread = _spread_deg(Xcols[:n].T, e_inf)
    if spread.max() > LOS_DEG:
        k = int(np.argmax(spread > LOS_DEG))
        return f"loss of synchronism: angle spread {spread[k]:.0f} deg > {LOS_DEG:.0f} deg"
    return ""


def _first_lost_index(X: np.ndarray, n: int, e_inf: np.ndarray) -> int:
    spread = _spread_deg(X[:, :n], e_inf)
    bad = ~np.isfinite(spread) | (spread > LOS_DEG)
    return int(np.argmax(bad)) if bad.any() else X.shape[0] - 1


def _bumpless_v0(case: Case, op, net, mach_law, x0) -> np.ndarray:
    """v such that the law gives E_f0 at the pre-fault state (the law is affine in v)."""
    deriv = derive(case.n)
    kw = {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": infinite_bus_phasor(case)}
    u_0 = np.asarray(deriv.law(x=x0, v=np.zeros(case.n), mach=mach_law, **kw)["u"]).ravel()
    u_1 = np.asarray(deriv.law(x=x0, v=np.ones(case.n), mach=mach_law, **kw)["u"]).ravel()
    kc = np.array([m.kc for m in case.machines])
    return (op.Ef0 / kc - u_0) / (u_1 - u_0)
