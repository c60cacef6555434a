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

import math
from fractions import Fraction
from pathlib import Path

from flint import arb

from ..data.load import load_case  # the case parser only
from ..errors import SymdflError
from .cctplant import CctRejected, ball, energy, fault_rhs, plant_model
from .proofread import case_sha256, read_proof

FORMAT = "symdfl-cct-smib-v1"

__all__ = ["CctRejected", "FORMAT", "check_cct_proof", "check_cct_data", "verdict_text"]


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
        lo_a, hi_a = ball(a), ball(z)
        out.append(arb.union(lo_a, hi_a))
    return out


def _inside(inner: arb, outer: arb) -> bool:
    return bool(outer.contains(inner))


def _of(where: str) -> str:
    return f" ({where})" if where else ""


def _strip(terminal: dict, where: str):
    """(W_c, lo, hi) of a terminal region's claim, the strip within [-pi, pi] in order."""
    field = "terminal" + (f".{where}" if where else "")
    W_c = ball(_num(terminal.get("W_c"), f"{field}.W_c"))
    lo = ball(_num(terminal.get("phi_lo"), f"{field}.phi_lo"))
    hi = ball(_num(terminal.get("phi_hi"), f"{field}.phi_hi"))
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
    W_R = energy(mod, "reclosed")
    c_R, lo_R, hi_R = _strip(rec, "reclosed")
    _edges_hold(W_R, c_R, lo_R, hi_R, "reclosed")
    if not (lo_R <= lo and hi <= hi_R):
        raise CctRejected("terminal region: reclosed: its strip does not hold the open network's")
    W_o = energy(mod)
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
    W = energy(mod)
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
        F = fault_rhs(mod, Y)[0]
        if not all(_inside(x + H * v, y) for x, v, y in zip(X, F, Y)):
            raise CctRejected(f"step {k}: the a-priori enclosure fails (X + [0, h] f(Y) is not "
                              f"inside Y)")
        phi = Y[0] - mod["theta"]
        if not (W(phi, Y[1]) < W_c and phi > lo and phi < hi):
            raise CctRejected(f"step {k}: its enclosure Y is not inside the terminal region")
        cm = [arb(x.mid()) for x in X]
        fc, JX, rem = fault_rhs(mod, cm)[0], fault_rhs(mod, X)[1], fault_rhs(mod, Y)[2]
        ha = ball(h)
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
        The case file (default the one the proof names, next to it, else the built-in case of
        that name).

    Returns
    -------
    dict
        See :func:`check_cct_data`.
    """
    proof, case_path = read_proof(path, case_path)
    return check_cct_data(proof, case_path)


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
    sha = case_sha256(cp, case_d["sha256"])
    try:
        case = load_case(cp)
        mod = plant_model(case, proof["scenario"])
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
