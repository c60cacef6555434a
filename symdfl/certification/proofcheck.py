"""Stand-alone checker of symdfl certificates: the standard library only (no numpy, casadi,
cvxpy, nor any other symdfl module), so that the verdict depends on nothing that produced it.

It rebuilds the LMI of definition version ``wgh97-sproc-v1`` (``symdfl/certification/lmi.py``) from the
case file alone, in exact rational arithmetic:

* A_i, B_i of the compensated model (12)-(14) from H, D, T'd0 and omega0;
* the bounds of Remarks 3.3-3.4 from the case's [design] section;
* every channel's L vector and the Assumption's weights N_c;

then, with the certificate's P, multipliers tau and gains K (all rationals), it proves
P > 0 and M < 0 by exact Gaussian elimination on each connected component of their nonzero
pattern (every pivot of -M and of P strictly positive).  Usage: ``python proofs/check.py
proofs/*.json`` (or ``symdfl check-proof FILE``); exit 0 when every certificate is valid.
"""

from __future__ import annotations

import sys
from fractions import Fraction
from pathlib import Path

if __package__:
    from .certparse import (Malformed, Rejected, alpha_text, case_of, field, frac, gains_of,
                            is_positive_definite, load, matrix, number, payload_digest,
                            rejecting)
else:                                  # loaded by path (proofs/check.py): its sibling, by name
    from certparse import (Malformed, Rejected, alpha_text, case_of, field, frac, gains_of, load,
                           is_positive_definite, matrix, number, payload_digest, rejecting)

VERSION = "wgh97-sproc-v1"
__all__ = ["Malformed", "Rejected", "VERSION", "check", "frac", "is_positive_definite", "lmi",
           "main", "payload_digest", "rebuild", "verdict_text", "verify"]


def _zeros(r, c):
    return [[Fraction(0)] * c for _ in range(r)]


def rebuild(case_data: dict, K: list[list[Fraction]], alpha: Fraction):
    """(A_cl, G, [N_c as {(r, s): value}], channel labels), exact, from the case file's data.

    Parameters
    ----------
    case_data : dict
        The parsed case file.
    K : list of list of Fraction
        The gains.
    alpha : Fraction
        The bound factor.
    """
    machines = case_data["machine"]
    names = [m["name"] for m in machines]
    n = len(machines)
    w0 = frac(case_data["system"]["omega0"])
    d = case_data["design"]
    e, c = frac(d["Td0_uncertainty"]), frac(d["Ef_ceiling_factor"])
    Pe_max = [frac(d["machine"][nm]["Pe_max"]) for nm in names]
    rho = [frac(d["machine"][nm].get("loss_factor", 1)) for nm in names]      # lossy networks
    Td0 = [frac(m["Td0_p"]) for m in machines]
    N3 = 3 * n
    Acl = _zeros(N3, N3)
    for i, m in enumerate(machines):
        H, D = frac(m["H"]), frac(m["D"])
        A = [[0, 1, 0], [0, -D / (2 * H), -w0 / (2 * H)], [0, 0, -1 / Td0[i]]]   # (12)-(14)
        B = [0, 0, 1 / Td0[i]]
        for r in range(3):
            for s in range(3):
                Acl[3 * i + r][3 * i + s] = Fraction(A[r][s]) - B[r] * K[i][s]
    chans = []
    for i in range(n):
        mu = 1 / Td0[i] - 1 / ((1 + e) * Td0[i])                     # Remark 3.3
        chans.append(("unc", i, None, mu))
        for j in range(n):
            if j != i:
                chans.append(("flux", i, j, rho[i] * (c - 1) * Pe_max[i] / ((1 - e) * Td0[j])))  # 3.4
            chans.append(("speed", i, j, rho[i] * Pe_max[i]))        # Remark 3.4
    G = _zeros(N3, len(chans))
    Ns = []                                   # each N_c as its nonzero entries {(r, s): value}
    for col, (kind, i, j, bound) in enumerate(chans):
        G[3 * i + 2][col] = alpha * bound
        if kind == "unc":
            Cm = [[Fraction(int(r == s)) + (K[i][s] if r == 2 else 0) for s in range(3)] for r in range(3)]
            N = {(3 * i + a, 3 * i + b): sum(Cm[r][a] * Cm[r][b] for r in range(3))
                 for a in range(3) for b in range(3)}
        elif kind == "flux":
            N = {(3 * i, 3 * i): Fraction(2)}
            N[(3 * j, 3 * j)] = N.get((3 * j, 3 * j), 0) + 2
        else:
            N = {(3 * j + 1, 3 * j + 1): Fraction(1)}
        Ns.append({rs: v for rs, v in N.items() if v})
    labels = [f"{k} {names[i]}" if j is None else f"{k} {names[i]}<-{names[j]}" for k, i, j, _ in chans]
    return Acl, G, Ns, labels


def lmi(Acl, G, Ns, P, tau):
    """The exact M of the LMI (alpha already in G).

    Parameters
    ----------
    Acl, G, Ns
        The blocks of :func:`rebuild`.
    P : list of list of Fraction
        The Lyapunov matrix.
    tau : list of Fraction
        The multipliers.
    """
    N3, m = len(Acl), len(Ns)
    M = _zeros(N3 + m, N3 + m)
    Aset = [[k for k in range(N3) if Acl[k][r]] for r in range(N3)]    # nonzero rows per column
    for r in range(N3):
        for s in range(N3):
            M[r][s] = (sum(Acl[k][r] * P[k][s] for k in Aset[r])
                       + sum(P[r][k] * Acl[k][s] for k in Aset[s]))
    for c in range(m):
        for (r, s), v in Ns[c].items():
            M[r][s] += tau[c] * v
        ks = [k for k in range(N3) if G[k][c]]
        for r in range(N3):
            M[r][N3 + c] = M[N3 + c][r] = sum(P[r][k] * G[k][c] for k in ks)
        M[N3 + c][N3 + c] = -tau[c]
    return M


def verify(cert_path: str | Path, *, case_path: str | Path | None = None) -> dict:
    """Verify one certificate and return what was proved, all of it from the case file and the
    checked numbers (nothing is copied from the certificate's text).

    Parameters
    ----------
    cert_path : str or Path
        The certificate.
    case_path : str or Path, optional
        The case file (default the one the certificate names).

    Returns
    -------
    dict
        ``case`` (the name in the case file), ``sha256`` (of its bytes), ``gains`` (a
        description of the checked K), ``K``, ``alpha``, ``structure`` (of the checked P) and
        ``size`` (of the LMI).

    Raises
    ------
    Rejected
        Any check fails or the certificate is malformed (the message says which).
    """
    cert_path = Path(cert_path)
    return rejecting(cert_path, _verify, cert_path, case_path)


def _verify(cert_path: Path, case_path) -> dict:
    cert = load(cert_path, VERSION)
    data, sha, cp, names = case_of(cert_path, cert, case_path)
    N3 = 3 * len(names)
    K, gains = gains_of(cert_path, cert, data, names)
    alpha = number(field(cert, "alpha", (str, int)), "alpha")
    if not alpha > 0:
        raise Rejected(f"{cert_path}: alpha check failed: alpha must be > 0, got {alpha}")
    Acl, G, Ns, labels = rebuild(data, K, alpha)
    mult = field(cert, "multipliers", list)
    if [c.get("channel") if isinstance(c, dict) else None for c in mult] != labels:
        raise Rejected(f"{cert_path}: channel check failed: the multipliers do not list exactly "
                       f"the channels of {VERSION}")
    tau = [number(c.get("tau"), f"multipliers[{k}].tau") for k, c in enumerate(mult)]
    if any(t < 0 for t in tau):
        raise Rejected(f"{cert_path}: multiplier check failed: a multiplier is negative")
    P = matrix(field(cert, "P", list), N3, N3, "P")
    if any(P[r][s] != P[s][r] for r in range(N3) for s in range(N3)):
        raise Rejected(f"{cert_path}: P check failed: P is not symmetric")
    block = all(P[r][s] == 0 for r in range(N3) for s in range(N3) if r // 3 != s // 3)
    if cert.get("structure") == "block-diagonal" and not block:
        raise Rejected(f"{cert_path}: P check failed: P is not block diagonal although the "
                       f"certificate says so")
    ok, k = is_positive_definite(P)
    if not ok:
        raise Rejected(f"{cert_path}: P check failed: P is not positive definite (pivot {k})")
    negM = [[-x for x in row] for row in lmi(Acl, G, Ns, P, tau)]
    ok, k = is_positive_definite(negM)
    if not ok:
        what = "state" if k < N3 else f"channel '{labels[k - N3]}'"
        raise Rejected(f"{cert_path}: LMI check failed: M is not negative definite (pivot {k}, "
                       f"{what} row): V = x'Px is not proved to decrease")
    name = data.get("system", {}).get("name", "?")
    return {"case": str(name), "sha256": sha, "case_file": str(cp), "gains": gains, "K": K,
            "alpha": alpha, "structure": "block-diagonal" if block else "full",
            "size": N3 + len(tau)}


def verdict_text(proved: dict) -> str:
    """The claim that :func:`verify` proved, in words.

    Parameters
    ----------
    proved : dict
        What :func:`verify` returned.
    """
    alpha = alpha_text(proved["alpha"])
    return (f"V = x'Px ({proved['structure']} P) decreases for the model (16) of case "
            f"{proved['case']} (case file sha256 {proved['sha256'][:12]}), {proved['gains']}, "
            f"every bound x {alpha}")


def check(cert_path: str | Path, *, case_path: str | Path | None = None) -> str:
    """Verify one certificate; return a one-line verdict or raise Rejected.  The verdict is
    built from what was checked (:func:`verify`), never from the certificate's own text.

    Parameters
    ----------
    cert_path : str or Path
        The certificate.
    case_path : str or Path, optional
        The case file (default the one the certificate names).
    """
    proved = verify(cert_path, case_path=case_path)
    return (f"{cert_path}: VALID: {verdict_text(proved)} (exact rational check, "
            f"{proved['size']} x {proved['size']} LMI)")


def main(argv: list[str] | None = None) -> int:
    """Check each certificate named; print one verdict line each; exit 0 if all are valid.

    Parameters
    ----------
    argv : list of str, optional
        The certificate files (default ``sys.argv[1:]``).
    """
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print("usage: check.py CERT.json [CERT.json ...]", file=sys.stderr)
        return 2
    bad = 0
    for a in args:
        try:
            print(check(a))
        except Rejected as exc:
            print(f"REJECTED: {exc}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
