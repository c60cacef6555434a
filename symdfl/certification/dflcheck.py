r"""Independent checker of DFL certified-CCT proofs, format ``symdfl-cct-dfl-v1`` (issue 15;
:func:`symdfl.analysis.certified.certified_cct` writes them).

It shares nothing with the producer but the case parser (:mod:`symdfl.data.load`): the plant
(exact stage networks, the operating point proved by Krawczyk's test, the closed loop with the
DFL law and the limiter) is :mod:`.dflplant`'s, the validated integration :mod:`.dfltube`'s,
the terminal region's proof :mod:`.dflregion`'s.  Against the parsed case it verifies:

1. the case file's sha256 and the arithmetic (``precision_bits``);
2. the terminal region {V ≤ c} of the final network (:mod:`.dflregion`);
3. that the operating point it computes lies in the proof's starting ball (x0 ± r0) and is an
   equilibrium of its pre-fault closed loop (f ∋ 0 there);
4. for every piece [d, d + w] of fault durations, segment by segment: from the previous
   checkpoint's set (the first: the starting ball) it encloses the segment itself — the fault
   stage cut into ``check_every`` seconds up to d, the arc of durations
   {φ_F(τ, x): 0 ≤ τ ≤ w}, the open line up to the reclosing, the final network — and
   proves the result inside the checkpoint's set; the last set lies in {V ≤ c};
5. that the pieces join into one range [d_0, U] with no gap, d_0 at most 1 µs; the certified
   CCT is ⌊U − d_0⌋ to 1 ms.

The verdict states what it verified — the case, the scenario, the gains, the durations — and
a claim in the file that differs is a rejection; a checkpoint that fails is named by its
piece and index.  The segment lengths and stage names are the checker's own (from the case
and ``check_every``), the file's are only compared with them.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
from flint import arb, arb_mat

from ..data.load import load_case  # the case parser only
from ..errors import SymdflError
from .cctplant import PREC_BITS, CctRejected
from .dflplant import parameters
from .dflregion import SmoothLoop, check_region
from .dfltube import Flow, arc, contained, integrate
from .proofread import case_sha256, read_proof

FORMAT = "symdfl-cct-dfl-v1"
#: The longest fault duration or width a piece may have (s): the simulator's limit.
MAX_SECONDS = 600.0
#: The shortest fault duration a proof may leave out (s): the pieces must start at or below it
#: (a fault needs a duration; the verdict states where the durations start).
D_START_MAX = Fraction(1, 10 ** 6)


def _num(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise CctRejected(f"malformed: {where}: a finite number expected, got {v!r}")
    return float(v)


def _pos(v, where: str) -> float:
    x = _num(v, where)
    if not x > 0:
        raise CctRejected(f"malformed: {where}: a positive number expected, got {v!r}")
    return x


def _vec(v, N: int, where: str) -> np.ndarray:
    if not (isinstance(v, list) and len(v) == N):
        raise CctRejected(f"malformed: {where}: a list of {N} numbers expected")
    return np.array([_num(x, f"{where}[{i}]") for i, x in enumerate(v)])


def _mat(v, N: int, where: str) -> np.ndarray:
    if not (isinstance(v, list) and len(v) == N):
        raise CctRejected(f"malformed: {where}: {N} rows of {N} numbers expected")
    return np.array([_vec(row, N, f"{where}[{i}]") for i, row in enumerate(v)])


def _set(cp, N: int, where: str) -> tuple:
    """(m, A, r) of a checkpoint: the parallelepiped m + A r, r the balls [mid, rad]."""
    if not isinstance(cp, dict):
        raise CctRejected(f"malformed: {where}: an object expected")
    m, A = _vec(cp.get("m"), N, f"{where}.m"), _mat(cp.get("A"), N, f"{where}.A")
    rr = cp.get("r")
    if not (isinstance(rr, list) and len(rr) == N):
        raise CctRejected(f"malformed: {where}.r: {N} balls [mid, rad] expected")
    r = []
    for i, b in enumerate(rr):
        if not (isinstance(b, list) and len(b) == 2):
            raise CctRejected(f"malformed: {where}.r[{i}]: a ball [mid, rad] expected")
        mid, rad = _num(b[0], f"{where}.r[{i}]"), _num(b[1], f"{where}.r[{i}]")
        if rad < 0:
            raise CctRejected(f"malformed: {where}.r[{i}]: a negative radius")
        r.append(arb(mid, rad))
    return m, A, r


def _segments(duration: Fraction, every: Fraction) -> list:
    out, t = [], Fraction(0)
    while t < duration:
        out.append(min(every, duration - t))
        t += out[-1]
    return out


def _plan_length(ctx: dict, d: Fraction, w: Fraction) -> int:
    """How many segments :func:`_plan` gives, without building them."""
    f, every = ctx["case"].scenario(ctx["scenario"]).fault, ctx["every"]
    n = math.ceil(d / every) + (w > 0)
    if f.t_reclose is not None:
        n += math.ceil((Fraction(f.t_reclose) - Fraction(f.t_open)) / every)
    return n


def _plan(case, scenario: str, d: Fraction, w: Fraction, every: Fraction) -> list:
    """The checker's own list of segments before the final stage: (stage, length)."""
    f = case.scenario(scenario).fault
    plan = [("fault", dt) for dt in _segments(d, every)]
    if w > 0:
        plan.append(("arc", w))
    if f.t_reclose is not None:
        plan += [("open", dt) for dt in _segments(Fraction(f.t_reclose) - Fraction(f.t_open), every)]
    return plan


def _piece(k: int, piece, ctx: dict) -> int:
    """Verify piece k (module docstring, step 4); return its steps."""
    where = f"pieces[{k}]"
    d, w = _dw(piece, where)
    cps = piece.get("checkpoints")
    if not isinstance(cps, list) or not cps:
        raise CctRejected(f"malformed: {where}.checkpoints: a non-empty list expected")
    if _plan_length(ctx, d, w) >= len(cps):            # before building the plan
        raise CctRejected(f"{where}: the checkpoints end before the final network")
    plan = _plan(ctx["case"], ctx["scenario"], d, w, ctx["every"])
    final = ctx["final"]
    plan += [(final, ctx["every"])] * (len(cps) - len(plan))
    N, steps, S = ctx["N"], 0, ctx["start"]
    for j, ((stage, dt), cp) in enumerate(zip(plan, cps)):
        at = f"{where}.checkpoints[{j}]"
        if not isinstance(cp, dict) or cp.get("stage") != stage or cp.get("dt") != f"{dt.numerator}/{dt.denominator}":
            got = (cp.get("stage"), cp.get("dt")) if isinstance(cp, dict) else cp
            raise CctRejected(f"{at}: expected the {stage} segment of {float(dt):.9g} s "
                              f"({dt.numerator}/{dt.denominator}, the checker's own plan), the "
                              f"file has {got!r}")
        target = _set(cp, N, at)
        if stage == "arc":
            got = arc(ctx["flows"]["fault"], S, dt)
            if got is None:
                raise CctRejected(f"{at}: no a-priori enclosure over the arc of durations")
        else:
            m, A, r, n = integrate(ctx["flows"][stage], *S, dt, ctx["h"], ctx["h_switch"], where=at)
            steps, got = steps + n, (m, A, r)
        if not contained(got, target):
            raise CctRejected(f"{at}: the enclosure of the {stage} segment is not inside the "
                              f"checkpoint's set")
        S = target
    if _V_over_c(S, ctx["region"]) >= 1:
        raise CctRejected(f"{where}: the last set is not inside the terminal region")
    return steps


def _V_over_c(S: tuple, region: dict) -> float:
    m, A, r = S
    Ar = arb_mat(A.tolist()) * arb_mat([[v] for v in r])
    dx = arb_mat([[arb(float(m[i])) - float(region["x_star"][i]) + Ar[i, 0]] for i in range(len(m))])
    V = (dx.transpose() * arb_mat(region["P"].tolist()) * dx)[0, 0]
    return float(V.upper()) / region["c"]


def _header(proof) -> dict:
    if not isinstance(proof, dict) or proof.get("format") != FORMAT:
        raise CctRejected(f"malformed: not a {FORMAT} proof")
    for key in ("case", "scenario", "controller", "K", "method", "operating_point", "terminal",
                "pieces", "claim"):
        if key not in proof:
            raise CctRejected(f"malformed: field {key!r} missing")
    if proof.get("precision_bits") != PREC_BITS:
        raise CctRejected(f"malformed: precision_bits: {PREC_BITS} expected (the checker's "
                          f"arithmetic), got {proof.get('precision_bits')!r}")
    if proof.get("Td0_uncertainty", 0) != 0:
        raise CctRejected("this checker covers the nominal plant (Td0_uncertainty 0)")
    for key, kind in (("case", dict), ("scenario", str), ("controller", str), ("K", list),
                      ("method", dict), ("operating_point", dict), ("terminal", dict),
                      ("pieces", list), ("claim", dict)):
        if not isinstance(proof[key], kind):
            raise CctRejected(f"malformed: field {key!r}: {kind.__name__} expected")
    if not isinstance(proof["case"].get("sha256"), str):
        raise CctRejected("malformed: case.sha256: a string expected")
    return proof["method"]


def _case(proof, case_path):
    cp = Path(case_path)
    sha = case_sha256(cp, proof["case"]["sha256"])
    try:
        case = load_case(cp)
        case.scenario(proof["scenario"])
    except SymdflError as exc:                  # the parser's own named errors
        raise CctRejected(f"case: {exc}") from None
    return case, sha


def _method(meth: dict) -> tuple:
    """(h, h_switch, check_every, r0), each within what the checker will run: steps in
    [1e-7, 0.01] s, h_switch <= h, checkpoints every [max(h, 1 ms), 1 s], r0 in (0, 1e-3]."""
    h, hs, ce, r0 = (_pos(meth.get(k), f"method.{k}") for k in ("h", "h_switch", "check_every", "r0"))
    for name, v, lo, hi in (("h", h, 1e-7, 0.01), ("h_switch", hs, 1e-7, h),
                            ("check_every", ce, max(h, 1e-3), 1.0), ("r0", r0, 0.0, 1e-3)):
        if not lo <= v <= hi:
            raise CctRejected(f"malformed: method.{name}: {v!r} outside [{lo:g}, {hi:g}]")
    return Fraction(h), Fraction(hs), Fraction(ce), r0


def _context(proof, case) -> dict:
    """Everything the pieces need, verified: the plant, the region, the starting ball."""
    n, N = case.n, 3 * case.n
    meth = proof["method"]
    if len(proof["K"]) != n:
        raise CctRejected(f"malformed: K: {n} rows of 3 gains expected")
    K = np.array([_vec(row, 3, f"K[{i}]") for i, row in enumerate(proof["K"])])
    try:
        par = parameters(case, proof["scenario"], K.tolist())
    except SymdflError as exc:
        raise CctRejected(f"case: {exc}") from None
    stages = [k for k in ("prefault", "fault", "open", "reclosed") if k in par]
    flows = {k: Flow(n, par[k]) for k in stages}
    t = proof["terminal"]
    final = stages[-1]
    if t.get("stage") != final:
        raise CctRejected(f"terminal: the region must be of the final network {final!r}, the "
                          f"file has {t.get('stage')!r}")
    region = {"x_star": _vec(t.get("x_star"), N, "terminal.x_star"),
              "P": _mat(t.get("P"), N, "terminal.P"), "c": _pos(t.get("c"), "terminal.c"),
              "q": _pos(t.get("q"), "terminal.q")}
    region |= check_region(SmoothLoop(n, par[final]), flows[final], region["x_star"],
                           region["P"], region["c"], region["q"])
    x0 = _vec(proof["operating_point"].get("x0"), N, "operating_point.x0")
    h, h_switch, every, r0 = _method(meth)
    op = par["op"]
    x_op = list(op["delta0"]) + [arb(0)] * n + list(op["Eq_p0"])
    if not all(arb(float(c), r0).contains(v) for c, v in zip(x0, x_op)):
        raise CctRejected(f"operating point: the checker's (power flow, Krawczyk) is not within "
                          f"{r0:g} of x0")
    if not all(v.contains(0) for v in flows["prefault"].f(x_op, flows["prefault"].q)[0]):
        raise CctRejected("operating point: not an equilibrium of the pre-fault closed loop")
    return {"case": case, "scenario": proof["scenario"], "N": N, "flows": flows,
            "final": final, "region": region, "h": h, "h_switch": h_switch,
            "every": every,
            "start": (x0, np.eye(N), [arb(0, r0)] * N), "K": K}


def _dw(piece, where: str) -> tuple:
    """(d, w) of a piece, exactly, within the simulator's limit of seconds."""
    if not isinstance(piece, dict):
        raise CctRejected(f"malformed: {where}: an object expected")
    d, w = _num(piece.get("d"), f"{where}.d"), _num(piece.get("w"), f"{where}.w")
    if not (0 < d <= MAX_SECONDS and 0 <= w <= MAX_SECONDS):
        raise CctRejected(f"malformed: {where}: d in (0, {MAX_SECONDS:g}] s and w in [0, "
                          f"{MAX_SECONDS:g}] s expected, got {d!r} and {w!r}")
    return Fraction(d), Fraction(w)


def _union(pieces: list) -> tuple:
    """[d_0, U] of the pieces' durations [d, d + w] (exact), or a rejection at a gap."""
    lo = hi = None
    for k, piece in enumerate(pieces):
        where = f"pieces[{k}]"
        d, w = _dw(piece, where)
        if lo is None:
            lo, hi = d, d + w
        elif not lo <= d <= hi:
            raise CctRejected(f"{where}: starts at {float(d):.9g} s, outside the {float(lo):.9g} "
                              f"to {float(hi):.9g} s the pieces before it cover (a gap)")
        else:
            hi = max(hi, d + w)
    return lo, hi


def check_dfl_data(proof, case_path: str | Path) -> dict:
    """Re-verify a DFL certified-CCT proof (parsed JSON) against its case file (module
    docstring).

    Parameters
    ----------
    proof : dict
        The proof.
    case_path : str or Path
        The case file.

    Returns
    -------
    dict
        ``scenario``, ``controller`` (``paper`` when K is the case's printed gains, else
        ``gains``), ``case``, ``sha256``, ``K`` (the gains verified),
        ``durations_s`` ([d_0, U], Fractions), ``reclose_after_s`` (the line recloses this long
        after the clearing, whatever the duration; None: it stays open), ``certified_cct_s``,
        ``pieces``, ``steps``, ``terminal`` {``c``, ``mu``}.
    """
    _header(proof)
    case, sha = _case(proof, case_path)
    ctx = _context(proof, case)
    pieces = proof["pieces"]
    if not pieces:
        raise CctRejected("pieces: none (nothing is proved)")
    lo, hi = _union(pieces)
    if not lo <= D_START_MAX:
        raise CctRejected(f"pieces[0]: starts at {float(lo):.9g} s; a certified CCT needs the "
                          f"durations from at most {float(D_START_MAX):g} s")
    steps = sum(_piece(k, piece, ctx) for k, piece in enumerate(pieces))
    cct = Fraction(math.floor((hi - lo) * 1000), 1000)
    claim = proof["claim"]
    c_cct = claim.get("certified_cct_s")
    if not (isinstance(c_cct, (int, float)) and not isinstance(c_cct, bool)
            and Fraction(c_cct) == Fraction(float(cct))):
        raise CctRejected(f"claim: certified_cct_s {c_cct!r} is not what the pieces prove "
                          f"({float(cct):.3f} s)")
    f = case.scenario(proof["scenario"]).fault
    reclose = None if f.t_reclose is None else float(Fraction(f.t_reclose) - Fraction(f.t_open))
    # the controller as verified: the case's printed gains, or the gains as the file gives them
    # (the checker cannot re-run a design; the file's label is not taken)
    printed = case.paper_gains is not None and np.array_equal(ctx["K"], np.array(case.paper_gains))
    return {"scenario": proof["scenario"], "controller": "paper" if printed else "gains",
            "case": case.name,
            "sha256": sha, "K": ctx["K"].tolist(), "durations_s": (lo, hi),
            "reclose_after_s": reclose,
            "certified_cct_s": float(cct), "pieces": len(pieces), "steps": steps,
            "terminal": {"c": ctx["region"]["c"], "mu": ctx["region"]["mu"]}}


def check_dfl_proof(path: str | Path, *, case_path: str | Path | None = None) -> dict:
    """Re-verify a DFL certified-CCT proof file; return what was verified (:func:`check_dfl_data`)
    or raise :class:`CctRejected`.

    Parameters
    ----------
    path : str or Path
        The proof (JSON).
    case_path : str or Path, optional
        The case file (default the one the proof names, next to it, else the built-in case of
        that name).
    """
    proof, case_path = read_proof(path, case_path)
    return check_dfl_data(proof, case_path)


def verdict_text(proved: dict) -> str:
    """The verified claim in words.

    Parameters
    ----------
    proved : dict
        What :func:`check_dfl_proof` returned.
    """
    lo, hi = proved["durations_s"]
    after = ("" if proved["reclose_after_s"] is None else
             f" (the line reclosed {proved['reclose_after_s']:.6g} s after the clearing)")
    K = "K = [" + "; ".join(", ".join(f"{v:g}" for v in row) for row in proved["K"]) + "]"
    if proved["controller"] == "paper":
        K += " (the case's printed gains)"
    return (f"the plant of case {proved['case']} (sha256 {proved['sha256'][:12]}; flux-decay "
            f"machines with saturation, the DFL law with {K}, the limiter; nominal) "
            f"survives scenario {proved['scenario']!r} for every fault duration in "
            f"[{float(lo):.6g}, {float(hi):.6g}] s{after}: certified CCT "
            f"{proved['certified_cct_s']:.3f} s "
            f"({proved['pieces']} pieces, {proved['steps']} steps re-verified in ball arithmetic; "
            f"terminal region c = {proved['terminal']['c']:.3g}, decay {proved['terminal']['mu']:.3g})")
