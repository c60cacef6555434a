r"""Independent checker of certified-clearing-time proofs of format ``symdfl-cct-smib-v1`` (one
classical machine against an infinite bus, :mod:`.smib` writes them).

It shares nothing with the producer but the case parser (:mod:`symdfl.data.load`): from the
parsed case it rebuilds, with its own code,

* the bus admittance matrix, the internal node behind x'_d, and the Kron reduction of each stage
  to (internal node, infinite bus), in exact complex rational arithmetic (the case's numbers are
  binary64, so exact dyadic rationals); the fault stage as the case format defines it (a fault at
  an end grounds that bus; inside a line, the two segments become shunts);
* the operating point in closed form in python-flint's ball arithmetic: the terminal angle from
  P_m = V_t² G_tt + V_t V (G_ti cos θ + B_ti sin θ) on the principal branch, the current, then
  E' = V_t + j x'_d I_t;
* the fault-on right-hand side, its Jacobian and J f, typed here from (1)-(2), (6), (8)-(9):
  δ' = ω, ω' = (ω0/2H)(P_m − a − b cos φ − c sin φ) − (D/2H) ω, φ = δ − θ∞;
* the energy W(φ, ω) = ½ M ω² − (P_m − a)φ + b sin φ − c cos φ of the post-fault stage.

Then it verifies, in ball arithmetic: the terminal region's claim (−π ≤ φ_lo < φ_hi ≤ π and
W(φ_lo, 0), W(φ_hi, 0) ≥ W_c, so Ω = {W < W_c, φ_lo < φ < φ_hi} is invariant: Ẇ = −(D/ω0)ω² ≤ 0);
that the first box holds the operating point; and for every step k that
X_k + [0, h_k] f(Y_k) ⊆ Y_k (Picard–Lindelöf: every trajectory from X_k stays in Y_k), Y_k ⊆ Ω,
and X_{k+1} ⊇ c + h f(c) + (I + h J(X_k))(X_k − c) + (h²/2)(J f)(Y_k).  The verdict states the
durations it verified (the sum of the steps), never a number from the file; a claim in the file
that differs from it is a rejection.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

from flint import acb, arb, ctx, fmpq

from ..data.load import load_case          # the case parser: all the checker shares
from ..errors import SymdflError

FORMAT = "symdfl-cct-smib-v1"
#: Working precision (bits); raised once at import, never lowered (python-flint's is global).
PREC_BITS = 80
ctx.prec = max(ctx.prec, PREC_BITS)


class CctRejected(Exception):
    """A proof check failed (the message says which part)."""


# --- exact complex rationals: (re, im) pairs of Fractions -----------------------------------
def _q(q) -> arb:
    """The ball of an exact rational (a Fraction or a binary64 number)."""
    q = Fraction(q)
    return arb(fmpq(q.numerator, q.denominator))


def _c(x: complex | float) -> tuple:
    x = complex(x)
    return Fraction(x.real), Fraction(x.imag)


def _add(p, q):
    return p[0] + q[0], p[1] + q[1]


def _mul(p, q):
    return p[0] * q[0] - p[1] * q[1], p[0] * q[1] + p[1] * q[0]


def _inv(p):
    d = p[0] * p[0] + p[1] * p[1]
    if d == 0:
        raise CctRejected("case: a zero impedance (r = x = 0) in the network")
    return p[0] / d, -p[1] / d


def _neg(p):
    return -p[0], -p[1]


def _kron(Y: dict, nodes: list, keep: list) -> dict:
    """Eliminate every node not in ``keep`` from the admittance dict {(i, j): y}."""
    Y = dict(Y)
    nodes = list(nodes)
    for k in [v for v in nodes if v not in keep]:
        ykk = Y.get((k, k), (Fraction(0), Fraction(0)))
        if ykk == (0, 0):
            raise CctRejected(f"case: bus {k!r} is isolated in a stage (its admittance is 0)")
        nodes.remove(k)
        ik = _inv(ykk)
        for i in nodes:
            yik = Y.get((i, k))
            if yik is None:
                continue
            for j in nodes:
                ykj = Y.get((k, j))
                if ykj is not None:
                    Y[(i, j)] = _add(Y.get((i, j), (Fraction(0), Fraction(0))),
                                     _neg(_mul(_mul(yik, ik), ykj)))
        Y = {key: v for key, v in Y.items() if k not in key}
    return Y


def _ybus(case, lines, shunts: dict, grounded: set) -> dict:
    Y: dict = {}

    def put(i, j, y):
        if i in grounded or j in grounded:
            return
        Y[(i, j)] = _add(Y.get((i, j), (Fraction(0), Fraction(0))), y)

    for ln in lines:
        if ln.shift != 0.0:
            raise CctRejected(f"case: line {ln.name!r} has a phase shift (not covered by this "
                              f"checker)")
        y, ysh, t = _inv(_c(complex(ln.r, ln.x))), (Fraction(0), Fraction(ln.b) / 2), Fraction(ln.tap)
        put(ln.from_bus, ln.from_bus, ((y[0] + ysh[0]) / t / t, (y[1] + ysh[1]) / t / t))
        put(ln.to_bus, ln.to_bus, _add(y, ysh))
        put(ln.from_bus, ln.to_bus, (-y[0] / t, -y[1] / t))
        put(ln.to_bus, ln.from_bus, (-y[0] / t, -y[1] / t))
    for b in case.buses:
        put(b.id, b.id, (Fraction(b.gs), Fraction(b.bs)))
    for bus, y in shunts.items():
        put(bus, bus, y)
    return Y


def _lines(case, scenario, op):
    over = dict(op.line_x) | dict(scenario.line_x)
    return [ln if ln.name not in over else _with_x(ln, over[ln.name])
            for ln in case.lines if ln.name not in set(scenario.lines_out)]


def _with_x(ln, x):
    return replace(ln, x=x)


def _stage(case, lines, shunts, grounded, m, ib) -> tuple:
    """(y11, y12) of the stage reduced to (internal node, infinite bus)."""
    Y = _ybus(case, lines, shunts, grounded)
    node = ("internal", m.name)
    ym = _inv(_c(complex(0.0, m.xd_p)))
    for key, y in (((node, node), ym), ((m.bus, m.bus), ym), ((node, m.bus), _neg(ym)),
                   ((m.bus, node), _neg(ym))):
        if m.bus not in grounded or key == (node, node):
            Y[key] = _add(Y.get(key, (Fraction(0), Fraction(0))), y)
    nodes = sorted({k for key in Y for k in key}, key=str)
    R = _kron(Y, nodes, [node, ib.bus])
    zero = (Fraction(0), Fraction(0))
    return R.get((node, node), zero), R.get((node, ib.bus), zero)


def _case_model(case, scenario_name: str) -> dict:
    """The plant's numbers, rebuilt from the parsed case (module docstring)."""
    if case.n != 1 or not case.classical_names:
        raise CctRejected("case: this checker covers one classical machine against an infinite bus")
    sc = case.scenario(scenario_name)
    f = sc.fault
    loaded = [b.id for b in case.buses if b.load_p or b.load_q]
    if loaded:
        raise CctRejected(f"case: loads at {', '.join(loaded)} (not covered by this checker: the "
                          f"load admittances need a power flow)")
    m, ib = case.machines[0], case.infinite_bus
    op = case.operating_point(sc.operating_point)
    lines = _lines(case, sc, op)
    faulted = next(ln for ln in lines if ln.name == f.line)
    others = [ln for ln in lines if ln.name != f.line]
    sh, grounded = {}, set()
    if f.location in (0.0, 1.0) and (faulted.from_bus, faulted.to_bus)[int(f.location)] == ib.bus:
        raise CctRejected(f"scenario {sc.name!r}: a fault at the infinite bus is not defined")
    if f.location == 0.0:
        grounded.add(faulted.from_bus)
    elif f.location == 1.0:
        grounded.add(faulted.to_bus)
    else:
        lam, z = Fraction(f.location), _c(complex(faulted.r, faulted.x))
        for bus, part in ((faulted.from_bus, lam), (faulted.to_bus, 1 - lam)):
            y = _add(_inv((z[0] * part, z[1] * part)), (Fraction(0), Fraction(faulted.b) * part / 2))
            sh[bus] = _add(sh.get(bus, (Fraction(0), Fraction(0))), y)
    stages = {"fault": _stage(case, lines if grounded else others, sh, grounded, m, ib),
              "post": _stage(case, others, {}, set(), m, ib)}
    if f.t_reclose is not None:                 # the intact network again after the reclosing
        stages["reclosed"] = _stage(case, lines, {}, set(), m, ib)
    # the operating point: the pre-fault network reduced to (terminal, infinite bus)
    Y = _ybus(case, lines, {}, set())
    R = _kron(Y, sorted({k for key in Y for k in key}, key=str), [m.bus, ib.bus])
    zero = (Fraction(0), Fraction(0))
    ytt, yti = R.get((m.bus, m.bus), zero), R.get((m.bus, ib.bus), zero)
    Pm, Vt, V = _q(op.Pm[0]), _q(op.Vt[0]), _q(ib.V)
    th_inf = _q(ib.angle)
    G, B = _q(yti[0]), _q(yti[1])
    Yabs = (G * G + B * B).sqrt()
    s = (Pm - Vt * Vt * _q(ytt[0])) / (Vt * V * Yabs)
    if not abs(s) < 1:
        raise CctRejected("case: no power-flow solution for the operating point (checker)")
    theta_t = th_inf + s.asin() - arb.atan2(G, B)
    Vtc = acb(Vt * theta_t.cos(), Vt * theta_t.sin())
    Vic = acb(V * th_inf.cos(), V * th_inf.sin())
    It = acb(_q(ytt[0]), _q(ytt[1])) * Vtc + acb(G, B) * Vic
    Ep = Vtc + acb(0, _q(m.xd_p)) * It
    E = abs(Ep)
    coeff = {}
    for name, (y11, y12) in stages.items():
        coeff[name] = (E * E * _q(y11[0]), E * V * _q(y12[0]), E * V * _q(y12[1]))
    return {"Pm": Pm, "H": _q(m.H), "D": _q(m.D),
            "omega0": _q(case.omega0), "theta": th_inf, "delta0": Ep.arg(), "E": E,
            "coeff": coeff}


def _rhs(mod: dict, X: list) -> tuple[list, list, list]:
    """(f, J, J f) of the fault-on stage over the balls X = [delta, omega]."""
    a, b, c = mod["coeff"]["fault"]
    k = mod["omega0"] / (2 * mod["H"])
    dmp = mod["D"] / (2 * mod["H"])
    phi = X[0] - mod["theta"]
    Pe = a + b * phi.cos() + c * phi.sin()
    dPe = -b * phi.sin() + c * phi.cos()
    f = [X[1], k * (mod["Pm"] - Pe) - dmp * X[1]]
    J = [[arb(0), arb(1)], [-k * dPe, -dmp]]
    return f, J, [J[0][0] * f[0] + J[0][1] * f[1], J[1][0] * f[0] + J[1][1] * f[1]]


def _energy(mod: dict, stage: str = "post"):
    a, b, c = mod["coeff"][stage]
    M = 2 * mod["H"] / mod["omega0"]
    Pa = mod["Pm"] - a

    def W(phi, omega):
        return M * omega * omega / 2 - Pa * phi + b * phi.sin() - c * phi.cos()
    return W


def _num(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CctRejected(f"malformed: {where}: a finite number expected, got {v!r}")
    return float(v)


def _box(lo, hi, where: str) -> list:
    if not (isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) == 2):
        raise CctRejected(f"malformed: {where}: two lists of 2 numbers expected")
    out = []
    for i, (a, z) in enumerate(zip(lo, hi)):
        a, z = _num(a, f"{where}[{i}]"), _num(z, f"{where}[{i}]")
        if not a <= z:
            raise CctRejected(f"malformed: {where}[{i}]: lower bound {a!r} above upper {z!r}")
        lo_a, hi_a = _q(a), _q(z)
        out.append(arb.union(lo_a, hi_a))
    return out


def _inside(inner: arb, outer: arb) -> bool:
    return bool(outer.contains(inner))


def _of(where: str) -> str:
    return f" ({where})" if where else ""


def _strip(terminal: dict, where: str):
    """(W_c, lo, hi) of a terminal region's claim, the strip within [-pi, pi] in order."""
    field = "terminal" + (f".{where}" if where else "")
    W_c = _q(_num(terminal.get("W_c"), f"{field}.W_c"))
    lo = _q(_num(terminal.get("phi_lo"), f"{field}.phi_lo"))
    hi = _q(_num(terminal.get("phi_hi"), f"{field}.phi_hi"))
    pi = arb.pi()
    if not (lo >= -pi and hi <= pi and lo < hi):
        raise CctRejected(f"terminal region{_of(where)}: the strip's edges are not within "
                          f"[-pi, pi] in order")
    return W_c, lo, hi


def _edges_hold(W, W_c, lo, hi, where: str) -> None:
    for name, e in (("phi_lo", lo), ("phi_hi", hi)):
        if not W(e, arb(0)) >= W_c:
            raise CctRejected(f"terminal region{_of(where)}: W({name}, 0) >= W_c is not proved "
                              f"(the region would not be invariant)")


def _check_reclosing(mod: dict, terminal: dict, W_c, lo, hi) -> None:
    """{W_post < W_c} between lo and hi lies inside the reclosed network's region: its strip
    holds [lo, hi] and U_R - U_post + W_c < W_c,R on [lo, hi] (bounded on sub-intervals, halved
    where the bound is not yet good enough)."""
    rec = terminal.get("reclosed")
    if "reclosed" not in mod["coeff"]:
        if rec is not None:
            raise CctRejected("terminal region: a reclosed region for a line that stays open")
        return
    if not isinstance(rec, dict):
        raise CctRejected("terminal region: reclosed: the line recloses and the proof has no "
                          "region of the reclosed network")
    W_R = _energy(mod, "reclosed")
    c_R, lo_R, hi_R = _strip(rec, "reclosed")
    _edges_hold(W_R, c_R, lo_R, hi_R, "reclosed")
    if not (lo_R <= lo and hi <= hi_R):
        raise CctRejected("terminal region: reclosed: its strip does not hold the open network's")
    W_o = _energy(mod)
    todo, pieces = [(lo, hi)], 0
    while todo:
        a, z = todo.pop()
        phi = arb.union(a, z)
        if W_R(phi, arb(0)) - W_o(phi, arb(0)) + W_c < c_R:
            continue
        pieces += 1
        if pieces > 100_000 or not z - a > arb(1e-12):
            raise CctRejected("terminal region: reclosed: the open network's region is not proved "
                              "inside the reclosed network's")
        m = (a + z) / 2
        todo += [(a, m), (m, z)]


def _check_steps(mod: dict, steps, terminal: dict) -> Fraction:
    W = _energy(mod)
    W_c, lo, hi = _strip(terminal, "")
    _edges_hold(W, W_c, lo, hi, "")
    _check_reclosing(mod, terminal, W_c, lo, hi)
    if not isinstance(steps, list) or not steps:
        raise CctRejected("malformed: steps: a non-empty list expected")
    T = Fraction(0)
    prev = None
    for k, s in enumerate(steps):
        if not (isinstance(s, list) and len(s) == 6):
            raise CctRejected(f"malformed: step {k}: [t, h, X_lo, X_hi, Y_lo, Y_hi] expected")
        t, h = _num(s[0], f"step {k}.t"), _num(s[1], f"step {k}.h")
        if not h > 0:
            raise CctRejected(f"step {k}: h = {h!r} is not positive")
        if abs(Fraction(t) - T) > Fraction(1, 10 ** 9):
            raise CctRejected(f"step {k}: t = {t!r} is not the sum of the steps before it")
        X, Y = _box(s[2], s[3], f"step {k}.X"), _box(s[4], s[5], f"step {k}.Y")
        if prev is not None and not all(_inside(p, x) for p, x in zip(prev, X)):
            raise CctRejected(f"step {k - 1}: its image is not inside the box of step {k}")
        if k == 0 and not (_inside(mod["delta0"], X[0]) and X[1].contains(0)):
            raise CctRejected("step 0: the first box does not hold the operating point")
        H = arb(h / 2, h / 2)                  # [0, h], exact for a binary64 h
        F = _rhs(mod, Y)[0]
        if not all(_inside(x + H * v, y) for x, v, y in zip(X, F, Y)):
            raise CctRejected(f"step {k}: the a-priori enclosure fails (X + [0, h] f(Y) is not "
                              f"inside Y)")
        phi = Y[0] - mod["theta"]
        if not (W(phi, Y[1]) < W_c and phi > lo and phi < hi):
            raise CctRejected(f"step {k}: its enclosure Y is not inside the terminal region")
        cm = [arb(x.mid()) for x in X]
        fc, JX, rem = _rhs(mod, cm)[0], _rhs(mod, X)[1], _rhs(mod, Y)[2]
        ha = _q(h)
        prev = [cm[i] + ha * fc[i] + sum(((1 if i == j else 0) + ha * JX[i][j]) * (X[j] - cm[j])
                                         for j in range(2)) + ha * ha / 2 * rem[i]
                for i in range(2)]
        T += Fraction(h)
    return T


def check_cct_proof(path: str | Path, *, case_path: str | Path | None = None) -> dict:
    """Re-verify a certified-CCT proof file; return what was verified, or raise
    :class:`CctRejected`.

    Parameters
    ----------
    path : str or Path
        The proof (JSON).
    case_path : str or Path, optional
        The case file (default the one the proof names, next to it).

    Returns
    -------
    dict
        See :func:`check_cct_data`.
    """
    path = Path(path)
    try:
        proof = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CctRejected(f"malformed: {path}: not readable as JSON ({exc})") from None
    name = proof.get("case", {}).get("file") if isinstance(proof, dict) and isinstance(
        proof.get("case"), dict) else None
    if not (isinstance(name, str) and name and Path(name).name == name):
        raise CctRejected(f"malformed: {path}: case.file: a file name next to the proof expected")
    return check_cct_data(proof, case_path or path.parent / proof["case"]["file"])


def check_cct_data(proof, case_path: str | Path) -> dict:
    """Re-verify a certified-CCT proof (parsed JSON) against its case file.

    Parameters
    ----------
    proof : dict
        The proof.
    case_path : str or Path
        The case file.

    Returns
    -------
    dict
        ``scenario``, ``controller``, ``case``, ``sha256``, ``durations_s`` (the verified T as a
        Fraction), ``certified_cct_s`` (T rounded down to 1 ms), ``steps``.
    """
    if not isinstance(proof, dict) or proof.get("format") != FORMAT:
        raise CctRejected(f"malformed: not a {FORMAT} proof")
    for key in ("case", "scenario", "claim", "terminal", "steps"):
        if key not in proof:
            raise CctRejected(f"malformed: field {key!r} missing")
    case_d, claim = proof["case"], proof["claim"]
    if not (isinstance(case_d, dict) and isinstance(case_d.get("sha256"), str)
            and isinstance(claim, dict) and isinstance(proof["terminal"], dict)
            and isinstance(proof["scenario"], str)):
        raise CctRejected("malformed: case {file, sha256}, scenario, claim, terminal expected")
    plant = proof.get("plant", {})
    if proof.get("controller") != "none" or not isinstance(plant, dict) or plant.get("Td0_uncertainty", 0) != 0:
        raise CctRejected("this checker covers the controller 'none' and the nominal plant")
    cp = Path(case_path)
    try:
        raw = cp.read_bytes()
    except OSError as exc:
        raise CctRejected(f"case: {cp}: not readable ({exc.strerror})") from None
    sha = hashlib.sha256(raw).hexdigest()
    if sha != case_d["sha256"]:
        raise CctRejected(f"case: {cp}: sha256 {sha[:12]}... differs from the proof's "
                          f"{case_d['sha256'][:12]}... (the case file was changed)")
    try:
        case = load_case(cp)
        mod = _case_model(case, proof["scenario"])
    except SymdflError as exc:                  # the parser's own named errors
        raise CctRejected(f"case: {exc}") from None
    T = _check_steps(mod, proof["steps"], proof["terminal"])
    cct = Fraction(math.floor(T * 1000), 1000)
    claimed = claim.get("certified_cct_s")
    if not (isinstance(claimed, (int, float)) and not isinstance(claimed, bool)
            and abs(Fraction(claimed) - cct) < Fraction(1, 10 ** 6)):
        raise CctRejected(f"claim: certified_cct_s {claimed!r} is not what the steps prove "
                          f"({float(cct):.3f} s)")
    return {"scenario": proof["scenario"], "controller": "none", "case": case.name,
            "sha256": sha, "durations_s": T, "certified_cct_s": float(cct),
            "steps": len(proof["steps"])}


def verdict_text(proved: dict) -> str:
    """The verified claim in words.

    Parameters
    ----------
    proved : dict
        What :func:`check_cct_proof` returned.
    """
    return (f"the plant of case {proved['case']} (sha256 {proved['sha256'][:12]}; one classical "
            f"machine, controller {proved['controller']}, nominal) survives scenario "
            f"{proved['scenario']!r} for every fault duration in [0, {float(proved['durations_s']):.6f}] s: "
            f"certified CCT {proved['certified_cct_s']:.3f} s ({proved['steps']} steps re-verified "
            f"in ball arithmetic)")
