"""The compiled integrators of the closed loop: RK4 roll-outs, and roll-outs of adaptive step
attempts (Rodas4, Dormand-Prince 5(4)).

Each factory builds the symbolic step once per (n, kind, options, backend), generates C,
compiles it (or loads it from the cache: :mod:`symdfl.symbolic.codegen`) and returns
callables taking and returning numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca

from ..concurrency import locked_cache
from ..errors import DataError
from ..options import DEFAULT_OPTIONS, SimOptions
from ..symbolic.closedloop import Layout, closed_loop, closed_loop_jacobian_factors
from ..symbolic.codegen import Compiled, compile_functions
from ..symbolic.nativecall import numpy_call
from . import rosenbrock
from .adaptive import roll as attempt_roll
from .dopri import dopri5_attempt
from .netsolve import sparse_kernel
from .steps import rk4_step, switched_step

#: Kinds whose E_f can reach its limits (their steps locate limiter switches).
SWITCHED = ("dfl", "lin", "avr", "pss")


@dataclass(frozen=True)
class Integrator:
    """Compiled RK4 roll-outs (one per size in ``SimOptions.chunks_for(n)``) and the single
    step."""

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
        return self.step.native() or numpy_call(self.step.function)

    @cached_property
    def calls(self) -> dict:
        """Per roll size, a callable (x, h, p) -> (X, Y) as numpy arrays: the C entry point
        directly (ctypes) for compiled code, the CasADi Function on the VM."""
        return {c: r.native() or numpy_call(r.function) for c, r in self.rolls.items()}


def _roll(step: ca.Function, c: int, n: int) -> ca.Function:
    """c steps of ``step`` (mapaccum).  The parameter vector p is the same for every step;
    mapaccum maps every non-accumulated input, and a Python-side broadcast of p costs about
    1 us per step, so the repetition is done inside the generated code instead."""
    acc = step.mapaccum(f"{step.name()}_acc{c}", c)
    x0, hv, p = ca.MX.sym("x0", step.size1_in(0)), ca.MX.sym("h", 1, c), ca.MX.sym("p", Layout(n).size)
    return ca.Function(f"{step.name()}_roll{c}", [x0, hv, p], acc(x0, hv, ca.repmat(p, 1, c)),
                       ["x0", "h", "p"], ["x", "y"])


@locked_cache(maxsize=32)
def _integrator(n: int, kind: str, options: SimOptions, backend: str) -> Integrator:
    rhs = closed_loop(n, kind, iq_guard=options.iq_guard, mapped=n > options.sx_max_n)
    if n <= options.sx_max_n:
        rhs = rhs.expand()
    step = (switched_step(rhs, n, depth=options.switch_depth_for(n), iters=options.switch_iter)
            if kind in SWITCHED else rk4_step(rhs, n))
    rolls = {c: _roll(step, c, n) for c in options.chunks_for(n)}
    if backend == "vm":
        return Integrator({c: Compiled(r, "vm", None, False, 0.0, 0) for c, r in rolls.items()},
                          Compiled(step, "vm", None, False, 0.0, 0))
    key = options.codegen_key()
    *compiled, step_c = compile_functions([*rolls.values(), step], key_extra=key)
    return Integrator(dict(zip(rolls, compiled, strict=True)), step_c)


def integrator(n: int, kind: str, *, backend: str = "c",
               options: SimOptions = DEFAULT_OPTIONS) -> Integrator:
    """The RK4 step and its roll-outs for ``n`` machines and a compiled kind.

    Parameters
    ----------
    n : int
        Machines.
    kind : str
        The compiled kind (:data:`symdfl.symbolic.closedloop.KINDS`).
    backend : {"c", "vm"}
        Generated C (compiled once, cached) or CasADi's virtual machine.
    options : SimOptions
        The baked tunables (roll sizes, switch depth, guards).

    Returns
    -------
    Integrator
    """
    return _integrator(n, kind, options, backend)


def _switched_rhs(n: int, kind: str, options: SimOptions) -> ca.Function:
    """The closed loop as the adaptive methods need it: f(x, p) -> (xdot, [Pe; Vt; Ef; guard], sw), with
    the physical (clipped) limiter and its switching functions sw = [Ef_raw - Ef_min;
    Ef_raw - Ef_max]."""
    small = n <= options.sx_max_n
    rhs, lay = closed_loop(n, kind, iq_guard=options.iq_guard, mapped=not small), Layout(n)
    sym = ca.SX.sym if small else ca.MX.sym
    if small:
        rhs = rhs.expand()
    x, p = sym("x", rhs.size1_in(0)), sym("p", lay.size)
    xdot, Pe, Vt, Ef, guard, Ef_raw = rhs(x, p, ca.DM.ones(n) * 2)
    lo, hi = lay.offset("Ef_min"), lay.offset("Ef_max")
    sw = ca.vertcat(Ef_raw - p[lo:lo + n], Ef_raw - p[hi:hi + n])
    return ca.Function(f"cl_{kind}_{n}", [x, p], [xdot, ca.vertcat(Pe, Vt, Ef, guard), sw])


def _rodas_jacobian(n: int, kind: str, options: SimOptions) -> ca.Function | None:
    """Above ``options.sx_max_n`` machines, J's factors (x, p) -> (Jx, JI, De, G, B) by the
    chain rule (:func:`symdfl.symbolic.closedloop.closed_loop_jacobian_factors`; CasADi's
    Jacobian of the whole MX loop generated 4.3 MB of C at n = 45, which gcc did not compile in
    12 min and 15 GB), for the network-structured solve; None (CasADi's Jacobian of the SX
    loop) below."""
    if n <= options.sx_max_n:
        return None
    jf = closed_loop_jacobian_factors(n, kind, iq_guard=options.iq_guard)
    x, p = ca.MX.sym("x", jf.size1_in(0)), ca.MX.sym("p", jf.size1_in(1))
    return ca.Function(f"jf_{kind}_{n}", [x, p], jf(x, p, ca.DM.ones(n) * 2))


@dataclass(frozen=True)
class AdaptiveIntegrator:
    """A compiled roll-out of adaptive step attempts and the closed loop's outputs (for the
    last sample)."""

    roll: Compiled
    f: Compiled

    @property
    def backend(self) -> str:
        return self.roll.backend

    @cached_property
    def ndense(self) -> int:
        """Length of the dense-output coefficients in the roll-out's outputs (0: none)."""
        return self.roll.function.size1_out(1) - self.f.function.size1_out(1) - \
            self.f.function.size1_in(0) - 4

    @cached_property
    def call(self):
        return self.roll.native() or numpy_call(self.roll.function)

    @cached_property
    def attempts(self) -> int:
        """Step attempts per call of the roll-out."""
        return self.roll.function.size2_out(0)

    @cached_property
    def stages(self) -> int:
        """Network stages one call of the roll-out carries (:func:`.adaptive.attempt`)."""
        return self.roll.function.size1_in(2) - 4

    @cached_property
    def n_p(self) -> int:
        """Length of the loop's parameters (the roll-out's p may carry more after them)."""
        return self.f.function.size1_in(1)

    @cached_property
    def f_call(self):
        """(x, p) -> [xdot, y, sw] as numpy arrays."""
        return self.f.native() or numpy_call(self.f.function)


@locked_cache(maxsize=32)
def _adaptive_integrator(method: str, n: int, kind: str, options: SimOptions,
                         backend: str, network: tuple | None = None) -> AdaptiveIntegrator:
    f = _switched_rhs(n, kind, options)
    if method == "rodas4":
        lu = "sx" if n <= options.sx_max_n else "network" if network is None else "sparse"
        att = rosenbrock.rodas4_attempt(f, lu=lu, jac=_rodas_jacobian(n, kind, options),
                                        pattern=network, stages=options.stages_for(n), guard=True)
    else:
        att = dopri5_attempt(f, stages=options.stages_for(n), guard=True)
    roll = attempt_roll(att, options.rodas_roll_for(n))
    if backend == "vm":
        return AdaptiveIntegrator(Compiled(roll, "vm", None, False, 0.0, 0),
                                  Compiled(f, "vm", None, False, 0.0, 0))
    kernel = sparse_kernel(network) if method == "rodas4" and network is not None else None
    return AdaptiveIntegrator(*compile_functions([roll, f], key_extra=options.codegen_key(),
                                                 sources=(kernel.source,) if kernel else ()))


def rodas_integrator(n: int, kind: str, *, backend: str = "c",
                     options: SimOptions = DEFAULT_OPTIONS,
                     network: tuple | None = None) -> AdaptiveIntegrator:
    """Rodas4 attempts for ``n`` machines and a compiled kind, rolled out
    ``options.rodas_roll_for(n)`` at a time.

    Parameters
    ----------
    n : int
        Machines.
    kind : str
        The compiled kind.
    backend : {"c", "vm"}
        Generated C or CasADi's virtual machine.
    options : SimOptions
        The baked tunables.
    network : tuple, optional
        Above ``options.sx_max_n`` machines: the unreduced network's pattern
        (:attr:`symdfl.grid.busnetwork.BusNetworks.pattern`) for the sparse linear solve; the
        roll-out's p is then the loop's parameters followed by the stage's network values.
        Without it, the reduced network's dense solve.

    Returns
    -------
    AdaptiveIntegrator
    """
    if network is not None and n <= options.sx_max_n:
        raise DataError(f"network: the sparse solve is for more than {options.sx_max_n} "
                        f"machines (sx_max_n), not {n}")
    if network is not None and not _pattern_ok(network, n):
        raise DataError(f"network: (buses, rows, cols, machine_bus) of BusNetworks.pattern "
                        f"expected, with {n} machine buses and every index below the bus "
                        f"count")
    return _adaptive_integrator("rodas4", n, kind, options, backend, network)


def _pattern_ok(network, n: int) -> bool:
    """Whether ``network`` is a sparse pattern for n machines (the shape of
    :attr:`symdfl.grid.busnetwork.BusNetworks.pattern`)."""
    try:
        nb, rows, cols, mb = network
        idx = [*rows, *cols, *mb]
        return (len(rows) == len(cols) and len(mb) == n and len(set(mb)) == n
                and all(isinstance(v, int) and 0 <= v < nb for v in idx))
    except (TypeError, ValueError):
        return False


def dopri_integrator(n: int, kind: str, *, backend: str = "c",
                     options: SimOptions = DEFAULT_OPTIONS) -> AdaptiveIntegrator:
    """Dormand-Prince 5(4) attempts for ``n`` machines and a compiled kind, rolled out
    ``options.rodas_roll_for(n)`` at a time.

    Parameters
    ----------
    n : int
        Machines.
    kind : str
        The compiled kind.
    backend : {"c", "vm"}
        Generated C or CasADi's virtual machine.
    options : SimOptions
        The baked tunables.

    Returns
    -------
    AdaptiveIntegrator
    """
    return _adaptive_integrator("dopri5", n, kind, options, backend)


def clear_cache() -> None:
    """Forget the integrators built in this process (the compiled libraries stay on disk)."""
    _integrator.cache_clear()
    _adaptive_integrator.cache_clear()
