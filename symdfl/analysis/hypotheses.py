"""Audit of the hypotheses behind a certificate, against the model's true coupling signals.

A certificate of ``symdfl.certification.lmi`` proves that V decreases for every trajectory of (16) that
satisfies (17)-(20), the Assumption and the bounds of Remarks 3.3-3.4.  Whether the real
plant's coupling signals satisfy those hypotheses is a separate question, checked here at
every operating point and along simulated fault trajectories (every scenario, the given
gains), with the derived channels of ``symdfl.symbolic.dfl`` (``Gamma_delta`` = gamma_2ij,
``Gamma_E`` dE'_qj = gamma_1ij g_1ij).  Each violation says where and by how much.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..concurrency import BUILD_LOCK, locked_cache
from ..data.types import Case
from ..symbolic.dfl import derive_core
from ..symbolic.model import infinite_bus_phasor, machine_params
from ..control.robust import case_bounds, required_loss_factor
from ..grid.powerflow import solve_power_flow
from ..grid.stages import prepare
from ..sim.simulate import simulate


#: Samples per stage of a trajectory at which the hypotheses are evaluated (evenly spaced;
#: a 10 s run of a stiff design has ~10^5 steps, and the signals vary on the scale of the
#: electromechanical modes, ~0.1 s, so 2000 samples per stage resolve them).
AUDIT_SAMPLES = 2000

#: Up to this many machines the channels are evaluated as an SX expansion of the derived MX
#: graph (5.7x faster at n = 100, 221,200 instructions; the expansion 1.1 s, growing like n²).
CHANNELS_SX_MAX_N = 150


@locked_cache(maxsize=8)
def channel_function(n: int) -> ca.Function:
    """The derived channels (Gamma_delta, Gamma_E) of the compensated model alone, expanded to
    SX up to :data:`CHANNELS_SX_MAX_N` machines (same inputs as ``compensated``).

    Parameters
    ----------
    n : int
        Machines.
    """
    comp = derive_core(n).compensated
    ins = [comp.mx_in(i) for i in range(comp.n_in())]
    outs = comp.call(ins)
    f = ca.Function("channels", ins, [outs[comp.index_out("Gamma_delta")],
                                      outs[comp.index_out("Gamma_E")]],
                    comp.name_in(), ["Gamma_delta", "Gamma_E"])
    return f.expand() if n <= CHANNELS_SX_MAX_N else f


def _track(store: dict, name: str, ratio: np.ndarray, where: list[str]) -> None:
    k = int(np.nanargmax(ratio))
    if ratio[k] > store.get(name, (-np.inf, ""))[0]:
        store[name] = (float(ratio[k]), where[k])


def _stage_samples(tr, prep):
    """(stage index, stage network, sample indices) of a trajectory, at most AUDIT_SAMPLES per
    stage (evenly spaced, the stage's first step kept)."""
    starts = np.array([s.t_start for s in prep.stages])
    stage_of = np.searchsorted(starts, tr.t, side="right") - 1
    # the last sample of a stage belongs to the next stage's network when on the boundary
    for s_idx, st in enumerate(prep.stages):
        sel = np.flatnonzero(stage_of == s_idx)
        if sel.size == 0:
            continue
        if sel.size > AUDIT_SAMPLES:
            sel = sel[np.unique(np.linspace(0, sel.size - 1, AUDIT_SAMPLES).astype(int))]
        yield st, sel


def _stage_ratios(case, deriv, tr, op, st, sel, mach, lim, worst, where) -> None:
    """Track every hypothesis' worst ratio over one stage's samples."""
    n, ds = case.n, case.design
    g1_bar, g2_bar, Pe_max, rho = lim
    off = ~np.eye(n, dtype=bool)
    X = np.vstack([tr.delta[sel].T, tr.omega[sel].T, tr.Eq_p[sel].T])
    kw = {"G": np.asarray(st.G), "B": np.asarray(st.B), "e_inf": infinite_bus_phasor(case)}
    N = sel.size
    with BUILD_LOCK:
        comp = channel_function(n).map(N)(x=X, v=np.zeros((n, N)), mach_plant=mach, mach_law=mach, **kw)
        plant = deriv.model.plant.map(N)(x=X, u=(tr.Ef[sel] / [m.kc for m in case.machines]).T,
                                         mach=mach, **kw)
    Gd = np.asarray(comp["Gamma_delta"]).T.reshape(N, n, n).transpose(0, 2, 1)
    GE = np.asarray(comp["Gamma_E"]).T.reshape(N, n, n).transpose(0, 2, 1)
    dE = np.asarray(plant["xdot"])[2 * n:].T                       # (N, n)
    # gamma_2ij (j = i included) against |Pe_i|max
    r2 = (np.abs(Gd) / g2_bar[None]).reshape(N, -1).max(axis=1)
    _track(worst, "Remark 3.4: |gamma_2ij| <= |Pe_i|max", r2, where)
    # the network's losses against the design's loss factor
    need = required_loss_factor(st.G, st.B, n)
    _track(worst, "lossy coupling: |Y_ij| <= rho_i |B_ij| (loss factor)",
           np.full(N, (need / rho).max()), where)
    # gamma_1ij g_1ij = Gamma_E[i, j] dE'_qj against gamma1_bar |g_1ij|, with the
    # channel g_1ij = sin(delta_ij + phi_ij), phi_ij = atan2(G_ij, B_ij) (robust.bounds)
    d = tr.delta[sel]
    phi = np.arctan2(np.asarray(st.G)[:n, :n], np.asarray(st.B)[:n, :n])
    sin_ij = np.abs(np.sin(d[:, :, None] - d[:, None, :] + phi[None]))
    term = np.abs(GE * dE[:, None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(off[None], term / (g1_bar[None] * sin_ij), 0.0)
    r1 = np.nan_to_num(r1, nan=0.0, posinf=np.inf).reshape(N, -1).max(axis=1)
    _track(worst, f"Remark 3.4: |gamma_1ij| <= rho_i ({ds.Ef_ceiling_factor:g} - 1) "
                  f"|Pe_i|max / T'd0j,min", r1, where)
    # Pe within its stated bound
    _track(worst, "|Pe_i| <= |Pe_i|max", (np.abs(tr.Pe[sel]) / Pe_max).max(axis=1), where)
    # Assumption for g_1ij = sin(delta_i - delta_j): |g| <= |Ddelta_i| + |Ddelta_j|
    Dd = np.abs(d - op.delta0)
    rhs = Dd[:, :, None] + Dd[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        ra = np.where(off[None], sin_ij / rhs, 0.0)
    ra = np.nan_to_num(ra, nan=0.0, posinf=np.inf).reshape(N, -1).max(axis=1)
    _track(worst, ASSUMPTION_G1, ra, where)


#: Above this many machines ``symdfl certify`` skips the audit unless asked (it simulates every
#: scenario with the stiff robust loop: at 500 machines RK4 needs ~48,000 steps of ~8 ms and
#: Rodas4 a dense 1000 x 1000 inverse per attempt; at 100 machines it took 1 min).
AUDIT_MAX_N = 150
#: The Assumption on the flux channel.
ASSUMPTION_G1 = "Assumption: |g_1ij| <= |Ddelta_i| + |Ddelta_j|"


def audit_assumptions(case: Case, K: np.ndarray, *, scenarios: list[str] | None = None) -> list[dict]:
    """Worst ratio signal/bound of each hypothesis (> 1: violated), at operating points and
    along every scenario simulated with gains K.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    K : ndarray
        The gains (n x 3) simulated with the DFL law.
    scenarios : list of str, optional
        Default every scenario.

    Returns
    -------
    list of dict
        ``{"name", "holds", "worst", "where"}`` per hypothesis; empty for a case with classical
        machines (the certificate does not cover them: :func:`symdfl.certification.certify.certify`).
    """
    if case.classical_names:
        return []
    n, ds = case.n, case.design
    names = list(case.machine_names)
    bl = case_bounds(case)
    lim = (np.array([[bl[i].gamma1.get(names[j], 0.0) for j in range(n)] for i in range(n)]),
           np.array([[bl[i].gamma2[names[j]] for j in range(n)] for i in range(n)]),
           np.array([m.Pe_max for m in ds.machines]), np.array([m.loss_factor for m in ds.machines]))
    deriv = derive_core(n)
    worst: dict[str, tuple[float, str]] = {}
    for sc in (scenarios or [s.name for s in case.scenarios]):
        prep = prepare(case, sc)
        tr = simulate(case, sc, "robust", K=K, prepared=prep)
        mach = machine_params(case, prep.op.Pm0)
        for st, sel in _stage_samples(tr, prep):
            where = [f"{sc}/{st.name} t = {tr.t[k]:.3f} s" for k in sel]
            _stage_ratios(case, deriv, tr, prep.op, st, sel, mach, lim, worst, where)
    # at the operating point itself the Assumption on g_1 cannot hold: Ddelta = 0 but
    # sin(delta_ij0) != 0 (the channel's product with gamma_1 vanishes there, g_1 does not)
    key = ASSUMPTION_G1
    if key in worst and not np.isfinite(worst[key][0]):
        vals = []
        for spec in case.operating_points:
            d0 = solve_power_flow(case, spec).delta0
            vals.append((float(np.abs(np.sin(d0[:, None] - d0[None, :])).max()), spec.name))
        v, nm = max(vals)
        worst[key] = (np.inf, f"{worst[key][1]}: at every operating point Ddelta = 0 while "
                              f"|sin(delta_ij0)| > 0 (largest {v:.4f}, {nm})")
    out = [{"name": name, "holds": bool(ratio <= 1.0), "worst": ratio, "where": where}
           for name, (ratio, where) in worst.items()]
    out.append({"name": "Assumption: |g_2ij| = |omega_j| <= |omega_j| (W_2ij = [0 1 0])",
                "holds": True, "worst": 1.0, "where": "identically (by construction)"})
    out.append({"name": "Remark 3.3: |mu_i| <= |mu_i|max (T'd0 within its stated range)",
                "holds": True, "worst": 0.0,
                "where": "nominal T'd0 in these simulations; the bound is the design's"})
    return out
