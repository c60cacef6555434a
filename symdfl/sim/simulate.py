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
  whole steps, limiter switches located inside a step (:mod:`.steps`).  The step and
  roll-outs of ``options.chunks_for(n)`` steps (``mapaccum``) are generated to C and compiled once.
  Padding steps have h = 0 and leave the state unchanged.
- ``rodas4``: the stiff, adaptive Rodas4 of :mod:`.rosenbrock` (rtol = atol =
  ``options.rodas_tol``, steps of at most ``options.rodas_h_max``), also generated to C.
- ``auto`` (default): up to ``options.sx_max_n`` machines the method of :data:`AUTO_METHOD`
  for the controller's kind (measured: faster than RK4 within its accuracy, or with the plain
  AVR more accurate at about its cost), else
  ``rodas4`` where the loop is stiff for RK4 (its fastest mode would hold RK4 below
  ``options.stiff_h``) up to ``options.rodas_max_n`` machines, and beyond only where RK4 would
  take more than ``options.rk4_auto_max_steps`` steps; else ``rk4``.  Above
  ``options.sx_max_n`` machines Rodas4's Jacobian is assembled by the chain rule from one
  machine's derivatives (:func:`symdfl.symbolic.closedloop.closed_loop_jacobian`) and W is
  solved through the network's structure (:mod:`.netsolve`): from ``options.sparse_min_n``
  machines through the unreduced network's sparse matrix (:mod:`symdfl.grid.busnetwork`,
  its values appended to each stage's parameters), below through the reduced network.

Rodas4's samples are its accepted steps, with cubic Hermite points (``options.rodas_dt_out``)
inside longer steps; RK4's are its steps.  Every tunable is a field of
:class:`symdfl.options.SimOptions`.

Loss of synchronism: the run stops when two internal nodes (machines or the
infinite bus) are more than ``options.los_deg`` apart.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..concurrency import locked_cache
from ..data.types import Case
from ..control.controllers import KIND, check_controller, closed_loop_parameters, linearize
from ..errors import DataError
from ..grid.busnetwork import bus_networks, sparse_values
from ..grid.stages import PreparedScenario, prepare
from ..options import DEFAULT_OPTIONS, SimOptions
from ..symbolic.closedloop import Layout
from ..symbolic.dfl import derive_law, linear_matrices
from ..symbolic.model import infinite_bus_phasor
from .integrators import dopri_integrator, integrator, rodas_integrator
from .runs import judged, run_adaptive, run_rk4
from .trajectory import Trajectory

#: The adaptive integrators: the name in messages and the SimOptions field of their tolerance.
ADAPTIVE = {"rodas4": ("Rodas4", "rodas_tol"), "dopri5": ("Dormand-Prince", "dopri_tol")}
#: The integrators ``simulate`` knows.
METHODS = ("auto", "rk4", "rodas4", "dopri5")
#: What ``auto`` integrates each compiled kind (controller) with up to ``sx_max_n`` machines,
#: stiff or not (the others: RK4 unless stiff).  Measured 2026-12-21 against Radau at rtol
#: 1e-11 (benchmarks/bench_auto.py, BENCHMARKS.md): with the DFL laws and LQR, Rodas4 was
#: faster than RK4 in every stable run (39-bus LQR 48-172 ms -> 5-13 ms), within 3.6e-7 rad;
#: with AVR + PSS, Dormand-Prince over all 83 built-in scenarios (whole runs, the 6 that lose
#: synchronism included): within 1.4e-7 rad at dopri_tol = 1e-9, the same verdicts as RK4
#: (which had 2.3e-6 on one 39-bus run), the 39-bus runs in 0.39 x RK4's time (0.50 x at
#: 1e-10).  With the plain AVR (2026-12-21, dopri_tol = 1e-10) Dormand-Prince was more
#: accurate than RK4 on every built-in case (worst 7.7e-8 / 7.1e-9 / 2.8e-8 rad on the example /
#: Kundur / WSCC 9 against RK4's 3.3e-7 / 2.5e-7 / 6.6e-7; on the 39-bus case's 66 runs 9.7e-6
#: against 3.9e-5, 64 within 1e-6; the two beyond drift out of step for seconds, which
#: amplifies earlier errors: at dopri_tol 1e-12 within 7.5e-8 of Radau at 1e-12) at
#: 0.59-1.24 x RK4's time (0.98 x on the 39-bus runs).  The constant-E_f loop stays with RK4
#: (the fastest; within 5.1e-7 on the small cases, 2.3e-8 on the 39-bus case).
AUTO_METHOD = {"dfl": "rodas4", "lin": "rodas4", "avr": "dopri5", "pss": "dopri5"}


def simulate(case: Case, scenario: str, controller: str, *, K: np.ndarray | None = None,
             t_end: float | None = None, backend: str = "c",
             prepared: PreparedScenario | None = None,
             Td0_scale: np.ndarray | float = 1.0, saturation: bool = True,
             method: str = "auto", options: SimOptions = DEFAULT_OPTIONS) -> Trajectory:
    r"""Simulate one scenario with one controller through its fault stages.

    The plant is the original model (1)-(10) with saturation; the DFL controllers apply the
    derived law (15) with :math:`v = v_0 - K z` (23), :math:`z = [\delta - \delta_0, \omega,
    P_e - P_{m0}]`, and :math:`E_f = k_c u` clipped to :math:`[E_{f,min}, E_{f,max}]`.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario's name (ignored when ``prepared`` is given).
    controller : str
        One of :data:`symdfl.control.controllers.CONTROLLERS`.
    K : ndarray (n, 3), optional
        Gains that replace the controller's own (the DFL law is kept).
    t_end : float, optional
        End time (s); default the scenario's.
    backend : {"c", "vm"}
        Generated C (default) or CasADi's virtual machine.
    prepared : PreparedScenario, optional
        The scenario already prepared (its power flow and stage networks).
    Td0_scale : float or ndarray
        The plant's T'd0 scaled by this (the law keeps the nominal T'd0).
    saturation : bool
        Saturation in the plant (the law ignores it).
    method : {"auto", "rk4", "rodas4", "dopri5"}
        The integrator (module docstring).
    options : SimOptions
        Tolerances, guards and step bounds.

    Returns
    -------
    Trajectory
    """
    check_controller(controller)
    if method not in METHODS:
        raise DataError(f"integrator: unknown integrator {method!r} (choose from {', '.join(METHODS)})")
    prep = prepared or prepare(case, scenario)
    sc, op, stages = prep.scenario, prep.op, prep.stages
    t_end = sc.t_end if t_end is None else float(t_end)
    if not 0 < t_end <= options.max_t_end:
        raise DataError(f"t_end: must be in (0, {options.max_t_end:g}] s, got {t_end!r}")
    n, kind, lay, opt = case.n, KIND[controller], Layout(case.n), options
    Kc, common, x0, v0 = closed_loop_parameters(case, op, stages[0], controller, K=K,
                                                saturation=saturation, Td0_scale=Td0_scale,
                                                sx_max_n=opt.sx_max_n, iq_guard=opt.iq_guard)
    asked = method
    method, h_max = _plan(case, controller, Kc, common["mach_law"], method, opt, t_end)
    e_inf = infinite_bus_phasor(case)
    bounds = [s.t_start for s in stages if s.t_start < t_end] + [t_end]
    method = _sized(method, asked, bounds, h_max, x0.size + 3 * n + 1, opt)
    packed = lay.pack_stages([(st.G, st.B) for st in stages[:len(bounds) - 1]], v0=v0, **common)
    factory = {"rodas4": rodas_integrator, "dopri5": dopri_integrator}.get(method, integrator)
    extra = {}
    if method == "rodas4" and n > opt.sx_max_n and n >= opt.sparse_min_n:
        net = bus_networks(case, sc, op.V, case.operating_point(sc.operating_point).line_x)
        packed = [np.concatenate([p, sparse_values(net, k)]) for k, p in enumerate(packed)]
        extra = {"network": net.pattern}
    integ = factory(n, kind, backend=backend, options=opt, **extra)   # compiled (or loaded) untimed
    t0 = time.perf_counter()
    if method == "rk4":
        run = run_rk4(integ, x0, bounds, packed, n, e_inf, h_max, opt)
    else:
        run = run_adaptive(integ, x0, bounds, packed, n, e_inf, opt, *ADAPTIVE[method])
    ts, xs, ys, stable, reason, guard = run
    wall = time.perf_counter() - t0
    t = np.concatenate(ts)
    X = np.hstack(xs).T
    Y = np.hstack(ys).T
    t, X, Y, stable, reason = judged(t, X, Y, stable, reason, n, e_inf, opt.los_deg)
    return Trajectory(case.name, sc.name, controller, t, X[:, :n], X[:, n:2 * n], X[:, 2 * n:],
                      Y[:, :n], Y[:, n:2 * n], Y[:, 2 * n:3 * n], case.machine_names, stable,
                      reason, guard, float(t[-1]), wall, integ.backend, v0,
                      case.infinite_bus.angle, tuple(bounds[1:-1]), method)


def _plan(case: Case, controller: str, Kc, mach_law, method: str, opt: SimOptions, t_end: float):
    """(integrator, RK4 step bound) for ``auto``: up to ``opt.sx_max_n`` machines the method of
    :data:`AUTO_METHOD` for the kind; else Rodas4 where RK4's stability-limited step would be
    below ``opt.stiff_h``, up to ``opt.rodas_max_n`` machines or where RK4 would take more
    than ``opt.rk4_auto_max_steps`` steps (and, in :func:`simulate`, where RK4's samples would
    exceed ``opt.max_output_values``); the RK4 step bounded by the loop's fastest mode."""
    kind = KIND[controller]
    h_stab = math.inf
    if kind == "dfl":
        h_stab = step_bound(case, Kc, mach_law, rk4_stab=opt.rk4_stab)
    elif kind != "const":
        h_stab = opt.rk4_stab / _linear_fastest_mode(case, controller, tuple(map(tuple, Kc)))
    h = min(opt.h_max_exc if kind in ("avr", "pss") else opt.h_max, opt.h_max, h_stab)
    if method == "auto" and kind in AUTO_METHOD and case.n <= opt.sx_max_n:
        return AUTO_METHOD[kind], h
    if method == "auto":
        stiff = h_stab < opt.stiff_h
        method = "rodas4" if stiff and (case.n <= opt.rodas_max_n or
                                        t_end / h > opt.rk4_auto_max_steps) else "rk4"
    return method, h


def _sized(method: str, asked: str, bounds, h_max: float, per_sample: int, opt: SimOptions) -> str:
    """The integrator, with ``auto``'s RK4 replaced by Rodas4 where RK4's samples would exceed
    ``opt.max_output_values`` (auto never picks a run that is then refused); a fixed-step run
    asked for so is refused (:func:`_check_output_size`)."""
    if method == "rk4" and asked == "auto" and \
            _rk4_samples(bounds, h_max) * per_sample > opt.max_output_values:
        return "rodas4"
    if method == "rk4":
        _check_output_size(bounds, h_max, per_sample, opt)
    return method


def _rk4_samples(bounds, h_max: float) -> int:
    """RK4's steps over the stages (each stage divided into whole steps of at most h_max)."""
    return sum(math.ceil((b - a) / h_max - 1e-9) for a, b in zip(bounds[:-1], bounds[1:]))


def _check_output_size(bounds, h_max: float, per_sample: int, opt: SimOptions) -> None:
    """Refuse a fixed-step run whose samples would exceed ``opt.max_output_values`` numbers."""
    steps = _rk4_samples(bounds, h_max)
    if steps * per_sample > opt.max_output_values:
        raise DataError(f"t_end: {bounds[-1]:g} s at RK4 steps of {h_max:.3g} s is {steps:,} samples "
                        f"({steps * per_sample:,} numbers), above the limit of "
                        f"{opt.max_output_values:,}: use a shorter run or the rodas4 integrator")


def step_bound(case: Case, K: np.ndarray, mach_law: np.ndarray, *,
               rk4_stab: float = DEFAULT_OPTIONS.rk4_stab) -> float:
    """Largest RK4 step for the linear DFL loop: h |lambda_max(A_i - B_i K_i)| <= ``rk4_stab``.

    Parameters
    ----------
    case : Case
        The case.
    K : ndarray
        Gains (n x 3).
    mach_law : ndarray
        The law's machine parameters.
    rk4_stab : float
        The bound on h |lambda|.

    Returns
    -------
    float
        The step bound (s).
    """
    K, mach_law = np.asarray(K, dtype=float), np.asarray(mach_law, dtype=float)
    return rk4_stab / _fastest_mode(case.n, K.tobytes(), K.shape, mach_law.tobytes(), mach_law.shape)


@locked_cache(maxsize=256)
def _fastest_mode(n: int, K_bytes: bytes, K_shape, mach_bytes: bytes, mach_shape) -> float:
    """|lambda_max| of the linear DFL loops, cached (a CCT bisection asks it a dozen times)."""
    K = np.frombuffer(K_bytes).reshape(K_shape)
    mach_law = np.frombuffer(mach_bytes).reshape(mach_shape)
    A, B = linear_matrices(derive_law(n), mach_law)
    rho = max(np.abs(np.linalg.eigvals(A[i] - np.outer(B[i], K[i]))).max() for i in range(n))
    return float(rho)


@locked_cache(maxsize=64)
def _linear_fastest_mode(case: Case, controller: str, K: tuple) -> float:
    """|fastest eigenvalue| of the closed loop linearized at the design point (cached: a CCT
    bisection runs the same loop a dozen times)."""
    A, _, _ = linearize(case, controller, K=np.array(K))
    return max(np.abs(np.linalg.eigvals(A)).max(), 1e-9)
