r"""Symbolic n-machine flux-decay model, (1)-(10), as CasADi MX expressions.

The model is written in two layers, and this split is what the DFL derivation
uses to tell *local* from *remote* (``symdfl.symbolic.dfl``):

* the **network layer** (MX: one dense matrix-vector product, so generated C
  stays small as n grows) maps the internal EMF phasors ``E'_qj e^{j delta_j}``
  (machines and the infinite bus) to the current phasors injected at the
  internal nodes, ``I = (G + jB) E`` (a matrix-vector product; the reduced
  network enters as data, so one model serves every fault stage);
* the **machine layer** (SX: elementwise, O(n) nodes, exact sparsity) acts elementwise: machine i sees only its own states
  and its own current phasor ``I_re,i + j I_im,i`` in the network frame.

Machine-frame currents (q-axis along E'_qi), with the paper's sign convention:

.. math::
    I_{qi} + j I_{di} = (I_{re,i} + j I_{im,i}) e^{-j\delta_i}

which for ``G = 0`` is (8)-(9): ``I_qi = sum_j E'_qj B_ij sin delta_ij``,
``I_di = sum_j E'_qj B_ij cos delta_ij``; then ``Pe = E'_q I_q`` (6),
``Qe = -E'_q I_d`` (7).  With conductances the same formulas hold with
``I_q = sum_j E'_qj (G_ij cos + B_ij sin)``, ``I_d = sum_j E'_qj (B_ij cos - G_ij sin)``.

State ``x = [delta (n); omega (n); Eq_p (n)]`` (grouped, machine order), input
``u`` (n) = u_f, the SCR amplifier input.  Machine parameters are an input too
(``mach``, see :data:`MACHINE_FIELDS`), so Td0 perturbations or saturation
on/off need no new expressions and no recompilation.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..concurrency import locked_cache
from ..data.types import Case
from ..errors import DataError
from ..grid.network import ReducedNetwork

#: Columns of the machine-parameter matrix ``mach`` (n x len), in order.
#: ``sat_k`` = b/a of the saturation (0 = no saturation), ``sat_n`` its exponent; ``flux`` = 1
#: for a flux-decay machine, 0 for a classical one (E'_q constant: (3) multiplied by 0; its
#: ``Td0_p`` and ``kc`` columns then hold 1, and ``xd`` = ``xd_p``).
MACHINE_FIELDS = ("Pm", "H", "D", "xd", "xd_p", "Td0_p", "kc", "sat_k", "sat_n", "omega0", "flux")


@dataclass(frozen=True)
class SymbolicModel:
    """The plant (1)-(10) for n machines as named CasADi Functions.

    Functions (all vectorized over the machines):

    ``network(delta, Eq_p, G, B, e_inf) -> (I_re, I_im)``
        network current phasors at the internal nodes.
    ``machine(delta, omega, Eq_p, I_re, I_im, u, mach) -> (ddelta, domega, dEq_p, Pe, Qe, Iq, Id, Vt, Eq)``
        the machine layer, elementwise.
    ``plant(x, u, mach, G, B, e_inf) -> (xdot, Pe, Qe, Iq, Id, Vt)``
        the composition, ``xdot = f(x, u)``.
    """

    n: int
    network: ca.Function
    machine: ca.Function
    plant: ca.Function
    swing: ca.Function


@locked_cache(maxsize=16)
def _swing(n: int) -> ca.Function:
    """Swing equation (2) as a function of (omega, Pe): its Jacobian is the
    linear part of (13) that the robust design uses."""
    omega, Pe = ca.SX.sym("omega", n), ca.SX.sym("Pe", n)
    mach = ca.SX.sym("mach", n, len(MACHINE_FIELDS))
    Pm, H, D = mach[:, 0], mach[:, 1], mach[:, 2]
    omega0 = mach[:, MACHINE_FIELDS.index("omega0")]
    domega = -D / (2 * H) * omega + omega0 / (2 * H) * (Pm - Pe)   # (2)
    return ca.Function("swing", [omega, Pe, mach], [domega], ["omega", "Pe", "mach"], ["domega"])


def _machine_layer(n: int) -> ca.Function:
    delta, omega, Eq_p = (ca.SX.sym(s, n) for s in ("delta", "omega", "Eq_p"))
    I_re, I_im, u = (ca.SX.sym(s, n) for s in ("I_re", "I_im", "u"))
    mach = ca.SX.sym("mach", n, len(MACHINE_FIELDS))
    _, _, _, xd, xd_p, Td0_p, kc, sat_k, sat_n, _, flux = (mach[:, k] for k in range(len(MACHINE_FIELDS)))
    c, s = ca.cos(delta), ca.sin(delta)
    Iq = I_re * c + I_im * s                       # (8), machine frame
    Id = I_im * c - I_re * s                       # (9), paper's sign convention
    Pe = Eq_p * Iq                                 # (6)
    Qe = -Eq_p * Id                                # (7)
    Eq = Eq_p - (xd - xd_p) * Id                   # (4)
    Ef = kc * u                                    # (5)
    # saturation (SPEC.md s.4): k_s - 1 = (b/a) E'_q^(n-1); fmax keeps pow real if E'_q < 0
    ks_m1 = sat_k * ca.fmax(Eq_p, 0) ** (sat_n - 1)
    ddelta = omega                                 # (1)
    domega = _swing(n)(omega, Pe, mach)            # (2)
    dEq_p = flux * (Ef - Eq - ks_m1 * Eq_p) / Td0_p    # (3), with saturation; 0: classical
    Vt = ca.sqrt((Eq_p + xd_p * Id) ** 2 + (xd_p * Iq) ** 2)
    return ca.Function(
        "machine", [delta, omega, Eq_p, I_re, I_im, u, mach],
        [ddelta, domega, dEq_p, Pe, Qe, Iq, Id, Vt, Eq],
        ["delta", "omega", "Eq_p", "I_re", "I_im", "u", "mach"],
        ["ddelta", "domega", "dEq_p", "Pe", "Qe", "Iq", "Id", "Vt", "Eq"])


def emf(delta, Eq_p):
    """The internal EMF phasor E'_q e^{j delta} as (re, im) (elementwise; any CasADi type).

    Parameters
    ----------
    delta, Eq_p : casadi expression
        Rotor angles (rad) and E'_q (p.u.).
    """
    return Eq_p * ca.cos(delta), Eq_p * ca.sin(delta)


@locked_cache(maxsize=16)
def _emf_jacobian_map(n: int) -> ca.Function:
    d, E = ca.SX.sym("delta"), ca.SX.sym("Eq_p")
    return ca.Function("emf_jac", [d, E],
                       [ca.vec(ca.jacobian(ca.vertcat(*emf(d, E)), ca.vertcat(d, E)))]).map(n)


def emf_jacobian(delta, Eq_p):
    """Per machine (columns), vec of d(e_re, e_im)/d(delta, E'_q) (4 x n; rows d e_re/d delta,
    d e_im/d delta, d e_re/dE, d e_im/dE): CasADi's derivative of :func:`emf` on one machine
    (SX), mapped over the machines.

    Parameters
    ----------
    delta, Eq_p : casadi.MX
        Rotor angles and E'_q (n x 1).
    """
    return _emf_jacobian_map(delta.size1())(delta.T, Eq_p.T)


def network_jacobian(De, G, B):
    """(d[I_re; I_im]/d delta, d[I_re; I_im]/d E'_q), 2n x n each, by the chain rule through the
    EMFs: the network layer is linear in them, I = (G + jB) e (plus the infinite bus's term,
    which no machine state moves), so column j is column j of G + jB times d e_j.  (CasADi's own
    Jacobian of the dense network product took 8.5 s at 300 machines and 40 s at 500; this is
    O(n^2) scalings.)

    Parameters
    ----------
    De : casadi.MX
        :func:`emf_jacobian` (4 x n).
    G, B : casadi.MX
        The machines' n x n block of the network.
    """
    n = G.size1()
    row = lambda r: ca.repmat(r, n, 1)              # noqa: E731  (scales column j by r_j)
    cols = [(De[0, :], De[1, :]), (De[2, :], De[3, :])]
    return tuple(ca.vertcat(G * row(re) - B * row(im), B * row(re) + G * row(im)) for re, im in cols)


def _network_layer(n: int) -> ca.Function:
    delta, Eq_p = ca.MX.sym("delta", n), ca.MX.sym("Eq_p", n)
    G, B = ca.MX.sym("G", n + 1, n + 1), ca.MX.sym("B", n + 1, n + 1)
    e_inf = ca.MX.sym("e_inf", 2)                  # infinite bus phasor (re, im)
    e_m = emf(delta, Eq_p)
    e_re = ca.vertcat(e_m[0], e_inf[0])
    e_im = ca.vertcat(e_m[1], e_inf[1])
    I_re = ca.mtimes(G, e_re) - ca.mtimes(B, e_im)
    I_im = ca.mtimes(G, e_im) + ca.mtimes(B, e_re)
    return ca.Function("network", [delta, Eq_p, G, B, e_inf], [I_re[:n], I_im[:n]],
                       ["delta", "Eq_p", "G", "B", "e_inf"], ["I_re", "I_im"])


@locked_cache(maxsize=16)
def build_model(n: int) -> SymbolicModel:
    """Build the symbolic model for ``n`` machines (cached: built once per size).

    Parameters
    ----------
    n : int
        Machines (the infinite bus not counted).

    Returns
    -------
    SymbolicModel
    """
    if n < 1:
        raise DataError(f"n: a model needs at least one machine, got n = {n}")
    machine, network = _machine_layer(n), _network_layer(n)
    x, u = ca.MX.sym("x", 3 * n), ca.MX.sym("u", n)
    mach = ca.MX.sym("mach", n, len(MACHINE_FIELDS))
    G, B = ca.MX.sym("G", n + 1, n + 1), ca.MX.sym("B", n + 1, n + 1)
    e_inf = ca.MX.sym("e_inf", 2)
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    I_re, I_im = network(delta, Eq_p, G, B, e_inf)
    dd, dw, dE, Pe, Qe, Iq, Id, Vt, _ = machine(delta, omega, Eq_p, I_re, I_im, u, mach)
    plant = ca.Function("plant", [x, u, mach, G, B, e_inf],
                        [ca.vertcat(dd, dw, dE), Pe, Qe, Iq, Id, Vt],
                        ["x", "u", "mach", "G", "B", "e_inf"],
                        ["xdot", "Pe", "Qe", "Iq", "Id", "Vt"])
    return SymbolicModel(n, network, machine, plant, _swing(n))


# ----------------------------------------------------------------------------
# Numeric parameter packing (numpy only)


def machine_params(case: Case, Pm: np.ndarray, *, saturation: bool = True,
                   Td0_scale: np.ndarray | float = 1.0) -> np.ndarray:
    """The ``mach`` matrix (n x len(MACHINE_FIELDS)) for a case.

    Parameters
    ----------
    case : Case
        The case.
    Pm : ndarray
        Mechanical power per machine (p.u.).
    saturation : bool
        Include the case's saturation data (False: ``sat_k = 0``).
    Td0_scale : float or ndarray
        Multiplies each ``T'_d0`` (plant perturbation studies).
    """
    rows = []
    scale = np.asarray(Td0_scale, dtype=float)
    scale = np.full(case.n, float(scale)) if scale.ndim == 0 else np.broadcast_to(scale, (case.n,))
    for i, m in enumerate(case.machines):
        sat = m.saturation if saturation else None
        Td0 = 1.0 if m.classical else m.Td0_p * scale[i]     # unused when flux = 0
        rows.append([Pm[i], m.H, m.D, m.xd, m.xd_p, Td0, m.kc,
                     0.0 if sat is None else sat.b / sat.a, 1.0 if sat is None else sat.n,
                     case.omega0, 0.0 if m.classical else 1.0])
    return np.array(rows, dtype=float)


def infinite_bus_phasor(case: Case) -> np.ndarray:
    """``[V cos angle, V sin angle]`` of the infinite bus.

    Parameters
    ----------
    case : Case
        The case.
    """
    ib = case.infinite_bus
    return np.array([ib.V * np.cos(ib.angle), ib.V * np.sin(ib.angle)])


def network_args(case: Case, net: ReducedNetwork) -> dict[str, np.ndarray]:
    """Keyword arguments ``G``, ``B``, ``e_inf`` for the model's Functions.

    Parameters
    ----------
    case : Case
        The case (its infinite bus).
    net : ReducedNetwork
        The reduced network.
    """
    return {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": infinite_bus_phasor(case)}
