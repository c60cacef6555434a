"""Certification: per-machine inequalities, the whole-system LMI, alpha*, certificates, and
the audit of the hypotheses the certificate rests on (the Assumption and Remark 3.4)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from .case import Case
from .errors import DataError
from .lmi import LMI_VERSION, alpha_star, certification_data, machine_inequality, solve_lmi
from .proofcheck import payload_digest


@dataclass
class CertifyResult:
    gains: str
    K: np.ndarray
    feasible: bool
    margin: float | None
    alpha_star: float
    full_P: dict
    machines: list[dict]
    assumptions: list[dict] = field(default_factory=list)
    certificate: str | None = None

    def to_json(self) -> dict:
        """JSON-safe (an infinite worst ratio becomes null; its 'where' says why)."""
        hyp = [dict(a, worst=a["worst"] if np.isfinite(a["worst"]) else None) for a in self.assumptions]
        return {"gains": self.gains, "K": self.K.tolist(), "feasible": self.feasible,
                "alpha_star": self.alpha_star, "margin": self.margin, "full_P": self.full_P,
                "machines": self.machines, "assumptions": hyp, "certificate": self.certificate}


def resolve_gains(case: Case, gains: str) -> tuple[str, np.ndarray]:
    """``designed``, ``paper``, ``paper-alt`` (the case's other reading of the printed gains)
    or a JSON file ``{"K": [[...], ...]}``."""
    from .simulate import controller_gains
    if gains == "designed":
        return "designed", controller_gains(case, "robust")
    if gains == "paper":
        return "paper", controller_gains(case, "paper")
    if gains == "paper-alt":
        if case.paper_gains_alt is None:
            raise DataError(f"{case.source}: paper_gains_alt: the case has no alternative reading")
        return "paper-alt", np.array(case.paper_gains_alt, dtype=float)
    p = Path(gains)
    if not p.is_file():
        raise DataError(f"--gains: {gains!r} is neither 'designed', 'paper', 'paper-alt' nor a JSON file")
    try:
        K = np.array(json.loads(p.read_text())["K"], dtype=float)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{p}: K: expected {{\"K\": [[k_delta, k_omega, k_Pe], ...]}} ({exc})") from None
    if K.shape != (case.n, 3) or not np.all(np.isfinite(K)):
        raise DataError(f"{p}: K: expected a finite {case.n} x 3 matrix, got shape {K.shape}")
    return str(p), K


def certify(case: Case, gains: str = "designed", *, full_P: bool = False, out: Path | None = None,
            assumptions: bool = True, case_file: Path | None = None) -> CertifyResult:
    """Certify the closed loop with the given gains at the case's [design] bounds."""
    from .robust import design_case
    source, K = resolve_gains(case, gains)
    Acl, G, Ns, chans, A, B = certification_data(case, K)
    n = case.n
    res = solve_lmi(Acl, G, Ns, alpha=1.0, n=n)
    a_star = alpha_star(Acl, G, Ns, n=n)
    full = solve_lmi(Acl, G, Ns, alpha=1.0, n=n, full_P=True)
    full_info = {"feasible": full.feasible, "margin": full.margin,
                 "alpha_star": alpha_star(Acl, G, Ns, n=n, full_P=True) if full_P else None}
    # per-machine strict Riccati inequalities (25)-(26) for these gains
    des = design_case(case, search=False)
    machines = []
    for i, m in enumerate(des.machines):
        holds, lam, _ = machine_inequality(A[i], B[i], K[i], v=m.v, Bbar33=m.Bbar33, W=m.W)
        entry = {"name": m.name, "inequality_feasible": bool(holds),
                 "max_eig_normalized": None if np.isnan(lam) else lam}
        if source == "designed" and m.P is not None:
            h2, lam2, _ = machine_inequality(A[i], B[i], K[i], v=m.v, Bbar33=m.Bbar33, W=m.W, P=m.P)
            entry["riccati_P_satisfies"] = bool(h2)
            entry["riccati_P_max_eig_normalized"] = lam2
        machines.append(entry)
    result = CertifyResult(source, K, res.feasible, res.margin, a_star, full_info, machines)
    if assumptions:
        from .assumptions import audit_assumptions
        result.assumptions = audit_assumptions(case, K)
    if out is not None:
        cert_alpha = 1.0 if res.feasible else None
        if cert_alpha is None and a_star > 0:
            cert_alpha = float(np.floor(a_star * 1000) / 1000)
            res = solve_lmi(Acl, G, Ns, alpha=cert_alpha, n=n)
        if cert_alpha is not None and res.feasible:
            result.certificate = str(write_certificate(case, source, K, res.P, res.tau, chans,
                                                       cert_alpha, Path(out), case_file))
    return result


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("symdfl")
    except PackageNotFoundError:
        return "unknown"


def _q(x: float) -> str:
    f = Fraction(float(x))
    return str(f)


def write_certificate(case: Case, source: str, K, P, tau, chans, alpha: float, out: Path,
                      case_file: Path | None) -> Path:
    """A certificate JSON: every number an exact rational string; a content digest."""
    from importlib import resources
    names = list(case.machine_names)
    out.parent.mkdir(parents=True, exist_ok=True)
    if case_file is None:
        if case.source.startswith("<built-in "):
            case_file = Path(str(resources.files("symdfl.cases").joinpath(f"{case.name}.toml")))
        else:
            case_file = Path(case.source)
    rel = os.path.relpath(Path(case_file).resolve(), out.parent.resolve())
    n = case.n
    Pq = P.copy()
    if not np.allclose(Pq, Pq.T):
        raise DataError("certificate: P is not symmetric")
    Pq = (Pq + Pq.T) / 2
    block = all(abs(Pq[r, s]) == 0 for r in range(3 * n) for s in range(3 * n) if r // 3 != s // 3)
    if source == "paper":
        K_out = [[repr(float(k)) for k in row] for row in K]
    else:
        K_out = [[_q(k) for k in row] for row in K]
    a_str = str(Fraction(repr(alpha)))
    cert = {
        "format": "symdfl-certificate", "lmi_version": LMI_VERSION,
        "claim_short": (f"V = x'Px decreases for case {case.name}, gains {Path(source).name}, "
                        f"bounds x {alpha:g}"),
        "claim": (f"For the uncertain interconnected model (16) of case {case.name!r} with the "
                  f"uncertainty and interconnection bounds of its [design] section scaled by "
                  f"alpha = {alpha:g}, and v_i = -K_i x_i, V(x) = x'Px "
                  f"({'block diagonal: sum_i x_i P_i x_i' if block else 'full P'}) decreases "
                  f"along every trajectory admitted by (17)-(20) and the Assumption (S-procedure "
                  f"with the listed multipliers; M < 0 and P > 0 exactly)."),
        "case": {"name": case.name, "file": rel, "sha256": case.sha256},
        "gains": {"source": "paper" if source == "paper" else
                  ("designed" if source == "designed" else Path(source).name), "K": K_out,
                  "machines": names},
        "alpha": a_str,
        "structure": "block-diagonal" if block else "full",
        "P": [[_q(Pq[r, s]) for s in range(3 * n)] for r in range(3 * n)],
        "multipliers": [{"channel": ch.label(names), "tau": _q(t)} for ch, t in zip(chans, tau, strict=True)],
        "symdfl_version": _version(),
    }
    cert["digest"] = payload_digest(cert)
    out.write_text(json.dumps(cert, indent=1) + "\n")
    return out


def synthesize(case: Case, *, kappa: float | None = None, alpha: float = 1.0) -> dict:
    """Decentralized gains from the synthesis LMI (``symdfl.lmi.synthesize_lmi``).

    With ``kappa``: the largest alpha (bisection) for gains with ||K_i|| <= kappa.  Without:
    the smallest gain bound that certifies ``alpha``.  The gains are then re-certified by the
    primal LMI (the analysis of :func:`certify`), and compared with the Riccati design.
    """
    from .lmi import synthesize_lmi
    from .simulate import controller_gains
    if kappa is not None and not kappa > 0:
        raise DataError(f"--kappa: must be > 0, got {kappa}")
    if not alpha > 0:
        raise DataError(f"--alpha: must be > 0, got {alpha}")
    _, _, _, chans, A, B = certification_data(case, np.zeros((case.n, 3)))
    if kappa is None:
        r = synthesize_lmi(A, B, chans, alpha=alpha, kappa=None)
        if not r.feasible:
            return {"feasible": False, "alpha": alpha, "kappa": None, "K": None,
                    "reason": f"no decentralized gains certify alpha = {alpha:g} ({r.status})"}
        K, a_used, kap = r.K, alpha, r.kappa
    else:
        lo, hi, best = 0.0, None, None
        a = 1.0
        while True:                       # bracket, then bisect
            r = synthesize_lmi(A, B, chans, alpha=a, kappa=kappa)
            if r.feasible:
                lo, best = a, r
                if hi is None:
                    a *= 2
                    if a > 1e3:
                        break
                    continue
            else:
                hi = a
            if hi is not None and (hi - lo) <= 1e-3 * max(lo, 1e-3):
                break
            a = 0.5 * (lo + hi) if hi is not None else a
            if hi is not None and lo == 0.0 and hi < 1e-4:
                break
        if best is None:
            return {"feasible": False, "alpha": 0.0, "kappa": kappa, "K": None,
                    "reason": f"no gains with ||K_i|| <= {kappa:g} certify any alpha"}
        K, a_used, kap = best.K, lo, kappa
    Acl, G, Ns, _, _, _ = certification_data(case, K)
    check = solve_lmi(Acl, G, Ns, alpha=a_used, n=case.n)
    a_star = alpha_star(Acl, G, Ns, n=case.n)
    out = {"feasible": bool(check.feasible), "alpha": a_used, "kappa": kap, "K": K.tolist(),
           "gain_norms": np.linalg.norm(K, axis=1).tolist(), "alpha_star": a_star,
           "primal_margin": check.margin}
    try:
        Kd = controller_gains(case, "robust")
        Ad, Gd, Nd, _, _, _ = certification_data(case, Kd)
        out["riccati_design"] = {"K": Kd.tolist(), "gain_norms": np.linalg.norm(Kd, axis=1).tolist(),
                                 "alpha_star": alpha_star(Ad, Gd, Nd, n=case.n)}
    except Exception as exc:          # a design without solution: say so, keep the synthesis
        out["riccati_design"] = {"error": str(exc)}
    return out
