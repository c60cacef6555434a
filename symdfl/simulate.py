"""Closed-loop transient simulation with generated C code.

The plant is the *original* model (1)-(10) with saturation where the case has
it; the controller is the derived DFL law (15) fed by the plant's outputs and
the linear loop v = v0 - K z (23), z = [delta - delta0, omega, Pe - Pm0],
with E_f = k_c u clipped to [Ef_min, Ef_max].  ``v0`` makes the start
bumpless: it is the constant that gives E_f = E_f0 at the pre-fault steady
state (zero without saturation; with saturation it is the part of E_f0 that
the law, which ignores saturation, would otherwise miss).

Integration, per stage (every event lands on a stage boundary), by one of:

- ``rk4``: classical Runge-Kutta 4 with a fixed step, the stage length divided into
  whole steps, limiter switches located inside a step.  The step and a roll-out of
  ``CHUNK`` steps (``mapaccum``) are generated to C and compiled once
  (``symdfl.codegen``).  Padding steps have h = 0 and leave the state unchanged.
- ``rodas4``: the stiff, adaptive Rodas4 of ``symdfl.rosenbrock`` (rtol = atol =
  ``RODAS_TOL``, steps of at most ``RODAS_H_MAX``), also generated to C.
- ``auto`` (default): ``rodas4`` where the closed loop is stiff for RK4 (its fastest
  mode would hold RK4 below ``STIFF_H``) and n <= ``SX_MAX_N``, else ``rk4``.

Rodas4's samples are its accepted steps, with cubic Hermite points (``RODAS_DT_OUT``)
inside longer steps; RK4's are its steps.

Loss of synchronism: the run stops when two internal nodes (machines or the
infinite bus) are more than ``LOS_DEG`` apart.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from .case import Case
from .codegen import Compiled, compile_function
from .dfl import derive
from .model import MACHINE_FIELDS, build_model, infinite_bus_phasor, machine_params
from .rosenbrock import hermite_basis
from .stages import PreparedScenario, prepare

#: Step bound (s).  With the limiter switches located, 5 ms keeps the delta error against
#: Radau (rtol 1e-10) below 2.6e-7 rad on every built-in scenario and controller
#: (tests/test_accuracy.py); 10 ms gives 4.1e-6 in case 1 without control (the run that
#: loses synchronism), so 5 ms is the largest round step that meets 1e-6 rad.
H_MAX = 5.0e-3
#: Step bound (s) with the conventional exciters (``avr``, ``avr_pss``).  The high-gain AVR
#: leaves case 3 (line 0.05) nearly undamped with E_f hitting both limits >1000 times; there
#: the delta error against Radau is 1.2e-6 rad at 5 ms, 6.1e-7 at 4 ms, 2.5e-7 at 2.5 ms.
H_MAX_EXC = 2.5e-3
#: Sizes of the compiled roll-outs: a stage of N steps uses N // 400 calls of the
#: large one and pads the rest with the small one (padding steps have h = 0 and are
#: short-circuited, but still cost about 1 us each).
CHUNKS = (400, 40)
CHUNK = CHUNKS[0]
#: Up to this many machines the right-hand side is expanded to SX (faster per step,
#: still small code); above it stays MX matrix-vector (BENCHMARKS.md).
SX_MAX_N = 12
#: Loss of synchronism: largest angle between two internal nodes (deg).
LOS_DEG = 180.0
#: Guard of the law's singularity: |I_q| is kept at least this (p.u.).
IQ_GUARD = 1e-3
#: Settling: |delta - delta_final| stays below this (deg) from the settling time on.
SETTLE_DEG = 1.0

#: ``robust``: the gains symdfl designs (``symdfl.robust``); ``paper``: the printed
#: gains; ``none``: constant E_f = E_f0; ``lqr``: the linear baseline of
#: ``symdfl.baselines`` (no DFL law, E_f = E_f0 - K z); ``avr``: a static exciter with a
#: high-gain AVR on V_t; ``avr_pss``: the same with a speed-input PSS (``symdfl.exciter``).
CONTROLLERS = ("robust", "paper", "none", "lqr", "avr", "avr_pss")
#: h * |fastest closed-loop eigenvalue| is kept at or below this.  RK4 is stable up to
#: 2.785, but accurate to 1e-6 rad only well below it: on case 1 with the robust design
#: (fast mode -1392 1/s) the delta error is 2.5e-6 at 1.0, 1.8e-7 at 0.5, 1.1e-8 at 0.25.
RK4_STAB = 0.4


#: ``auto`` integrates with Rodas4 when RK4's stability-limited step is below this (s):
#: the robust designs.  Measured (BENCHMARKS.md): built-in case 1 (RK4 step 0.29 ms, 17,405
#: steps) 24-41 ms with RK4, 2.3-3.2 ms with Rodas4; 39-bus (79 us) 0.8 s against ~8 ms.
STIFF_H = 1.0e-3
#: Rodas4's tolerance (rtol = atol): delta error <= 1.1e-7 rad against Radau (rtol 1e-12)
#: on the 39-bus robust runs and the built-in scenarios (tests/test_rosenbrock.py).
RODAS_TOL = 1.0e-7
#: Rodas4's largest step (s).
RODAS_H_MAX = 0.1
#: Output spacing of Rodas4 runs (s): longer steps get cubic Hermite samples in between
#: (settling times and V_t recovery are read from the samples).
RODAS_DT_OUT = 0.02
#: Rodas4's first step in each stage (s); the step control adapts it from there.
RODAS_H0 = 1.0e-4
#: Rodas4 gives up (SolverError) when its step falls below this (s).
RODAS_H_MIN = 1.0e-10
#: Attempts per compiled Rodas4 roll-out.
RODAS_ROLL = 128
#: Rodas4 gives up (SolverError) after this many attempts in one run (a run that needs
#: them is not progressing: 10 s of the 39-bus case take about 700).
RODAS_MAX_ATTEMPTS = 1_000_000
#: The integrators ``simulate`` knows.
METHODS = ("auto", "rk4", "rodas4")

#: Controller states per machine of each compiled kind: the AVR's voltage transducer v_m;
#: with the PSS also its washout and two lead-lag states.
EXTRA_STATES = {"dfl": 0, "const": 0, "lin": 0, "avr": 1, "pss": 4}
#: Columns of the exciter parameters in ``p`` (``symdfl.exciter``).
EXC_FIELDS = ("K_A", "T_R", "V_ref", "K_S", "T_W", "T1", "T2")


def n_states(n: int, kind: str) -> int:
    """State dimension of the closed loop: [delta, omega, E'_q] and the controller's states."""
    return (3 + EXTRA_STATES[kind]) * n


@dataclass(frozen=True)
class Layout:
    """Positions of the parameters in the packed vector ``p`` of the step function."""

    n: int

    @property
    def parts(self) -> tuple[tuple[str, tuple[int, int]], ...]:
        n, m = self.n, len(MACHINE_FIELDS)
        return (("mach", (n, m)), ("mach_law", (n, m)), ("G", (n + 1, n + 1)),
                ("B", (n + 1, n + 1)), ("e_inf", (2, 1)), ("K", (n, 3)), ("delta_ref", (n, 1)),
                ("v0", (n, 1)), ("u0", (n, 1)), ("Ef_min", (n, 1)), ("Ef_max", (n, 1)),
                ("exc", (n, len(EXC_FIELDS))))

    @property
    def size(self) -> int:
        return sum(r * c for _, (r, c) in self.parts)

    def unpack(self, p: ca.MX) -> dict[str, ca.MX]:
        out, k = {}, 0
        for name, (r, c) in self.parts:
            out[name] = ca.reshape(p[k:k + r * c], r, c)
            k += r * c
        return out

    def offset(self, name: str) -> int:
        """Index in p of the first entry of block ``name`` (blocks are column-major)."""
        k = 0
        for nm, (r, c) in self.parts:
            if nm == name:
                return k
            k += r * c
        raise KeyError(name)

    def pack(self, **vals: np.ndarray) -> np.ndarray:
        chunks = []
        for name, (r, c) in self.parts:
            a = np.asarray(vals[name], dtype=float).reshape(r, c)
            chunks.append(a.reshape(-1, order="F"))     # CasADi is column-major
        return np.concatenate(chunks)


def _closed_loop(n: int, controller: str) -> ca.Function:
    """rhs(x, p, m) -> (xdot, Pe, Vt, Ef, guard, Ef_raw) for a compiled kind: 'dfl', 'lin',
    'const', 'avr' or 'pss' (:data:`_KIND`).

    ``Ef_raw = k_c u`` before the limiter.  The mode vector ``m`` selects, per machine,
    ``Ef = Ef_max`` (m = 1), ``Ef = Ef_min`` (m = -1), ``Ef = Ef_raw`` unclipped (m = 0,
    the smooth extension used inside a step) or the clipped value (m = 2, the physical limiter).
    """
    model, deriv, lay = build_model(n), derive(n), Layout(n)
    x = ca.MX.sym("x", n_states(n, controller))
    p, m = ca.MX.sym("p", lay.size), ca.MX.sym("m", n)
    P = lay.unpack(p)
    delta, omega, Eq_p, xc = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    I_re, I_im = model.network(delta, Eq_p, P["G"], P["B"], P["e_inf"])
    kc = P["mach"][:, MACHINE_FIELDS.index("kc")]
    guard_any = ca.MX(0)
    xc_dot = []
    if controller in ("dfl", "lin"):
        # the measured signals of both feedbacks: z = [delta - delta0, omega, Pe - Pm0]
        Pe = Eq_p * (I_re * ca.cos(delta) + I_im * ca.sin(delta))
        Pm = P["mach_law"][:, MACHINE_FIELDS.index("Pm")]
        z = ca.horzcat(delta - P["delta_ref"], omega, Pe - Pm)
    if controller == "dfl":
        v = P["v0"] - ca.sum2(P["K"] * z)                         # (23)
        _, b_loc, numer = deriv.law_local(delta, omega, Eq_p, I_re, I_im, v, P["mach_law"])
        kc_l = P["mach_law"][:, MACHINE_FIELDS.index("kc")]
        Td0_l = P["mach_law"][:, MACHINE_FIELDS.index("Td0_p")]
        b_min = kc_l * IQ_GUARD / Td0_l                           # b = k_c I_q / T'd0
        guard = ca.fabs(b_loc) < b_min
        b_g = ca.if_else(guard, ca.if_else(b_loc >= 0, b_min, -b_min), b_loc)
        u_raw = numer / b_g                                       # (15), guarded
        guard_any = ca.mmax(guard)
    elif controller == "lin":                                     # E_f = E_f0 - K z
        u_raw = P["u0"] - ca.sum2(P["K"] * z) / kc
    elif controller in ("avr", "pss"):
        E = {f: P["exc"][:, k] for k, f in enumerate(EXC_FIELDS)}
        v_m, v_s = xc[:n], ca.MX.zeros(n)
        if controller == "pss":                                   # washout, two lead-lags
            x_w, x_1, x_2 = xc[n:2 * n], xc[2 * n:3 * n], xc[3 * n:]
            u_p = E["K_S"] * omega / P["mach"][:, MACHINE_FIELDS.index("omega0")]
            y_w = u_p - x_w
            a = E["T1"] / E["T2"]
            y_1 = a * y_w + (1 - a) * x_1
            v_s = a * y_1 + (1 - a) * x_2
            xc_dot = [y_w / E["T_W"], (y_w - x_1) / E["T2"], (y_1 - x_2) / E["T2"]]
        u_raw = E["K_A"] * (E["V_ref"] - v_m + v_s) / kc          # static exciter (ST1A)
    else:
        u_raw = P["u0"]
    Ef_raw = kc * u_raw
    Ef_clip = ca.fmin(ca.fmax(Ef_raw, P["Ef_min"]), P["Ef_max"])  # excitation limits
    Ef = ca.if_else(m > 1.5, Ef_clip, ca.if_else(m > 0.5, P["Ef_max"],
                                                 ca.if_else(m < -0.5, P["Ef_min"], Ef_raw)))
    xdot, Pe, _, _, _, Vt = model.plant(x[:3 * n], Ef / kc, P["mach"], P["G"], P["B"], P["e_inf"])
    if controller in ("avr", "pss"):
        xc_dot = [(Vt - v_m) / E["T_R"], *xc_dot]                 # voltage transducer
        xdot = ca.vertcat(xdot, *xc_dot)
    return ca.Function(f"rhs_{controller}_{n}", [x, p, m], [xdot, Pe, Vt, Ef, guard_any, Ef_raw],
                       ["x", "p", "m"], ["xdot", "Pe", "Vt", "Ef", "guard", "Ef_raw"])


def _rk4(rhs: ca.Function, x, h, p, m, first=None):
    """One RK4 step with modes m: (x_next, guard in any stage, k1, Ef_raw at x).
    ``first = (k1, g1, e0)`` reuses an evaluation at x already made."""
    k1, *_, g1, e0 = rhs(x, p, m) if first is None else (first[0], None, None, None, first[1], first[2])
    k2, *_, g2, _ = rhs(x + h / 2 * k1, p, m)
    k3, *_, g3, _ = rhs(x + h / 2 * k2, p, m)
    k4, *_, g4, _ = rhs(x + h * k3, p, m)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), ca.fmax(ca.fmax(g1, g2), ca.fmax(g3, g4)), k1, e0


#: The compiled closed-loop kind of each controller.
_KIND = {"robust": "dfl", "paper": "dfl", "none": "const", "lqr": "lin", "avr": "avr",
         "avr_pss": "pss"}
#: Kinds whose E_f can reach its limits (their steps locate limiter switches).
_SWITCHED = ("dfl", "lin", "avr", "pss")


def rk4_step(rhs: ca.Function, n: int) -> ca.Function:
    """One RK4 step with the physical limiter: (x, h, p) -> (x_next, y), y = [Pe; Vt; Ef; guard]
    at x (guard: 1 if the singularity guard acted in any of the four stages)."""
    x, h, p = ca.MX.sym("x", rhs.size1_in(0)), ca.MX.sym("h"), ca.MX.sym("p", Layout(n).size)
    clip = ca.DM.ones(n) * 2
    _, Pe, Vt, Ef, _, _ = rhs(x, p, clip)
    x_next, g, _, _ = _rk4(rhs, x, h, p, clip)
    return ca.Function(f"{rhs.name()}_rk4", [x, h, p], [x_next, ca.vertcat(Pe, Vt, Ef, g * (h > 0))],
                       ["x", "h", "p"], ["x_next", "y"])


#: Regula falsi iterations (on a cubic Hermite interpolant) locating a limiter switch.
SWITCH_ITER = 3


def _frozen(m):
    """Mode passed to the right-hand side: at a limit stays at it; inside, the physical
    (clipped) limiter, so that a switch the endpoint test misses (out and back within one
    step) is straddled, not integrated with an unclipped E_f."""
    return ca.if_else(m == 0, 2, m)


#: Limiter switches located per step (nested splits), at most: a high-gain loop can cross
#: the whole linear range, out of one limit and into the other, within one step, and at a
#: fault every machine may reach its ceiling within one step.  The depth used is
#: min(SWITCH_DEPTH, max(2, n)).  On the 39-bus case (n = 9, AVR + PSS, L16-17@16) the delta
#: error against Radau is 3.8e-5 rad with 2, 4.4e-5 with 4 and 6.8e-7 with 8 (the split
#: branches are short-circuited: same run time; the C code of a step takes 11 s to compile
#: instead of 5 s).
SWITCH_DEPTH = 8


def switch_depth(n: int) -> int:
    return min(SWITCH_DEPTH, max(2, n))


def _located_step(rhs: ca.Function, n: int, depth: int, *, given_k1: bool = False) -> ca.Function:
    """(x, h, p, m[, k1, g1, e0]) -> [x_next; guard]: RK4 from x with start modes m,
    splitting at up to ``depth`` limiter switches (regula falsi on the cubic Hermite
    interpolant of the step).  With ``given_k1`` the evaluation at x is an input (the
    caller already made it: at the start mode it equals the clipped right-hand side).
    Locating and splitting are one short-circuited branch: a step without a switch costs
    the RK4 stages and one evaluation at its end."""
    lay, nx = Layout(n), rhs.size1_in(0)
    x, h, p, m = ca.MX.sym("x", nx), ca.MX.sym("h"), ca.MX.sym("p", lay.size), ca.MX.sym("m", n)
    extra = [ca.MX.sym("k1", nx), ca.MX.sym("g1"), ca.MX.sym("e0", n)] if given_k1 else []
    P = lay.unpack(p)
    r0 = _frozen(m)
    x1, g1, f0, e0 = _rk4(rhs, x, h, p, r0, extra or None)
    if depth == 0:
        return ca.Function(f"located0_{n}", [x, h, p, m, *extra], [ca.vertcat(x1, g1)])
    f1, *_, e1 = rhs(x1, p, r0)
    m1 = _mode(e1, P["Ef_min"], P["Ef_max"])
    split = _locate_and_split(rhs, n, depth)
    out = ca.if_else(ca.mmax(m1 != m), split(x, h, p, m, x1, f0, f1, e0, e1, m1),
                     ca.vertcat(x1, g1), True)
    return ca.Function(f"located{depth}_{n}{'k' if given_k1 else ''}", [x, h, p, m, *extra], [out])


def _locate_and_split(rhs: ca.Function, n: int, depth: int) -> ca.Function:
    """The branch of a step in which some limiter mode changed: (x, h, p, m, x1, f0, f1, e0,
    e1, m1) -> [x_next; guard]."""
    lay, nx = Layout(n), rhs.size1_in(0)
    x, x1, f0, f1 = (ca.MX.sym(nm, nx) for nm in ("x", "x1", "f0", "f1"))
    h, p = ca.MX.sym("h"), ca.MX.sym("p", lay.size)
    m, e0, e1, m1 = (ca.MX.sym(nm, n) for nm in ("m", "e0", "e1", "m1"))
    P = lay.unpack(p)
    lo, hi = P["Ef_min"], P["Ef_max"]
    r0 = _frozen(m)
    changed = m1 != m
    # the limit being crossed; the earliest switching machine by linear interpolation
    L = ca.if_else((m > 0.5) + ((m == 0) * (m1 > 0.5)), hi, lo)
    sa_v, sb_v = e0 - L, e1 - L
    t_lin = ca.if_else(changed, ca.fmin(ca.fmax(h * sa_v / (sa_v - sb_v + 1e-300), 0), h),
                       ca.repmat(h, n, 1))
    first = changed * (t_lin <= ca.mmin(t_lin))
    k = first / ca.fmax(ca.sum1(first), 1)            # one-hot (ties share equally)
    sa, sb = ca.dot(k, sa_v), ca.dot(k, sb_v)
    a, b = ca.MX(0), h

    def hermite(t):                      # cubic Hermite on [0, h]
        h00, h10, h01, h11 = hermite_basis(t / h)
        return h00 * x + h10 * h * f0 + h01 * x1 + h11 * h * f1

    # regula falsi on that machine's switching function (one evaluation per iteration)
    for _ in range(SWITCH_ITER):
        t = ca.fmin(ca.fmax(a - sa * (b - a) / (sb - sa + 1e-300), a), b)
        st = ca.dot(k, rhs(hermite(t), p, r0)[5] - L)
        same = (st * sa) > 0
        a, sa = ca.if_else(same, t, a), ca.if_else(same, st, sa)
        b, sb = ca.if_else(same, b, t), ca.if_else(same, sb, st)
    tau = ca.fmin(ca.fmax(a - sa * (b - a) / (sb - sa + 1e-300), 0), h)
    # just past the crossed limit: from a limit into the range, or from the range onto the
    # limit in the direction of m1 (not m1 itself: the step may cross the whole range)
    beyond = ca.if_else(m == 0, ca.sign(m1), 0)
    m_after = ca.if_else(first, beyond, m)
    # the split: up to the switch with the old modes, then the rest (which may switch again)
    xa, ga, _, _ = _rk4(rhs, x, tau, p, r0)
    rest = _located_step(rhs, n, depth - 1)(xa, h - tau, p, m_after)
    return ca.Function(f"split{depth}_{n}", [x, h, p, m, x1, f0, f1, e0, e1, m1],
                       [ca.vertcat(rest[:nx], ca.fmax(ga, rest[nx]))])


def _mode(e, lo, hi):
    return (e > hi) - (e < lo)


def switched_step(rhs: ca.Function, n: int) -> ca.Function:
    """RK4 step that splits at excitation-limiter switches inside it.

    The limiter makes the right-hand side non-smooth; a fixed step that straddles a switch
    loses RK4's order.  Here each step is integrated with every machine's limiter mode frozen
    (at the upper limit, at the lower limit, or inside the limits).  If a mode differs at the
    end, the machine that switches first (by linear interpolation of its switching function)
    is picked and its switching time located by regula falsi on the cubic Hermite
    interpolant of the step, and the step is redone in two parts, the second of which
    may split again (up to :func:`switch_depth` switches per step).  Split branches are
    short-circuited (evaluated only when a switch happens).
    """
    lay, nx = Layout(n), rhs.size1_in(0)
    x, h, p = ca.MX.sym("x", nx), ca.MX.sym("h"), ca.MX.sym("p", lay.size)
    P = lay.unpack(p)
    k1, Pe, Vt, Ef, g1, e0 = rhs(x, p, ca.DM.ones(n) * 2)
    m0 = _mode(e0, P["Ef_min"], P["Ef_max"])
    full = _located_step(rhs, n, switch_depth(n), given_k1=True)
    # padding steps (h = 0) of a roll-out cost nothing: short-circuit them
    out = ca.if_else(h > 0, full(x, h, p, m0, k1, g1, e0), ca.vertcat(x, 0), True)
    x_next, g = out[:nx], out[nx]
    return ca.Function(f"{rhs.name()}_rk4s", [x, h, p],
                       [x_next, ca.vertcat(Pe, Vt, Ef, g * (h > 0))], ["x", "h", "p"], ["x_next", "y"])


def _numpy_call(f: ca.Function):
    """f called with numpy arguments, returning numpy arrays (the VM backend)."""
    def call(*args):
        return [np.asarray(v) for v in f(*args)]
    return call


@dataclass(frozen=True)
class Integrator:
    """Compiled roll-outs (one per size in :data:`CHUNKS`) and the single step."""

    rolls: dict[int, Compiled]
    step: Compiled

    @property
    def backend(self) -> str:
        return self.step.backend

    @property
    def compiled_now(self) -> bool:
        return self.step.compiled_now or any(r.compiled_now for r in self.rolls.values())

    @property
    def libraries(self) -> list:
        return [self.step.library] + [r.library for r in self.rolls.values()]

    @cached_property
    def step_call(self):
        return self.step.native() or _numpy_call(self.step.function)

    @cached_property
    def calls(self) -> dict:
        """Per roll size, a callable (x, h, p) -> (X, Y) as numpy arrays: the C entry point
        directly (ctypes) for compiled code, the CasADi Function on the VM."""
        return {c: r.native() or _numpy_call(r.function) for c, r in self.rolls.items()}


def _roll(step: ca.Function, c: int, n: int) -> ca.Function:
    """c steps of ``step`` (mapaccum).  The parameter vector p is the same for every step;
    mapaccum maps every non-accumulated input, and a Python-side broadcast of p costs about
    1 us per step, so the repetition is done inside the generated code instead."""
    acc = step.mapaccum(f"{step.name()}_acc{c}", c)
    x0, hv, p = ca.MX.sym("x0", step.size1_in(0)), ca.MX.sym("h", 1, c), ca.MX.sym("p", Layout(n).size)
    return ca.Function(f"{step.name()}_roll{c}", [x0, hv, p], acc(x0, hv, ca.repmat(p, 1, c)),
                       ["x0", "h", "p"], ["x", "y"])


@lru_cache(maxsize=32)
def integrator(n: int, controller: str, *, backend: str = "c") -> Integrator:
    """The step and its roll-outs for ``n`` machines, compiled (or VM with ``backend='vm'``)."""
    rhs = _closed_loop(n, controller)
    if n <= SX_MAX_N:
        rhs = rhs.expand()
    step = switched_step(rhs, n) if controller in _SWITCHED else rk4_step(rhs, n)
    rolls = {c: _roll(step, c, n) for c in CHUNKS}
    if backend == "vm":
        return Integrator({c: Compiled(r, "vm", None, False, 0.0, 0) for c, r in rolls.items()},
                          Compiled(step, "vm", None, False, 0.0, 0))
    return Integrator({c: compile_function(r) for c, r in rolls.items()}, compile_function(step))


def _rodas_rhs(n: int, kind: str) -> ca.Function:
    """The closed loop as Rodas4 needs it: f(x, p) -> (xdot, [Pe; Vt; Ef; guard], sw), with
    the physical (clipped) limiter and its switching functions sw = [Ef_raw - Ef_min;
    Ef_raw - Ef_max]."""
    rhs, lay = _closed_loop(n, kind), Layout(n)
    sym = ca.SX.sym if n <= SX_MAX_N else ca.MX.sym
    if n <= SX_MAX_N:
        rhs = rhs.expand()
    x, p = sym("x", rhs.size1_in(0)), sym("p", lay.size)
    xdot, Pe, Vt, Ef, guard, Ef_raw = rhs(x, p, ca.DM.ones(n) * 2)
    lo, hi = lay.offset("Ef_min"), lay.offset("Ef_max")
    sw = ca.vertcat(Ef_raw - p[lo:lo + n], Ef_raw - p[hi:hi + n])
    return ca.Function(f"cl_{kind}_{n}", [x, p], [xdot, ca.vertcat(Pe, Vt, Ef, guard), sw])


@dataclass(frozen=True)
class RodasIntegrator:
    """The compiled Rodas4 roll-out and the closed loop's outputs (for the last sample)."""

    roll: Compiled
    f: Compiled

    @property
    def backend(self) -> str:
        return self.roll.backend

    @cached_property
    def call(self):
        return self.roll.native() or _numpy_call(self.roll.function)

    @cached_property
    def f_call(self):
        """(x, p) -> [xdot, y, sw] as numpy arrays."""
        return self.f.native() or _numpy_call(self.f.function)


@lru_cache(maxsize=32)
def rodas_integrator(n: int, kind: str, *, backend: str = "c") -> RodasIntegrator:
    """Rodas4 attempts for ``n`` machines and a compiled kind, rolled out RODAS_ROLL at a time."""
    from . import rosenbrock
    f = _rodas_rhs(n, kind)
    att = rosenbrock.rodas4_attempt(f, lu="sx" if n <= SX_MAX_N else "qr")
    roll = rosenbrock.roll(att, RODAS_ROLL)
    if backend == "vm":
        return RodasIntegrator(Compiled(roll, "vm", None, False, 0.0, 0),
                               Compiled(f, "vm", None, False, 0.0, 0))
    return RodasIntegrator(compile_function(roll), compile_function(f))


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
    method: str = "rk4"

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
               "backend": self.backend, "integrator": self.method, "steps": int(self.t.size - 1)}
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
        return _robust_gains(case).copy()
    if controller == "lqr":
        from .baselines import lqr_gains
        return lqr_gains(case)
    return np.zeros((case.n, 3))


@lru_cache(maxsize=16)
def _robust_gains(case: Case) -> np.ndarray:
    """The robust design's K for a case (cached: a CCT bisection or a compare table simulates
    the same case dozens of times, and the design costs ~25 ms on the 39-bus case)."""
    from .robust import design_case
    return design_case(case, search=False).K


def step_bound(case: Case, K: np.ndarray, mach_law: np.ndarray) -> float:
    """Largest RK4 step for the linear closed loop: h |lambda_max(A_i - B_i K_i)| <= RK4_STAB."""
    K, mach_law = np.asarray(K, dtype=float), np.asarray(mach_law, dtype=float)
    return _step_bound(case.n, K.tobytes(), K.shape, mach_law.tobytes(), mach_law.shape)


@lru_cache(maxsize=256)
def _step_bound(n: int, K_bytes: bytes, K_shape, mach_bytes: bytes, mach_shape) -> float:
    """step_bound, cached (a CCT bisection asks it a dozen times for the same loop)."""
    from .dfl import linear_matrices
    K = np.frombuffer(K_bytes).reshape(K_shape)
    mach_law = np.frombuffer(mach_bytes).reshape(mach_shape)
    A, B = linear_matrices(derive(n), mach_law)
    rho = max(np.abs(np.linalg.eigvals(A[i] - np.outer(B[i], K[i]))).max() for i in range(n))
    return RK4_STAB / rho


def closed_loop_parameters(case: Case, op, prefault, controller: str, *, K=None,
                           saturation: bool = True, Td0_scale=1.0):
    """(K, the Layout fields but the network, x0, v0) of a closed loop at an operating point.

    ``v0`` makes the start bumpless (the law gives E_f0 at x0 on the pre-fault network)."""
    from .exciter import controller_states0, exciter_table
    n = case.n
    Kc = controller_gains(case, controller, K)
    mach = machine_params(case, op.Pm0, saturation=saturation, Td0_scale=Td0_scale)
    mach_law = machine_params(case, op.Pm0, saturation=False)
    kc = np.array([m.kc for m in case.machines])
    common = dict(mach=mach, mach_law=mach_law, e_inf=infinite_bus_phasor(case), K=Kc,
                  delta_ref=op.delta0, u0=op.Ef0 / kc,
                  Ef_min=[m.Ef_min for m in case.machines], Ef_max=[m.Ef_max for m in case.machines],
                  exc=exciter_table(case, op, controller))
    x0 = np.r_[op.delta0, np.zeros(n), op.Eq_p0, controller_states0(case, op, _KIND[controller])]
    v0 = (_bumpless_v0(case, op, prefault, mach_law, x0[:3 * n]) if _KIND[controller] == "dfl"
          else np.zeros(n))
    return Kc, common, x0, v0


def simulate(case: Case, scenario: str, controller: str, *, K: np.ndarray | None = None,
             t_end: float | None = None, h_max: float = H_MAX, backend: str = "c",
             prepared: PreparedScenario | None = None,
             Td0_scale: np.ndarray | float = 1.0, saturation: bool = True,
             method: str = "auto") -> Trajectory:
    """Simulate one scenario with one controller.

    Parameters
    ----------
    controller : one of :data:`CONTROLLERS`
    K : ndarray (n, 3), optional
        Gains that replace the controller's own (the DFL law is kept).
    t_end : float, optional
        End time (s); default the scenario's.
    h_max : float
        RK4's step bound (s); Rodas4 chooses its own steps.
    backend : {"c", "vm"}
        Generated C (default) or CasADi's virtual machine.
    Td0_scale, saturation
        Plant perturbations (the law keeps the nominal T'd0 and ignores saturation).
    method : one of :data:`METHODS`
        The integrator (module docstring).
    """
    from .errors import DataError
    if controller not in CONTROLLERS:
        raise DataError(f"controller: unknown controller {controller!r} "
                        f"(choose from {', '.join(CONTROLLERS)})")
    if method not in METHODS:
        raise DataError(f"integrator: unknown integrator {method!r} (choose from {', '.join(METHODS)})")
    prep = prepared or prepare(case, scenario)
    sc, op, stages = prep.scenario, prep.op, prep.stages
    t_end = sc.t_end if t_end is None else float(t_end)
    if not t_end > 0:
        raise DataError(f"t_end: must be > 0, got {t_end}")
    n = case.n
    kind = _KIND[controller]
    lay = Layout(n)
    Kc, common, x0, v0 = closed_loop_parameters(case, op, stages[0], controller, K=K,
                                                saturation=saturation, Td0_scale=Td0_scale)
    h_stab = math.inf
    if kind == "dfl":
        h_stab = step_bound(case, Kc, common["mach_law"])
    elif kind != "const":
        h_stab = _linear_step_bound(case, controller, tuple(map(tuple, Kc)))
    if method == "auto":
        method = "rodas4" if (h_stab < STIFF_H and n <= SX_MAX_N) else "rk4"
    if kind in ("avr", "pss"):
        h_max = min(h_max, H_MAX_EXC)
    h_max = min(h_max, h_stab)
    e_inf = infinite_bus_phasor(case)
    bounds = [s.t_start for s in stages if s.t_start < t_end] + [t_end]
    packed = [lay.pack(G=st.G, B=st.B, v0=v0, **common) for st in stages[:len(bounds) - 1]]
    integ = (rodas_integrator(n, kind, backend=backend) if method == "rodas4"
             else integrator(n, kind, backend=backend))       # compiled (or loaded) untimed
    t0 = time.perf_counter()
    if method == "rodas4":
        run = _run_rodas4(integ, x0, bounds, packed, n, e_inf)
    else:
        run = _run_rk4(integ, x0, bounds, packed, n, e_inf, h_max)
    ts, xs, ys, stable, reason, guard = run
    wall = time.perf_counter() - t0
    t = np.concatenate(ts)
    X = np.hstack(xs).T
    Y = np.hstack(ys).T
    if not stable:        # cut at the first sample past the threshold
        k = _first_lost_index(X, n, e_inf)
        t, X, Y = t[:k + 1], X[:k + 1], Y[:k + 1]
    return Trajectory(case.name, sc.name, controller, t, X[:, :n], X[:, n:2 * n], X[:, 2 * n:],
                      Y[:, :n], Y[:, n:2 * n], Y[:, 2 * n:3 * n], case.machine_names, stable,
                      reason, guard, float(t[-1]), wall, integ.backend, v0,
                      case.infinite_bus.angle, tuple(bounds[1:-1]), method)


def _run_rk4(integ: Integrator, x0, bounds, packed, n: int, e_inf, h_max: float):
    """Fixed-step RK4 over the stages: (t, x, y chunks, stable, reason, guard events)."""
    calls = integ.calls
    ts, xs, ys = [], [], []
    x = x0.copy()
    stable, reason, guard = True, "stable to t_end", 0
    for k, p in enumerate(packed):
        ta, tb = bounds[k], bounds[k + 1]
        N = max(1, math.ceil((tb - ta) / h_max - 1e-9))
        h = (tb - ta) / N
        done = 0
        while done < N:
            size = CHUNKS[0] if N - done >= CHUNKS[0] else CHUNKS[-1]
            m = min(size, N - done)
            hv = np.zeros((1, size))
            hv[0, :m] = h
            X, Y = calls[size](x, hv, p)
            X, Y = X[:, :m], Y[:, :m]
            ts.append(ta + h * np.arange(done, done + m))
            xs.append(np.column_stack([x, X[:, :-1]]))
            ys.append(Y)
            guard += int(Y[-1].sum())
            x = X[:, -1]
            done += m
            bad = _lost(xs[-1], n, e_inf)
            if bad:
                stable, reason = False, bad
                break
        if not stable:
            break
    # the last state reached (t_end, or where the run stopped)
    ts.append(np.array([ta + h * done]))
    xs.append(x[:, None])
    ys.append(integ.step_call(x, 0.0, p)[1].ravel()[:, None])
    return ts, xs, ys, stable, reason, guard


def _run_rodas4(integ: RodasIntegrator, x0, bounds, packed, n: int, e_inf):
    """Adaptive Rodas4 over the stages: (t, x, y chunks, stable, reason, guard events).

    The samples are the accepted steps' starts, with cubic Hermite points added where a step
    is longer than RODAS_DT_OUT (the last sample of a stage closes its last step).
    Raises SolverError if the step size collapses (below RODAS_H_MIN) or the run does not end."""
    from .errors import SolverError
    from .rosenbrock import accepted_rows, hermite_fill
    nx = x0.size
    ts, xs, ys = [], [], []
    x, h = x0.copy(), RODAS_H0
    stable, reason, guard, attempts = True, "stable to t_end", 0, 0
    for k, p in enumerate(packed):
        ta, tb = bounds[k], bounds[k + 1]
        s = np.r_[x, ta, min(h, RODAS_H0), 0.0, 0.0]
        c = np.array([tb, RODAS_TOL, RODAS_TOL, RODAS_H_MAX])
        T, X, Yo, F = [], [], [], []
        while s[nx] < tb:
            attempts += RODAS_ROLL
            if attempts > RODAS_MAX_ATTEMPTS:
                raise SolverError(f"Rodas4: no end after {RODAS_MAX_ATTEMPTS:,} step attempts, at "
                                  f"t = {s[nx]:.6f} s with h = {s[nx + 1]:.3g} s (stage {k + 1} of "
                                  f"{len(packed)})")
            S, Y = integ.call(s, p, c)
            for lst, v in zip((T, X, Yo, F), accepted_rows(S, Y, s, nx), strict=True):
                lst.append(v)
            guard += int(Yo[-1][-1].sum())
            s = S[:, -1]
            bad = _lost(np.column_stack([X[-1], s[:nx]]), n, e_inf)
            if bad:
                stable, reason = False, bad
                break
            if not s[nx + 1] >= RODAS_H_MIN:
                raise SolverError(f"Rodas4: step size {s[nx + 1]:.3g} s below {RODAS_H_MIN:g} s at "
                                  f"t = {s[nx]:.6f} s (stage {k + 1} of {len(packed)}): the error "
                                  f"test keeps failing there")
        x, h = s[:nx], s[nx + 1]
        f_end, y_end, _ = (np.asarray(v).ravel() for v in integ.f_call(x, p))
        t, Xs, Ys, real = hermite_fill(np.r_[np.concatenate(T), s[nx]],
                                       np.column_stack([*X, x]), np.column_stack([*F, f_end]),
                                       np.column_stack([*Yo, y_end]), RODAS_DT_OUT)
        Ys[-1][~real] = 0.0                         # the guard flag: only at real steps
        last = not stable or k == len(packed) - 1   # a stage's end is the next one's start
        ts.append(t if last else t[:-1])
        xs.append(Xs if last else Xs[:, :-1])
        ys.append(Ys if last else Ys[:, :-1])
        if not stable:
            break
    return ts, xs, ys, stable, reason, guard


@lru_cache(maxsize=64)
def _linear_step_bound(case: Case, controller: str, K: tuple) -> float:
    """RK4_STAB / |fastest eigenvalue| of the closed loop linearized at the design point
    (cached: a CCT bisection runs the same loop a dozen times)."""
    from .modes import linearize
    A, _, _ = linearize(case, controller, K=np.array(K))
    return RK4_STAB / max(np.abs(np.linalg.eigvals(A)).max(), 1e-9)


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


@lru_cache(maxsize=16)
def _law_call(n: int):
    """The derived law, expanded to SX and compiled (a VM call through CasADi's DM types cost
    about 0.35 ms; it is evaluated twice per run for v0)."""
    law = derive(n).law.expand() if n <= SX_MAX_N else derive(n).law
    return compile_function(law).native() or _numpy_call(law)


def _bumpless_v0(case: Case, op, net, mach_law, x0) -> np.ndarray:
    """v such that the law gives E_f0 at the pre-fault state (the law is affine in v)."""
    law = _law_call(case.n)
    args = [x0, None, mach_law, np.asarray(net.G), np.asarray(net.B), infinite_bus_phasor(case)]
    u_0 = np.asarray(law(args[0], np.zeros(case.n), *args[2:])[0]).ravel()
    u_1 = np.asarray(law(args[0], np.ones(case.n), *args[2:])[0]).ravel()
    kc = np.array([m.kc for m in case.machines])
    return (op.Ef0 / kc - u_0) / (u_1 - u_0)
