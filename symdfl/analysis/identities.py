"""The audit's identities: derived DFL quantities against the paper's hand forms on one
stage network, at sampled points (lossless: (11), (14), (15), (27); lossy: the channel split)."""

from __future__ import annotations

import numpy as np

from ..concurrency import BUILD_LOCK, locked_cache
from ..control.loop import CLASSICAL_EF_LIMIT
from ..data.types import Case
from ..grid.network import ReducedNetwork
from ..grid.powerflow import OperatingPoint
from ..symbolic import handforms as hf
from ..symbolic.codegen import compile_function
from ..symbolic.dfl import DFLDerivation
from ..symbolic.model import MACHINE_FIELDS, infinite_bus_phasor, machine_params


def residual(d: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per machine (axis 1; samples on axis 0, any further axes pooled): max_abs, max_rel.

    The scale floor is the root-mean-square of h pooled over all machines and
    samples (1 p.u. if the identity is identically zero on this network, e.g. a
    channel between machines that the stage decouples).

    Parameters
    ----------
    d, h : ndarray
        Derived and hand values.
    """
    n = d.shape[1]
    err = np.abs(d - h).swapaxes(0, 1).reshape(n, -1)
    ah = np.abs(h).swapaxes(0, 1).reshape(n, -1)
    s = float(np.sqrt(np.mean(ah ** 2)))
    scale = np.maximum(ah, s if s > 0 else 1.0)
    return err.max(axis=1), (err / scale).max(axis=1)


#: Up to this many machines the audit evaluates SX-expanded copies of the
#: derived Functions (the MX virtual machine is ~10x slower per point; on the 45-machine NPCC
#: grid the expanded copies took 400 MB and made the audit 3.6x faster).
EXPAND_MAX_N = 60
#: Up to this many machines (where the audit samples 10,000 points per identity) the mapped
#: Functions are generated to C and compiled (through the code cache) for blocks of
#: :data:`CHUNK` points: at 9 machines a call of the compensated model 0.49 s in the VM (with
#: the conversion of its outputs) against 0.054 s, to the bit; each compiles in 0.2-1.1 s.
COMPILE_MAX_N = 12
#: Points per call of a compiled mapped Function (the last block is padded with its last point).
CHUNK = 1000


def mapped(fun, N: int):
    """``fun`` mapped over N points (expanded to SX first up to EXPAND_MAX_N machines; compiled
    up to COMPILE_MAX_N), called with its inputs by name: an input given with N times its
    columns is one per point, any other is shared by the points (passed once: CasADi no longer
    copies it N times, which had made a call 3x slower).  Returns its outputs by name.

    Parameters
    ----------
    fun : casadi.Function
        The Function.
    N : int
        Points.
    """
    def call(**kwargs):
        shared = tuple(np.shape(kwargs[nm])[-1] != N * fun.size2_in(i) if nm in kwargs and
                       np.ndim(kwargs[nm]) == 2 else True for i, nm in enumerate(fun.name_in()))
        native = _compiled_map(fun, shared) if fun.size1_in(0) <= 3 * COMPILE_MAX_N else None
        if native is not None:
            return _in_chunks(native, fun, N, shared, kwargs)
        f = _mapped_function(fun, N, shared)
        with BUILD_LOCK:
            return f(**kwargs)
    return call


def _expanded(fun):
    return fun.expand() if fun.is_a("MXFunction") and fun.size1_in(0) <= 3 * EXPAND_MAX_N else fun


@locked_cache(maxsize=64)
def _mapped_function(fun, N: int, shared: tuple[bool, ...]):
    """The mapped (and expanded) copy of ``fun`` with these inputs shared, built once (19 ms
    each; every stage of the audit asks for the same ones)."""
    return _expanded(fun).map(N, list(shared), [False] * fun.n_out())


@locked_cache(maxsize=64)
def _compiled_map(fun, shared: tuple[bool, ...]):
    """The C call of ``fun`` mapped over :data:`CHUNK` points, or None (no compiler: then the
    virtual machine, with the code cache's warning)."""
    F = _expanded(fun).map(CHUNK, list(shared), [False] * fun.n_out())
    return compile_function(F, key_extra="audit").native()


def _in_chunks(native, fun, N: int, shared, kwargs) -> dict[str, np.ndarray]:
    """``native`` (a map over CHUNK points) over N points, block by block, outputs by name."""
    args = []
    for i, nm in enumerate(fun.name_in()):
        r, c = fun.size_in(i)
        a = np.asarray(kwargs[nm], dtype=float) if nm in kwargs else \
            np.zeros((r, c) if shared[i] else (r, c * N))
        if not shared[i]:                       # pad to whole blocks with the last point
            a = a.reshape(r, c * N)
            a = np.concatenate([a, np.tile(a[:, -c:], (1, (-N) % CHUNK))], axis=1)
        args.append(a)
    outs = [[] for _ in range(fun.n_out())]
    for b in range(0, N, CHUNK):
        block = [a if shared[i] else np.asfortranarray(
            a[:, b * fun.size2_in(i):(b + CHUNK) * fun.size2_in(i)]) for i, a in enumerate(args)]
        for j, v in enumerate(native(*block)):
            outs[j].append(v)
    # C order, as the virtual machine's outputs come: the einsum sums of the lossy identities
    # ran in another order on other strides (last-bit differences on the 39-bus case)
    return {nm: np.ascontiguousarray(np.concatenate(outs[j], axis=1)[:, :N * fun.size2_out(j)])
            for j, nm in enumerate(fun.name_out())}


def evaluate(fun, N: int, **kw) -> dict[str, np.ndarray]:
    """``fun`` at N points, outputs as float arrays by name.

    Parameters
    ----------
    fun : casadi.Function
        The Function.
    N : int
        Points.
    **kw
        Its inputs by name.
    """
    r = mapped(fun, N)(**kw)
    return {k: np.asarray(v, dtype=float) for k, v in r.items()}


def evaluate_stage(case: Case, deriv: DFLDerivation, op: OperatingPoint, net: ReducedNetwork,
                   S: dict[str, np.ndarray], K: np.ndarray, *,
                   hand_B: np.ndarray | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Derived vs hand values of every identity on one network.

    ``hand_B`` lets a test give the hand forms a different network than the
    derivation (the audit must then fail).  Returns ``{name: (derived, hand)}``
    with arrays of shape (N, n) or (N, n, n) (machine i on axis 1).

    Parameters
    ----------
    case : Case
        The case.
    deriv : DFLDerivation
        The derivation.
    op : OperatingPoint
        The operating point.
    net : ReducedNetwork
        The stage's network.
    S : dict
        The sampled points.
    K : ndarray
        Gains of the closed-loop identity (27).
    hand_B : ndarray, optional
        The hand forms' network (a test's fault injection).
    """
    n, N = case.n, S["delta"].shape[0]
    e_inf = infinite_bus_phasor(case)
    Bh = np.asarray(net.B) if hand_B is None else hand_B
    mach = machine_params(case, op.Pm0, saturation=False)
    # the hand forms' constants from the same columns (a classical machine's placeholders,
    # T'd0 = k_c = 1, keep its rows finite; the audit does not compare them)
    p = hf.Params(op.Pm0, *(mach[:, MACHINE_FIELDS.index(f)] for f in ("xd", "xd_p", "Td0_p", "kc")))
    X = np.hstack([S["delta"], S["omega"], S["Eq_p"]]).T        # (3n, N)
    net_kw = {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": e_inf}
    res: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    d, w, E, u, v = (S[k] for k in ("delta", "omega", "Eq_p", "u", "v"))

    lie = evaluate(deriv.lie, N, x=X, u=u.T, mach=mach, **net_kw)
    res["Pe_dot (Lie derivative of (6))"] = (lie["Pe_dot"].T, hf.Pe_dot(d, w, E, u, p, Bh, e_inf))
    Iq = hf.currents(d, E, Bh, e_inf)[0]
    res["b = dPe_dot/du = k_c I_q / T'd0 (singular set)"] = (lie["b"].T, p.kc * Iq / p.Td0_p)

    v11 = hf.v_of_u(d, w, E, u, p, Bh, e_inf)
    u_back = evaluate(deriv.law, N, x=X, v=v11.T, mach=mach, **net_kw)["u"].T
    res["(11) inverted by the derived law: u(v(u)) = u"] = (u_back, u)

    u15 = evaluate(deriv.law, N, x=X, v=v.T, mach=mach, **net_kw)["u"].T
    res["(15) DFL law"] = (u15, hf.law(d, w, E, v, p, Bh, e_inf))

    comp = evaluate(deriv.compensated, N, x=X, v=v.T, mach_plant=mach, mach_law=mach, **net_kw)
    dE_h = hf.Eq_p_dot(d, E, hf.law(d, w, E, v, p, Bh, e_inf), p, Bh, e_inf)
    res["(14) remote terms of the compensated model"] = (
        comp["remainder"].T, hf.remote_terms(d, w, E, dE_h, Bh, e_inf))
    g2_h, g1_h = hf.channels(d, E, Bh, e_inf)
    G2 = comp["Gamma_delta"].T.reshape(N, n, n).transpose(0, 2, 1)
    G1 = comp["Gamma_E"].T.reshape(N, n, n).transpose(0, 2, 1)
    res["(16) channel gamma_2ij (coefficient of omega_j)"] = (G2, g2_h)
    res["(16) channel E'_qi B_ij sin(delta_ij) (coefficient of dE'_qj)"] = (G1, g1_h)
    rem_from_channels = (np.einsum("kij,kj->ki", G2, w) + np.einsum("kij,kj->ki", G1, comp["dEq_p"].T))
    res["remainder = Gamma_delta omega + Gamma_E dE'_q"] = (comp["remainder"].T, rem_from_channels)

    u27_h, v27 = hf.law_closed(d, w, E, K, op.delta0, p, Bh, e_inf)
    z_Pe = lie_Pe(deriv, X, mach, net_kw, N)
    z = np.stack([d - op.delta0, w, z_Pe - op.Pm0], axis=-1)
    v_d = -np.einsum("ik,nik->ni", K, z)
    u27 = evaluate(deriv.law, N, x=X, v=v_d.T, mach=mach, **net_kw)["u"].T
    res["(27)-(28) closed-loop law with v = -K x"] = (u27, u27_h)
    return res


def evaluate_lossy_stage(case: Case, deriv: DFLDerivation, op: OperatingPoint, net: ReducedNetwork,
                         S: dict[str, np.ndarray]):
    """Identities on a lossy network (the paper's hand forms are lossless and do not apply):

    * the remainder of the paper-form law equals its derived channels (all of them, the self
      flux term E'_qi G_ii dE'_qi included);
    * with the 'exact' law the remainder equals the remote channels only: the derived law
      linearizes exactly;

    and the size of the term the paper's law leaves, E'_qi G_ii dE'_qi.

    Parameters
    ----------
    case : Case
        The case.
    deriv : DFLDerivation
        The derivation.
    op : OperatingPoint
        The operating point.
    net : ReducedNetwork
        The stage's network.
    S : dict
        The sampled points.
    """
    n, N = case.n, S["delta"].shape[0]
    e_inf = infinite_bus_phasor(case)
    mach = machine_params(case, op.Pm0, saturation=False)
    X = np.hstack([S["delta"], S["omega"], S["Eq_p"]]).T
    kw = {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": e_inf}
    comp = evaluate(deriv.compensated, N, x=X, v=S["v"].T, mach_plant=mach, mach_law=mach, **kw)
    G2 = comp["Gamma_delta"].T.reshape(N, n, n).transpose(0, 2, 1)
    G1 = comp["Gamma_E"].T.reshape(N, n, n).transpose(0, 2, 1)
    w = S["omega"]
    chans = np.einsum("kij,kj->ki", G2, w) + np.einsum("kij,kj->ki", G1, comp["dEq_p"].T)
    ex = evaluate(deriv.exact_check, N, x=X, v=S["v"].T, mach_plant=mach, mach_law=mach, **kw)
    res = {"remainder = Gamma_delta omega + Gamma_E dE'_q (lossy)": (comp["remainder"].T, chans),
           "exact law: remainder = remote channels only (lossy)": (ex["remainder"].T,
                                                                  ex["remote_channels"].T)}
    # the self term with the field voltage the exciter can deliver (law output clipped to the
    # limits): the unclipped law asks for huge E_f near I_q = 0, which no machine sees
    u = evaluate(deriv.law, N, x=X, v=S["v"].T, mach=mach, **kw)["u"]
    kc = np.array([m.kc for m in case.machines])[:, None]
    lo = np.array([max(m.Ef_min, -CLASSICAL_EF_LIMIT) for m in case.machines])[:, None]
    hi = np.array([min(m.Ef_max, CLASSICAL_EF_LIMIT) for m in case.machines])[:, None]
    u_c = np.clip(kc * u, lo, hi) / kc
    dE = evaluate(deriv.model.plant, N, x=X, u=u_c, mach=mach, **kw)["xdot"][2 * n:]
    self_term = np.abs(np.einsum("kii->ki", G1) * dE.T)
    Td0 = mach[:, MACHINE_FIELDS.index("Td0_p")]
    scale = np.abs(S["v"]).mean(axis=0) / Td0          # typical size of v/T'd0 in (14)
    info = {"paper_law_error_max": {m.name: float(self_term[:, i].max()) for i, m in enumerate(case.machines)},
            "paper_law_error_rms_over_v_scale": {
                m.name: float(np.sqrt(np.mean(self_term[:, i] ** 2)) / scale[i])
                for i, m in enumerate(case.machines)},
            "unclipped_max": {m.name: float(np.abs(ex["self_flux_term_paper_law"][i]).max())
                              for i, m in enumerate(case.machines)},
            "G_ii": {m.name: float(net.G[i, i]) for i, m in enumerate(case.machines)}}
    return res, info


def lie_Pe(deriv: DFLDerivation, X: np.ndarray, mach: np.ndarray, net_kw: dict, N: int) -> np.ndarray:
    """Pe from the symbolic plant at sampled states, (N, n).

    Parameters
    ----------
    deriv : DFLDerivation
        The derivation.
    X : ndarray
        States (3n x N).
    mach : ndarray
        Machine parameters.
    net_kw : dict
        ``G``, ``B``, ``e_inf``.
    N : int
        Points.
    """
    r = mapped(deriv.model.plant, N)(x=X, u=np.zeros((deriv.n, N)), mach=mach, **net_kw)
    return np.asarray(r["Pe"], dtype=float).T
