r"""Stand-alone checker of lumped certificates (LMI version ``wgh97-lumped-v1``, written by the
compositional certification, ``compositional.py``): the standard library only, like
``proofcheck.py``, whose certificate reading (``certparse.py``) it shares.

From the case file alone it rebuilds, in exact rational arithmetic, each machine's
A_cl,j = A_j − B_j K_j of (12)-(14), C_j = E_1 − E_2 K_j (17), μ_j (Remark 3.3) and the
interconnection bounds |γ_1jk|, |γ_2jk| (Remark 3.4, with the loss factor), and from them the
lumped inputs' weights T_f,j = Σ_{k≠j} |γ_1jk|, T_s,j = Σ_k |γ_2jk| and shares
π_jk = |γ_1jk| / T_f,j, ϖ_jk = |γ_2jk| / T_s,j.  With the certificate's P_j and
τ_j = (τ_u, τ_f, τ_s) it proves, for every machine j, P_j ≻ 0, τ_j > 0 and, by the Schur
complement of the block −diag(τ_j),

.. math::
    Q_j + α^2 \left(\frac{μ_j^2}{τ_u} + \frac{T_{f,j}^2}{τ_f} + \frac{T_{s,j}^2}{τ_s}\right)
    P_j e_3 e_3^T P_j \prec 0,

    Q_j = A_{cl,j}^T P_j + P_j A_{cl,j} + τ_u C_j^T C_j
          + \mathrm{diag}(2τ_f + s_{δ,j},\; τ_s ϖ_{jj} + s_{ω,j},\; 0),

s_δ,j = Σ_{i≠j} 2 τ_f,i π_ij and s_ω,j = Σ_{i≠j} τ_s,i ϖ_ij (what the other machines' inputs
put on δ_j² and ω_j²).  Then V = Σ_j x_jᵀ P_j x_j decreases along every trajectory of (16)
that the Assumption and (17)-(20) admit with every bound times α (``compositional.py``'s
docstring derives the lumped inputs by Cauchy–Schwarz).  The sums over n machines (s_δ, s_ω,
T_f, T_s and their squares) are bounded from above by rationals rounded outward to 64
significant bits, which only enlarges positive semidefinite terms of Q_j, so the check stays
a proof and costs O(n²) small-number operations instead of rationals with n-fold
denominators; every other number is exact.  The pivots of the 3 x 3 eliminations are exact.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

if __package__:
    from .certparse import (Malformed, Rejected, alpha_text, case_of, field, frac, gains_of,
                            is_positive_definite, load, matrix, number, rejecting)
else:                                  # loaded by path (proofs/check.py): its sibling, by name
    from certparse import (Malformed, Rejected, alpha_text, case_of, field, frac, gains_of,
                           is_positive_definite, load, matrix, number, rejecting)

VERSION = "wgh97-lumped-v1"
BITS = 64

__all__ = ["Rejected", "VERSION", "check", "round_up", "verdict_text", "verify"]


def round_up(q: Fraction, bits: int = BITS) -> Fraction:
    """The smallest multiple of 2^(e − bits) at or above q ≥ 0, 2^e ≈ q (outward rounding).

    Parameters
    ----------
    q : Fraction
        A non-negative rational.
    bits : int
        Significant bits kept.
    """
    if q <= 0:
        return Fraction(0) if q == 0 else -_round_down(-q, bits)
    shift = bits - (q.numerator.bit_length() - q.denominator.bit_length())
    if shift >= 0:
        return Fraction(-((-q.numerator << shift) // q.denominator), 1 << shift)
    return Fraction(-((-q.numerator) // (q.denominator << -shift)) << -shift)


def _round_down(q: Fraction, bits: int = BITS) -> Fraction:
    if q <= 0:
        return Fraction(0) if q == 0 else -round_up(-q, bits)
    shift = bits - (q.numerator.bit_length() - q.denominator.bit_length())
    if shift >= 0:
        return Fraction((q.numerator << shift) // q.denominator, 1 << shift)
    return Fraction((q.numerator // (q.denominator << -shift)) << -shift)


def _sum(values, rnd) -> Fraction:
    return rnd(sum(values, Fraction(0)))


def _machine_data(data: dict, K: list) -> list[dict]:
    """Per machine: A_cl, C^T C, μ, and the bounds |γ_1jk|, |γ_2jk| (Remarks 3.3-3.4), exact."""
    machines, n = data["machine"], len(data["machine"])
    w0 = frac(data["system"]["omega0"])
    d = data["design"]
    e, c = frac(d["Td0_uncertainty"]), frac(d["Ef_ceiling_factor"])
    names = [m["name"] for m in machines]
    Td0 = [frac(m["Td0_p"]) for m in machines]
    out = []
    for j, m in enumerate(machines):
        H, D = frac(m["H"]), frac(m["D"])
        A = [[0, 1, 0], [0, -D / (2 * H), -w0 / (2 * H)], [0, 0, -1 / Td0[j]]]     # (12)-(14)
        B = [0, 0, 1 / Td0[j]]
        Acl = [[Fraction(A[r][s]) - B[r] * K[j][s] for s in range(3)] for r in range(3)]
        Cm = [[Fraction(int(r == s)) + (K[j][s] if r == 2 else 0) for s in range(3)] for r in range(3)]
        CtC = [[sum(Cm[r][a] * Cm[r][b] for r in range(3)) for b in range(3)] for a in range(3)]
        Pe, rho = frac(d["machine"][names[j]]["Pe_max"]), frac(d["machine"][names[j]].get("loss_factor", 1))
        g1 = [Fraction(0) if k == j else rho * (c - 1) * Pe / ((1 - e) * Td0[k]) for k in range(n)]
        g2 = [rho * Pe] * n                                                         # Remark 3.4
        out.append({"Acl": Acl, "CtC": CtC, "mu": 1 / Td0[j] - 1 / ((1 + e) * Td0[j]),
                    "g1": g1, "g2": g2})
    return out


def _shares(g: list) -> tuple[list, Fraction]:
    """(upper bounds of g_k / Σ g, an upper bound of Σ g) with outward rounding."""
    hi = [round_up(v) for v in g]
    lo = [_round_down(v) for v in g]
    T_hi, T_lo = _sum(hi, round_up), _sum(lo, _round_down)
    if T_lo <= 0:
        return [Fraction(0)] * len(g), T_hi
    return [round_up(v / T_lo) for v in hi], T_hi


def _check_machine(j: int, md: dict, P, tau, s_d, s_w, w_jj, Tf2, Ts2, alpha) -> str:
    """'' when machine j's block holds, else what fails."""
    if any(P[r][s] != P[s][r] for r in range(3) for s in range(3)):
        return "P is not symmetric"
    if not is_positive_definite(P)[0]:
        return "P is not positive definite"
    weights = (md["mu"] ** 2, Tf2, Ts2)
    if any(t < 0 or (t == 0 and w != 0) for t, w in zip(tau, weights)):
        return "a multiplier is not positive"
    tu, tf, ts = tau
    A = md["Acl"]
    Q = [[sum(A[k][r] * P[k][s] + P[r][k] * A[k][s] for k in range(3)) + tu * md["CtC"][r][s]
          for s in range(3)] for r in range(3)]
    Q[0][0] += 2 * tf + s_d
    Q[1][1] += ts * w_jj + s_w
    gain = alpha ** 2 * sum(w / t for w, t in zip(weights, tau) if w != 0)
    p = [P[r][2] for r in range(3)]
    S = [[Q[r][s] + gain * p[r] * p[s] for s in range(3)] for r in range(3)]
    negS = [[-x for x in row] for row in S]
    return "" if is_positive_definite(negS)[0] else "its block of the LMI is not negative definite"


def verify(cert_path: str | Path, *, case_path: str | Path | None = None) -> dict:
    """Verify one lumped certificate (module docstring) and return what was proved, from the
    case file and the checked numbers only.

    Parameters
    ----------
    cert_path : str or Path
        The certificate.
    case_path : str or Path, optional
        The case file (default the one the certificate names).

    Returns
    -------
    dict
        ``case``, ``sha256``, ``case_file``, ``gains``, ``K``, ``alpha``, ``structure``
        (block-diagonal), ``size`` (machines).

    Raises
    ------
    Rejected
        Any check fails or the certificate is malformed (the message says which).
    """
    cert_path = Path(cert_path)
    return rejecting(cert_path, _verify, cert_path, case_path)


def _blocks(cert: dict, names: list) -> tuple[list, list]:
    blocks = field(cert, "blocks", list)
    if [b.get("machine") if isinstance(b, dict) else None for b in blocks] != names:
        raise Malformed("blocks: one block per machine of the case, in its order, expected")
    P = [matrix(field(b, "P", list, f"blocks[{j}]"), 3, 3, f"blocks[{j}].P") for j, b in enumerate(blocks)]
    tau = [matrix([field(b, "tau", list, f"blocks[{j}]")], 1, 3, f"blocks[{j}].tau")[0]
           for j, b in enumerate(blocks)]
    return P, tau


def _verify(cert_path: Path, case_path) -> dict:
    cert = load(cert_path, VERSION)
    data, sha, cp, names = case_of(cert_path, cert, case_path)
    n = len(names)
    K, gains = gains_of(cert_path, cert, data, names)
    alpha = number(field(cert, "alpha", (str, int)), "alpha")
    if not alpha > 0:
        raise Rejected(f"{cert_path}: alpha check failed: alpha must be > 0, got {alpha}")
    P, tau = _blocks(cert, names)
    md = _machine_data(data, K)
    pi, T_f = zip(*(_shares(m["g1"]) for m in md))
    varpi, T_s = zip(*(_shares(m["g2"]) for m in md))
    for j in range(n):
        s_d = _sum((2 * tau[i][1] * pi[i][j] for i in range(n) if i != j), round_up)
        s_w = _sum((tau[i][2] * varpi[i][j] for i in range(n) if i != j), round_up)
        why = _check_machine(j, md[j], P[j], tau[j], s_d, s_w, varpi[j][j],
                             round_up(T_f[j] ** 2), round_up(T_s[j] ** 2), alpha)
        if why:
            raise Rejected(f"{cert_path}: LMI check failed at machine {names[j]}: {why}: "
                           f"V = sum x_i'P_i x_i is not proved to decrease")
    name = data.get("system", {}).get("name", "?")
    return {"case": str(name), "sha256": sha, "case_file": str(cp), "gains": gains, "K": K,
            "alpha": alpha, "structure": "block-diagonal", "size": n}


def verdict_text(proved: dict) -> str:
    """The claim that :func:`verify` proved, in words.

    Parameters
    ----------
    proved : dict
        What :func:`verify` returned.
    """
    alpha = alpha_text(proved["alpha"])
    return (f"V = sum x_i'P_i x_i decreases for the model (16) of case {proved['case']} (case "
            f"file sha256 {proved['sha256'][:12]}), {proved['gains']}, every bound x {alpha} "
            f"(each machine's flux and speed channels lumped)")


def check(cert_path: str | Path, *, case_path: str | Path | None = None) -> str:
    """Verify one lumped certificate; a one-line verdict built from what was checked, or
    :class:`Rejected`.

    Parameters
    ----------
    cert_path : str or Path
        The certificate.
    case_path : str or Path, optional
        The case file (default the one the certificate names).
    """
    proved = verify(cert_path, case_path=case_path)
    return (f"{cert_path}: VALID: {verdict_text(proved)} (exact rational check of "
            f"{proved['size']} blocks of 6 x 6, coupling sums rounded outward)")
