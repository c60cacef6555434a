r"""Direct feedback linearization, *derived* from the symbolic model.

Nothing here is typed in from the paper: every expression is obtained from
``symdfl.symbolic.model`` by CasADi's algorithmic differentiation.  The paper's hand
forms (11), (14), (15), (27) live in ``symdfl.symbolic.handforms`` and are used only by
the audit (``symdfl.analysis.audit``) to check this derivation.

The derivation
--------------
1. ``Pe_dot = L_f Pe`` (Lie derivative along the plant), ``jtimes``.
2. Affinity: ``d Pe_dot / du`` must not depend on ``u`` (second derivative
   structurally zero); ``b_i = d Pe_dot_i / du_i`` and ``a_i = Pe_dot_i - b_i u_i``.
3. Local/remote split.  In the two-layer model ``Pe_i = E'_qi Re(I_i e^{-j delta_i})``
   depends on machine i's own states and on the network current phasor ``I_i``.
   The *local* part of ``Pe_dot_i`` is the derivative through machine i's own
   states with ``I_i`` held fixed (the rotation of its own frame, ``-Qe_i omega_i``,
   and its own flux decay, ``I_qi dEq_p_i``); the *remote* part is everything
   that arrives through ``dI_i/dt`` (13)-(14).  This is exactly the paper's split.
4. The DFL law solves ``local_i(u_i) = (-(Pe_i - Pm_i0) + v_i) / T'd0i`` for
   ``u_i`` (this is (11) solved, i.e. (15)); singular where ``d local_i / du_i = 0``.
5. The compensated model: with the law in the plant,
   ``dPe_i/dt = -(Pe_i - Pm_i0)/T'd0i + v_i/T'd0i + remainder_i``, and the remainder
   splits into channels ``Gamma_delta[i, j] omega_j + Gamma_E[i, j] dEq_p_j``.
6. Decentralization (Remark 3.1) is checked on the sparsity of the law's
   Jacobian with respect to all machines' local signals.

The law ignores saturation: it is derived with ``sat_k = 0`` whatever the
``mach`` argument says, so that saturation stays model error.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..concurrency import BUILD_LOCK, locked_cache
from ..symbolic.model import MACHINE_FIELDS, SymbolicModel, build_model, emf_jacobian, network_jacobian

_K = {name: k for k, name in enumerate(MACHINE_FIELDS)}
LOCAL_SIGNALS = ("delta", "omega", "Eq_p", "I_re", "I_im")


@dataclass(frozen=True)
class DFLDerivation:
    """Derived DFL quantities as named CasADi Functions, plus the checks.

    Functions
    ---------
    ``lie(x, u, mach, G, B, e_inf) -> (Pe_dot, a, b)``
        ``Pe_dot = a + b * u`` elementwise in ``u_i``.
    ``law_local(delta, omega, Eq_p, I_re, I_im, v, mach) -> (u, b_loc, numer)``
        the law on machine-local signals, ``u = numer / b_loc``; ``b_loc = 0`` is
        the singular set (the simulator guards the division).
    ``law(x, v, mach, G, B, e_inf) -> u``
        the law on the full state (network currents computed from x).
    ``compensated(x, v, mach_plant, mach_law, G, B, e_inf) -> (xdot, DPe_dot, linear, remainder, Gamma_delta, Gamma_E, dEq_p)``
        the plant under the law.
    ``law_exact(x, v, mach, G, B, e_inf) -> u``
        for lossy networks: (15) plus the cancellation of the self term
        ``Gamma_E[i, i] dE'_qi = E'_qi G_ii dE'_qi`` (needs G_ii: not a local measurement).
    ``exact_check(...) -> (remainder, remote_channels, self_flux_term_paper_law)``
        the remainder under ``law_exact``, the remote channels it must equal, and the term
        the paper's law leaves on a lossy network.
    ``linear_part(mach) -> (A, B)``
        A (3n x 3) stacked per machine, B (3n x 1), from the Jacobians of the
        swing equation and of the law's target dynamics.
    """

    n: int
    model: SymbolicModel
    lie: ca.Function
    law_local: ca.Function
    law: ca.Function
    compensated: ca.Function
    linear_part: ca.Function
    affine_structural: bool
    input_coupling: np.ndarray
    law_dependency: dict[str, np.ndarray]
    law_exact: ca.Function | None = None
    exact_check: ca.Function | None = None

    @property
    def decentralized(self) -> bool:
        """True iff u_i depends on no local signal of any other machine."""
        return all(np.array_equal(dep, np.diag(np.diag(dep))) for dep in self.law_dependency.values())

    def dependency_report(self) -> list[str]:
        """Human-readable lines: which signals of which machine u_i depends on."""
        out = []
        for i in range(self.n):
            own = [s for s, dep in self.law_dependency.items() if dep[i, i]]
            remote = [f"{s}[{j + 1}]" for s, dep in self.law_dependency.items()
                      for j in range(self.n) if j != i and dep[i, j]]
            out.append(f"u_{i + 1} depends on own {', '.join(own)}"
                       + (f"; REMOTE {', '.join(remote)}" if remote else "; no remote signal"))
        return out


def _sparsity_pattern(J: ca.MX) -> np.ndarray:
    sp = J.sparsity()
    out = np.zeros((sp.size1(), sp.size2()), dtype=bool)
    r, c = sp.get_triplet()
    out[r, c] = True
    return out


def _no_saturation(mach: ca.SX) -> ca.SX:
    cols = [mach[:, k] for k in range(len(MACHINE_FIELDS))]
    cols[_K["sat_k"]] = ca.SX.zeros(mach.size1(), 1)
    return ca.horzcat(*cols)


def _lie(model: SymbolicModel, x, u, mach, net):
    """Steps 1-2: Lie derivative of Pe along the plant and its affine split in u."""
    xdot, Pe = model.plant(x, u, mach, *net)[:2]
    Pe_dot = ca.jtimes(Pe, x, xdot)
    J_u = ca.jacobian(Pe_dot, u)
    b = ca.diag(J_u)
    a = Pe_dot - b * u
    lie = ca.Function("lie", [x, u, mach, *net], [Pe_dot, a, b],
                      ["x", "u", "mach", "G", "B", "e_inf"], ["Pe_dot", "a", "b"])
    return lie, _sparsity_pattern(J_u)


def _local_law(model: SymbolicModel, n: int):
    """Steps 3-4: the local part on machine-local signals and the law (15) solving it:
    (law_local, flux_split, structural affinity, dependency patterns)."""
    sig = {s: ca.SX.sym(s, n) for s in LOCAL_SIGNALS}
    u_m, v_m = ca.SX.sym("u", n), ca.SX.sym("v", n)
    mach_m = ca.SX.sym("mach", n, len(MACHINE_FIELDS))
    ml = _no_saturation(mach_m)
    outs = model.machine(sig["delta"], sig["omega"], sig["Eq_p"], sig["I_re"], sig["I_im"], u_m, ml)
    dEq_p_m, Pe_m = outs[2], outs[3]
    # Affinity, structurally: Pe_dot = (dPe/dx) f(x, u); the network layer has no u,
    # Pe does not depend on u, and df/du of the (SX, exact-sparsity) machine layer does
    # not depend on u; so d2 Pe_dot / du2 = 0 identically.  (MX's own sparsity of the
    # composed Jacobian is not tight enough to show this directly.)
    full = model.machine(sig["delta"], sig["omega"], sig["Eq_p"], sig["I_re"], sig["I_im"], u_m, mach_m)
    f_m = ca.vertcat(*full[:3])
    affine_structural = (ca.jacobian(ca.jacobian(f_m, u_m), u_m).nnz() == 0
                         and ca.jacobian(full[3], u_m).nnz() == 0)
    local = ca.jtimes(Pe_m, sig["Eq_p"], dEq_p_m) + ca.jtimes(Pe_m, sig["delta"], sig["omega"])
    b_loc = ca.diag(ca.jacobian(local, u_m))
    if ca.jacobian(b_loc, u_m).nnz() != 0:
        raise AssertionError("derivation: local part of Pe_dot is not affine in u")  # structural
    a_loc = ca.substitute(local - b_loc * u_m, u_m, ca.SX.zeros(n))
    Pm, Td0 = ml[:, _K["Pm"]], ml[:, _K["Td0_p"]]
    target = (-(Pe_m - Pm) + v_m) / Td0           # right side of (14) without remote terms
    numer = target - a_loc
    # (11) solved for u: (15); a classical machine (flux = 0, b = 0) has no law: u = 0
    u_law = ca.if_else(ml[:, _K["flux"]] > 0.5, numer / b_loc, 0)
    # the flux equation's split dE'_q = dE0 + dEu u (for the lossy 'exact' law below)
    dE0 = ca.substitute(dEq_p_m, u_m, ca.SX.zeros(n))
    dEu = ca.diag(ca.jacobian(dEq_p_m, u_m))
    flux_split = ca.Function("flux_split", [sig["delta"], sig["Eq_p"], sig["I_re"], sig["I_im"], mach_m],
                             [dE0, dEu], ["delta", "Eq_p", "I_re", "I_im", "mach"], ["dE0", "dEu"])
    local_args = [sig[s] for s in LOCAL_SIGNALS] + [v_m, mach_m]
    law_local = ca.Function("law_local", local_args, [u_law, b_loc, numer],
                            [*LOCAL_SIGNALS, "v", "mach"], ["u", "b_loc", "numer"])
    dep = {s: _sparsity_pattern(ca.jacobian(u_law, arg))
           for s, arg in zip([*LOCAL_SIGNALS, "v"], local_args[:-1], strict=True)}
    return law_local, flux_split, bool(affine_structural), dep


def _compensated(model: SymbolicModel, n: int, x, v, mach, mach_law, net, u_x, I_re, I_im):
    """Step 5: the compensated model, its remainder and the remote channels."""
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    xdot_c, Pe_c = model.plant(x, u_x, mach, *net)[:2]
    DPe_dot = ca.jtimes(Pe_c, x, xdot_c)
    linear = (-(Pe_c - mach_law[:, _K["Pm"]]) + v) / mach_law[:, _K["Td0_p"]]
    remainder = DPe_dot - linear
    Ir_s, Ii_s = ca.MX.sym("I_re", n), ca.MX.sym("I_im", n)
    Pe_slot = model.machine(delta, omega, Eq_p, Ir_s, Ii_s, ca.MX.zeros(n), mach_law)[3]
    J_I = ca.jacobian(Pe_slot, ca.vertcat(Ir_s, Ii_s))
    J_I = ca.substitute(J_I, ca.vertcat(Ir_s, Ii_s), ca.vertcat(I_re, I_im))
    dI_ddelta, dI_dE = network_jacobian(emf_jacobian(delta, Eq_p), net[0][:n, :n], net[1][:n, :n])
    Gamma_delta = ca.mtimes(J_I, dI_ddelta)           # gamma_2ij of (16)-(20)
    Gamma_E = ca.mtimes(J_I, dI_dE)                   # E'_qi B_ij sin(delta_ij) (+ G terms)
    dEq_p_c = xdot_c[2 * n:]
    compensated = ca.Function(
        "compensated", [x, v, mach, mach_law, *net],
        [xdot_c, DPe_dot, linear, remainder, Gamma_delta, Gamma_E, dEq_p_c],
        ["x", "v", "mach_plant", "mach_law", "G", "B", "e_inf"],
        ["xdot", "DPe_dot", "linear", "remainder", "Gamma_delta", "Gamma_E", "dEq_p"])
    return compensated, Gamma_delta, Gamma_E, xdot_c


def _exact_law(model: SymbolicModel, n: int, x, v, mach, mach_law, net, law_local, flux_split,
               channels, I_re, I_im):
    """The 'exact' law for lossy networks: also cancel the self term Gamma_E[i, i] dE'_qi
    (= E'_qi G_ii dE'_qi; zero when G = 0, where it equals (15))."""
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    Gamma_delta, Gamma_E, xdot_c = channels
    G_ii = ca.diag(Gamma_E)
    _, b_loc_x, numer_x = law_local(delta, omega, Eq_p, I_re, I_im, v, mach_law)
    dE0_x, dEu_x = flux_split(delta, Eq_p, I_re, I_im, mach_law)
    u_exact = ca.if_else(mach_law[:, _K["flux"]] > 0.5,             # classical: no law
                         (numer_x - G_ii * dE0_x) / (b_loc_x + G_ii * dEu_x), 0)
    law_exact = ca.Function("law_exact", [x, v, mach_law, *net], [u_exact],
                            ["x", "v", "mach", "G", "B", "e_inf"], ["u"])
    xdot_e, Pe_e = model.plant(x, u_exact, mach, *net)[:2]
    rem_exact = ca.jtimes(Pe_e, x, xdot_e) - (-(Pe_e - mach_law[:, _K["Pm"]]) + v) / mach_law[:, _K["Td0_p"]]
    off = ca.DM.ones(n, n) - ca.DM.eye(n)
    channels_exact = ca.mtimes(Gamma_delta, omega) + ca.mtimes(Gamma_E * off, xdot_e[2 * n:])
    exact_check = ca.Function("exact_check", [x, v, mach, mach_law, *net],
                              [rem_exact, channels_exact, G_ii * xdot_c[2 * n:]],
                              ["x", "v", "mach_plant", "mach_law", "G", "B", "e_inf"],
                              ["remainder", "remote_channels", "self_flux_term_paper_law"])
    return law_exact, exact_check


def _linear_part(n: int) -> ca.Function:
    """Linear part A_i, B_i: Jacobians of (1), the swing equation (2) and the target."""
    w_s, Pe_s, v_s = ca.SX.sym("omega"), ca.SX.sym("Pe"), ca.SX.sym("v")
    m1 = ca.SX.sym("mach1", 1, len(MACHINE_FIELDS))
    sw = build_model(1).swing(w_s, Pe_s, m1)
    tgt = (-(Pe_s - m1[_K["Pm"]]) + v_s) / m1[_K["Td0_p"]]
    z = ca.vertcat(ca.SX.sym("Ddelta"), w_s, Pe_s)
    f_z = ca.vertcat(w_s, sw, tgt)
    A1 = ca.jacobian(f_z, z)
    B1 = ca.jacobian(f_z, v_s)
    lin1 = ca.Function("linear_part1", [m1], [A1, B1], ["mach"], ["A", "B"])
    mach_all = ca.SX.sym("mach", n, len(MACHINE_FIELDS))
    AB = [lin1(mach_all[i, :]) for i in range(n)]
    return ca.Function("linear_part", [mach_all],
                       [ca.vertcat(*[p[0] for p in AB]), ca.vertcat(*[p[1] for p in AB])],
                       ["mach"], ["A", "B"])


@dataclass(frozen=True)
class DFLLaw:
    """What the simulation and the linear design need of the derivation: the model, the law (15)
    (``law_local``, ``law``), the linear part (12)-(14) and the law's structure, without the
    compensated model and its channels (0.5 s more at 500 machines).  ``symbols`` holds the MX symbols they were built on.
    Fields as in :class:`DFLDerivation`."""

    n: int
    model: SymbolicModel
    law_local: ca.Function
    law: ca.Function
    linear_part: ca.Function
    affine_structural: bool
    law_dependency: dict[str, np.ndarray]
    symbols: dict


@dataclass(frozen=True)
class DFLCore:
    """What the design, the certification and the hypotheses' audit need of the derivation:
    :class:`DFLLaw`'s parts and the compensated model with its channels (``compensated``);
    ``symbols`` holds the MX symbols they were built on (for :func:`derive`, which adds the Lie
    derivative and the exact law that only the derivation audit evaluates).  Fields as in
    :class:`DFLDerivation`."""

    n: int
    model: SymbolicModel
    law_local: ca.Function
    law: ca.Function
    compensated: ca.Function
    linear_part: ca.Function
    affine_structural: bool
    law_dependency: dict[str, np.ndarray]
    symbols: dict


@locked_cache(maxsize=16)
def derive_law(n: int) -> DFLLaw:
    """Steps 3-4 of the derivation for ``n`` machines (cached): the law (15) and the linear part.

    Parameters
    ----------
    n : int
        Machines (the infinite bus not counted).
    """
    model = build_model(n)
    x, v = ca.MX.sym("x", 3 * n), ca.MX.sym("v", n)
    mach, mach_law = (ca.MX.sym(s, n, len(MACHINE_FIELDS)) for s in ("mach", "mach_law"))
    G, B = ca.MX.sym("G", n + 1, n + 1), ca.MX.sym("B", n + 1, n + 1)
    e_inf = ca.MX.sym("e_inf", 2)
    net = (G, B, e_inf)
    law_local, flux_split, affine_structural, dep = _local_law(model, n)
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    I_re, I_im = model.network(delta, Eq_p, *net)
    u_x = law_local(delta, omega, Eq_p, I_re, I_im, v, mach_law)[0]
    law = ca.Function("law", [x, v, mach_law, *net], [u_x],
                      ["x", "v", "mach", "G", "B", "e_inf"], ["u"])
    symbols = {"x": x, "v": v, "mach": mach, "mach_law": mach_law, "net": net, "I": (I_re, I_im),
               "flux_split": flux_split, "u_x": u_x}
    return DFLLaw(n, model, law_local, law, _linear_part(n), affine_structural, dep, symbols)


@locked_cache(maxsize=16)
def derive_core(n: int) -> DFLCore:
    """Steps 3-5 of the derivation for ``n`` machines (cached): :func:`derive_law` and the
    compensated model, without the Lie derivative of steps 1-2 and the exact lossy law, which
    only the derivation audit evaluates (at 200 machines they are 20 of the 23 s of
    :func:`derive`).

    Parameters
    ----------
    n : int
        Machines (the infinite bus not counted).
    """
    lw = derive_law(n)
    sy = lw.symbols
    compensated, *channels = _compensated(lw.model, n, sy["x"], sy["v"], sy["mach"], sy["mach_law"],
                                          sy["net"], sy["u_x"], *sy["I"])
    return DFLCore(n, lw.model, lw.law_local, lw.law, compensated, lw.linear_part,
                   lw.affine_structural, lw.law_dependency, {**sy, "channels": channels})


@locked_cache(maxsize=16)
def derive(n: int) -> DFLDerivation:
    r"""Derive the DFL law and compensated model for ``n`` machines (cached).

    The law (15) solves the local part of :math:`\dot P_{ei} = L_f P_{ei}` for u_i:
    :math:`u_i = ((-(P_{ei} - P_{mi0}) + v_i)/T'_{d0i} - a_{loc,i}) / b_{loc,i}`.
    :func:`derive_core` has the parts every other stage needs; this adds the Lie derivative
    (steps 1-2) and the exact law for lossy networks.

    Parameters
    ----------
    n : int
        Machines (the infinite bus not counted).

    Returns
    -------
    DFLDerivation
    """
    core = derive_core(n)
    sy = core.symbols
    u = ca.MX.sym("u", n)
    lie, input_coupling = _lie(core.model, sy["x"], u, sy["mach"], sy["net"])
    law_exact, exact_check = _exact_law(core.model, n, sy["x"], sy["v"], sy["mach"], sy["mach_law"],
                                        sy["net"], core.law_local, sy["flux_split"], sy["channels"],
                                        *sy["I"])
    return DFLDerivation(n, core.model, lie, core.law_local, core.law, core.compensated,
                         core.linear_part, core.affine_structural, input_coupling,
                         core.law_dependency, law_exact, exact_check)


def linear_matrices(deriv: DFLLaw | DFLCore | DFLDerivation,
                    mach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-machine ``A_i`` (n, 3, 3) and ``B_i`` (n, 3) of (12)-(14) from the derivation.

    Parameters
    ----------
    deriv : DFLLaw, DFLCore or DFLDerivation
        The derivation (:func:`derive_law` suffices).
    mach : ndarray
        Machine parameters (:data:`symdfl.symbolic.model.MACHINE_FIELDS` columns).
    """
    with BUILD_LOCK:
        r = deriv.linear_part(mach=mach)
    A = np.asarray(r["A"], dtype=float).reshape(deriv.n, 3, 3)
    Bm = np.asarray(r["B"], dtype=float).reshape(deriv.n, 3)
    return A, Bm
