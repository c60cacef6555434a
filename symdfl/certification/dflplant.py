r"""The plant of a DFL certified-CCT proof, rebuilt by the checker with its own code (issue 15):
n flux-decay machines with saturation on a lossless or lossy network without loads, the DFL
law (15) with v = v0 − K z (23), z = [δ − δ0, ω, P_e − P_m], and the excitation limiter.
Nothing here is shared with the producer (:mod:`.clearing`, :mod:`.reach`, :mod:`.interval`,
:mod:`symdfl.symbolic`); the exact network helpers come from :mod:`.cctplant`, the checker's
own module.

* **The stage networks**, in exact complex rational arithmetic from the parsed case: the bus
  admittance matrix, every machine's internal node behind j x'_d, the fault stage as the case
  format defines it (:func:`.cctplant.fault_network`), and the Kron reduction to the internal
  nodes and the infinite bus (last).  Then rounded outward into balls.
* **The operating point**, in ball arithmetic: the terminal angles θ_i with
  P_i(θ) = Σ_j V_i V_j (G_ij cos θ_ij + B_ij sin θ_ij) = P_m,i on the pre-fault network
  reduced to the terminal buses and the infinite bus, proved by Krawczyk's test around a
  float Newton solution; then E' = V_t + j x'_d I_t, δ0 = arg E', E'_q0 = |E'|,
  E_f0 = E_q + S(E'_q) E'_q (the flux equation at rest) and the bumpless
  v0 = E_f0 I_q − P_m + (x_d − x'_d) I_d I_q (the law at rest gives E_f0).
* **The closed loop** typed here from (1)–(10) and (15):

  .. math::

      I_q + j I_d = e^{-j\delta_i} \sum_j (G_{ij} + jB_{ij}) E'_{qj} e^{j\delta_j},\quad
      P_e = E'_q I_q,\ Q_e = -E'_q I_d,

      E_f^{raw} = \bigl(v + P_m - (x_d - x'_d) I_d I_q + T'_{d0} Q_e \omega\bigr) / I_q,\quad
      E_f = \mathrm{clip}(E_f^{raw}, E_{f,min}, E_{f,max}),

      \dot\delta = \omega,\ \dot\omega = \tfrac{\omega_0}{2H}(P_m - P_e) - \tfrac{D}{2H}\omega,\
      \dot E'_q = \bigl(E_f - E'_q + (x_d - x'_d) I_d - (b/a) E_q'^{\,n_s} \bigr) / T'_{d0}.

  The law's guard of |I_q| is not modelled: every box on which |I_q| may reach the guard is
  rejected (:data:`IQ_GUARD`), so where the checker accepts, the guard is the identity.  The
  limiter is written in E_f − E_q, with E^{raw} − E_q = (v − (P_e − P_m) + T'_{d0} Q_e ω) / I_q
  (the I_d terms of (15) and (4) cancel exactly): for the value,
  E_f − E_q = clip(E^{raw} − E_q, E_min − E_q, E_max − E_q) (exact in balls where it is
  decided, the union of both branches where not); for CasADi's derivatives, by its two
  selectors, s_hi (E_max − E_q) + s_lo (E_min − E_q) + (1 − s_hi − s_lo)(E^{raw} − E_q), whose
  derivative (1 − s_hi − s_lo) d(E^{raw} − E_q) + ... gives, where a selector is undecided
  ([0, 1]), the hull of both branches (CasADi's derivative of fmin / fmax is a quotient, NaN
  there).
  k_c cancels: E_f = k_c u with u = (…)/(k_c I_q).
  CasADi serves only as the differentiation engine (its SX graphs of these formulas, J, J f
  and their derivatives), which :class:`.ballsx.BallFunction` replays in python-flint's ``arb`` with
  its own code (:mod:`.ballsx`); every parameter enters as a ball.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
from flint import arb, arb_mat

from .cctplant import (CctRejected, ball, cadd, cinv, crat, cneg, fault_network, kron_exact,
                       scenario_lines, ybus_exact)

#: The law's singularity guard of the simulator (p.u. of |I_q|): a box where |I_q| may fall
#: below it is rejected.
IQ_GUARD = 1e-3
#: Per machine, the parameters of the closed loop, in the order of the parameter vector.
MACHINE_PARAMS = ("Pm", "H", "D", "xd", "xd_p", "Td0_p", "sat_k", "sat_n", "Ef_min", "Ef_max",
                  "K_delta", "K_omega", "K_Pe", "delta0", "v0")

ZERO = (Fraction(0), Fraction(0))


# --- the stage networks ---------------------------------------------------------------------
def _internal(case, Y: dict, grounded: set) -> tuple:
    """Y with every machine's internal node behind j x'_d; the node names."""
    Y = dict(Y)
    nodes = []
    for m in case.machines:
        node = ("internal", m.name)
        ym = cinv(crat(complex(0.0, m.xd_p)))
        for key, y in (((node, node), ym), ((m.bus, m.bus), ym), ((node, m.bus), cneg(ym)),
                       ((m.bus, node), cneg(ym))):
            if m.bus not in grounded or key == (node, node):
                Y[key] = cadd(Y.get(key, ZERO), y)
        nodes.append(node)
    return Y, nodes


def _reduced(case, lines, shunts, grounded) -> list:
    """The network of one stage reduced to (internal nodes, infinite bus): (n+1) x (n+1)
    exact complex rationals."""
    Y, internal = _internal(case, ybus_exact(case, lines, shunts, grounded), grounded)
    keep = internal + [case.infinite_bus.bus]
    R = kron_exact(Y, sorted({k for key in Y for k in key}, key=str), keep)
    return [[R.get((a, b), ZERO) for b in keep] for a in keep]


def stage_networks(case, scenario_name: str) -> dict:
    """The reduced network of every stage of the scenario, exactly: ``{stage: (n+1) x (n+1)
    list of (re, im) Fractions}``, stages ``prefault``, ``fault``, ``open`` and, if the line
    recloses, ``reclosed``.

    Parameters
    ----------
    case : Case
        The parsed case.
    scenario_name : str
        The scenario.
    """
    _covered(case)
    sc = case.scenario(scenario_name)
    op = case.operating_point(sc.operating_point)
    lines = scenario_lines(case, sc, op)
    fault_lines, others, sh, grounded = fault_network(case, sc, lines)
    pre = _reduced(case, lines, {}, set())
    out = {"prefault": pre, "fault": _reduced(case, fault_lines, sh, grounded),
           "open": _reduced(case, others, {}, set())}
    if sc.fault.t_reclose is not None:
        out["reclosed"] = pre
    return out


def not_covered(case) -> str:
    """Why this checker does not cover ``case`` ("" when it does).

    Parameters
    ----------
    case : Case
        The parsed case.
    """
    loaded = [b.id for b in case.buses if b.load_p or b.load_q]
    if loaded:
        return (f"loads at {', '.join(loaded[:5])}{' ...' if len(loaded) > 5 else ''} (not "
                f"covered by the DFL checker: the load admittances need the power flow's voltages)")
    if case.classical_names:
        return (f"classical machines {', '.join(case.classical_names)} (the DFL checker covers "
                f"flux-decay machines under the DFL law)")
    buses = [m.bus for m in case.machines]
    if len(set(buses)) != len(buses):
        return "two machines on one bus (not covered by the DFL checker)"
    return ""


def _covered(case) -> None:
    why = not_covered(case)
    if why:
        raise CctRejected(f"case: {why}")


# --- the operating point --------------------------------------------------------------------
def _terminal_network(case, lines) -> tuple:
    """The pre-fault network reduced to (terminal buses, infinite bus), as balls G, B."""
    Y = ybus_exact(case, lines, {}, set())
    keep = [m.bus for m in case.machines] + [case.infinite_bus.bus]
    R = kron_exact(Y, sorted({k for key in Y for k in key}, key=str), keep)
    G = [[ball(R.get((a, b), ZERO)[0]) for b in keep] for a in keep]
    B = [[ball(R.get((a, b), ZERO)[1]) for b in keep] for a in keep]
    return G, B


def _injections(theta, V, G, B):
    """P_i and dP_i/dθ_k at the terminal buses (θ and V include the infinite bus last)."""
    n = len(theta) - 1
    P = [sum((V[i] * V[j] * (G[i][j] * (theta[i] - theta[j]).cos()
                             + B[i][j] * (theta[i] - theta[j]).sin()) for j in range(n + 1)),
             arb(0)) for i in range(n)]
    J = [[arb(0)] * n for _ in range(n)]
    for i in range(n):
        for k in range(n):
            if k == i:
                J[i][k] = sum((V[i] * V[j] * (-G[i][j] * (theta[i] - theta[j]).sin()
                                              + B[i][j] * (theta[i] - theta[j]).cos())
                               for j in range(n + 1) if j != i), arb(0))
            else:
                J[i][k] = V[i] * V[k] * (G[i][k] * (theta[i] - theta[k]).sin()
                                         - B[i][k] * (theta[i] - theta[k]).cos())
    return P, J


def _mid(M) -> np.ndarray:
    return np.array([[float(v.mid()) for v in row] for row in M])


def operating_point(case, scenario_name: str, r: float = 1e-9) -> dict:
    """The operating point in balls (module docstring): per machine ``Pm, Vt, theta`` (the
    terminal angle, proved by Krawczyk's test within ``r``), ``delta0, Eq_p0, Iq0, Id0, Ef0,
    v0``; ``e_inf`` (re, im) of the infinite bus.

    Parameters
    ----------
    case : Case
        The parsed case.
    scenario_name : str
        The scenario (its operating point and network).
    r : float
        The radius of the ball around the float solution in which Krawczyk's test proves the
        unique power-flow solution.
    """
    _covered(case)
    sc = case.scenario(scenario_name)
    spec = case.operating_point(sc.operating_point)
    n, ib = case.n, case.infinite_bus
    G, B = _terminal_network(case, scenario_lines(case, sc, spec))
    Pm = [ball(p) for p in spec.Pm]
    V = [ball(v) for v in spec.Vt] + [ball(ib.V)]
    th_ib = ball(ib.angle)
    th = np.full(n, float(ib.angle))
    for _ in range(50):                                   # float Newton from a flat start
        P, J = _injections([arb(t) for t in th] + [th_ib], V, G, B)
        step = np.linalg.solve(_mid(J), np.array([float((p - q).mid()) for p, q in zip(P, Pm)]))
        th = th - step
        if np.abs(step).max() < 1e-15:
            break
    theta = _krawczyk(th, r, th_ib, V, G, B, Pm)
    return _machine_state(case, spec, theta + [th_ib], V, Pm, G, B)


def _krawczyk(th: np.ndarray, r: float, th_ib, V, G, B, Pm) -> list:
    n = len(th)
    P, J = _injections([arb(t) for t in th] + [th_ib], V, G, B)
    Yi = arb_mat(np.linalg.inv(_mid(J)).tolist())
    X = [arb(float(t), r) for t in th]
    _, JX = _injections(X + [th_ib], V, G, B)
    F = arb_mat([[p - q] for p, q in zip(P, Pm)])
    eye = arb_mat(n, n, [int(i == j) for i in range(n) for j in range(n)])
    K = Yi * F * -1 + (eye - Yi * arb_mat(JX)) * arb_mat([[arb(0, r)] for _ in range(n)])
    if not all(abs(K[i, 0]) < r for i in range(n)):
        raise CctRejected(f"operating point: no power-flow solution proved within {r:g} rad of "
                          f"the float one (Krawczyk)")
    return [arb(float(t)) + K[i, 0] for i, t in enumerate(th)]


def _machine_state(case, spec, theta, V, Pm, G, B) -> dict:
    n = case.n
    out = {k: [] for k in ("Pm", "Vt", "theta", "delta0", "Eq_p0", "Iq0", "Id0", "Ef0", "v0")}
    for i, m in enumerate(case.machines):
        Vre = [V[j] * theta[j].cos() for j in range(n + 1)]
        Vim = [V[j] * theta[j].sin() for j in range(n + 1)]
        Ire = sum((G[i][j] * Vre[j] - B[i][j] * Vim[j] for j in range(n + 1)), arb(0))
        Iim = sum((B[i][j] * Vre[j] + G[i][j] * Vim[j] for j in range(n + 1)), arb(0))
        xdp = ball(m.xd_p)
        Ere, Eim = Vre[i] - xdp * Iim, Vim[i] + xdp * Ire          # E' = V_t + j x'_d I_t
        E, d = (Ere * Ere + Eim * Eim).sqrt(), arb.atan2(Eim, Ere)
        Iq, Id = Ire * d.cos() + Iim * d.sin(), Iim * d.cos() - Ire * d.sin()
        xd = ball(m.xd)
        sk, sn = _saturation(m)
        Ef0 = E - (xd - xdp) * Id + sk * E ** sn                   # (3) at rest, (4)
        v0 = Ef0 * Iq - Pm[i] + (xd - xdp) * Id * Iq               # (15) at rest
        for k, v in zip(out, (Pm[i], V[i], theta[i], d, E, Iq, Id, Ef0, v0), strict=True):
            out[k].append(v)
    out["e_inf"] = (V[n] * theta[n].cos(), V[n] * theta[n].sin())
    return out


def _saturation(m) -> tuple:
    """(b/a, n) of the saturation, (0, 1) without."""
    s = m.saturation
    return (ball(Fraction(s.b) / Fraction(s.a)), ball(s.n)) if s else (arb(0), arb(1))


# --- the closed loop ------------------------------------------------------------------------
def parameters(case, scenario_name: str, K) -> dict:
    """The closed loop's parameter balls of every stage: ``{stage: list}`` in the order of
    :func:`closed_loop`'s parameter vector, and the operating point (``"op"``).

    Parameters
    ----------
    case : Case
        The parsed case.
    scenario_name : str
        The scenario.
    K : sequence
        The gains, n rows [K_delta, K_omega, K_Pe] (exact binary64 numbers).
    """
    op = operating_point(case, scenario_name)
    per = []
    for i, m in enumerate(case.machines):
        sk, sn = _saturation(m)
        vals = {"Pm": op["Pm"][i], "H": ball(m.H), "D": ball(m.D), "xd": ball(m.xd),
                "xd_p": ball(m.xd_p), "Td0_p": ball(m.Td0_p), "sat_k": sk, "sat_n": sn,
                "Ef_min": ball(m.Ef_min), "Ef_max": ball(m.Ef_max), "K_delta": ball(K[i][0]),
                "K_omega": ball(K[i][1]), "K_Pe": ball(K[i][2]), "delta0": op["delta0"][i],
                "v0": op["v0"][i]}
        per += [vals[k] for k in MACHINE_PARAMS]
    out = {"op": op}
    for name, Y in stage_networks(case, scenario_name).items():
        G = [ball(y[0]) for row in Y for y in row]
        B = [ball(y[1]) for row in Y for y in row]
        out[name] = G + B + list(op["e_inf"]) + [ball(case.omega0)] + per
    return out


def closed_loop(n: int, limiter: bool = True) -> tuple[ca.SX, ca.SX, ca.SX, dict]:
    """(x, q, xdot, signals) as CasADi SX: the closed loop of the module docstring, x the 3n
    states [δ; ω; E'_q], q the parameters (:func:`parameters`), signals ``Iq``, ``Ef_raw``,
    ``Eq_p`` (n-vectors) for the checks on a box and ``xdot_d``, the same right-hand side
    with the limiter by its selectors, to differentiate (module docstring).

    Parameters
    ----------
    n : int
        Machines.
    limiter : bool
        False: E_f = E_f^raw (the smooth law, which is the plant's where the limiter is proved
        inactive: the terminal region).
    """
    N1, k = n + 1, len(MACHINE_PARAMS)
    x = ca.SX.sym("x", 3 * n)
    q = ca.SX.sym("q", 2 * N1 * N1 + 3 + k * n)
    G = ca.reshape(q[:N1 * N1], N1, N1).T                   # row-major in q
    B = ca.reshape(q[N1 * N1:2 * N1 * N1], N1, N1).T
    e_re, e_im, w0 = q[2 * N1 * N1], q[2 * N1 * N1 + 1], q[2 * N1 * N1 + 2]
    M = ca.reshape(q[2 * N1 * N1 + 3:], k, n)              # column i: machine i
    par = {name: M[j, :].T for j, name in enumerate(MACHINE_PARAMS)}
    d, w, E = x[:n], x[n:2 * n], x[2 * n:]
    Ere = ca.vertcat(E * ca.cos(d), e_re)
    Eim = ca.vertcat(E * ca.sin(d), e_im)
    Ire = ca.mtimes(G[:n, :], Ere) - ca.mtimes(B[:n, :], Eim)
    Iim = ca.mtimes(B[:n, :], Ere) + ca.mtimes(G[:n, :], Eim)
    Iq = Ire * ca.cos(d) + Iim * ca.sin(d)                      # (8), machine frame
    Id = Iim * ca.cos(d) - Ire * ca.sin(d)                      # (9)
    Pe, Qe = E * Iq, -E * Id                                    # (6), (7)
    p = par
    z_d, z_P = d - p["delta0"], Pe - p["Pm"]
    v = p["v0"] - (p["K_delta"] * z_d + p["K_omega"] * w + p["K_Pe"] * z_P)          # (23)
    # (15): E_f^raw - E_q = (v - (P_e - P_m) + T'd0 Q_e omega) / I_q, the law and the plant
    # sharing x_d, x'_d here (so the I_d terms of (15) and (4) cancel exactly: fewer
    # repeated variables, narrower enclosures)
    Eq = E - (p["xd"] - p["xd_p"]) * Id                          # (4)
    raw_minus_Eq = (v - z_P + p["Td0_p"] * Qe * w) / Iq          # (15)
    Ef_raw = raw_minus_Eq + Eq
    dw = w0 / (2 * p["H"]) * (p["Pm"] - Pe) - p["D"] / (2 * p["H"]) * w   # (2)
    sat = p["sat_k"] * E ** p["sat_n"]                          # (3)'s saturation term
    if not limiter:
        xdot = ca.vertcat(w, dw, (raw_minus_Eq - sat) / p["Td0_p"])
        return x, q, xdot, {"Iq": Iq, "Ef_raw": Ef_raw, "Eq_p": E, "xdot_d": xdot}
    # the limiter in E_f - E_q: clip(raw - E_q, E_min - E_q, E_max - E_q), exact in balls
    # where it is decided and the union of both branches where not (the value) ...
    clipped = ca.fmin(ca.fmax(raw_minus_Eq, p["Ef_min"] - Eq), p["Ef_max"] - Eq)
    # ... and by its two selectors for CasADi's derivatives ((1 - s_hi - s_lo) d(raw), [0, 1]
    # where undecided: the Clarke Jacobian's hull; CasADi's derivative of fmin / fmax is a
    # quotient that is NaN there)
    s_hi, s_lo = Ef_raw > p["Ef_max"], Ef_raw < p["Ef_min"]
    selected = (s_hi * (p["Ef_max"] - Eq) + s_lo * (p["Ef_min"] - Eq)
                + (1 - s_hi - s_lo) * raw_minus_Eq)
    xdot = ca.vertcat(w, dw, (clipped - sat) / p["Td0_p"])       # (1)-(3)
    xdot_d = ca.vertcat(w, dw, (selected - sat) / p["Td0_p"])
    return x, q, xdot, {"Iq": Iq, "Ef_raw": Ef_raw, "Eq_p": E, "xdot_d": xdot_d}
