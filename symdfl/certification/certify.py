"""Certification: per-machine inequalities, the whole-system LMI, alpha*, certificates, and
the synthesis of certified gains.  (The audit of the hypotheses a certificate rests on
needs simulations: :mod:`symdfl.analysis.hypotheses`.)"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..data.types import Case
from ..control.controllers import controller_gains, resolve_gains
from ..control.robust import design_case
from ..errors import DataError, SymdflError
from ..numerics import bisect_boundary, bracket_down, bracket_up
from .compositional import case_lumped_data, compositional_alpha_star, solve_compositional
from .lmi import LUMP_ABOVE, alpha_star, certification_data, solve_lmi
from .machine import machine_inequality
from .certfile import write_certificate, write_lumped_certificate
from .synthesis import synthesize_lmi


@dataclass
class CertifyResult:
    """The outcome of :func:`certify`: the verdict at the stated bounds (alpha = 1), alpha*,
    the full-P comparison, the per-machine inequalities (25), and the certificate file.
    ``assumptions`` holds the hypotheses' audit when a caller adds it
    (:func:`symdfl.analysis.hypotheses.audit_assumptions`), None when it was skipped."""

    gains: str
    K: np.ndarray
    feasible: bool
    margin: float | None
    alpha_star: float
    full_P: dict
    machines: list[dict]
    assumptions: list[dict] | None = field(default_factory=list)
    certificate: str | None = None
    lmi_form: str = "per-channel"
    not_covered: str = ""
    coupling_rho: float | None = None
    lmi_status: str = ""            # the solver's or the compositional test's last word (text only)

    def to_json(self) -> dict:
        """JSON-safe (an infinite worst ratio becomes null; its 'where' says why)."""
        hyp = None if self.assumptions is None else [
            dict(a, worst=a["worst"] if np.isfinite(a["worst"]) else None) for a in self.assumptions]
        return {"gains": self.gains, "K": self.K.tolist(), "feasible": self.feasible,
                "alpha_star": self.alpha_star, "margin": self.margin, "full_P": self.full_P,
                "machines": self.machines, "assumptions": hyp, "certificate": self.certificate,
                "lmi_form": self.lmi_form, "not_covered": self.not_covered or None,
                "coupling_rho": self.coupling_rho}


#: The LMI forms :func:`certify` can solve (:func:`lmi_form_for`).
LMI_FORMS = ("auto", "per-channel", "lumped", "compositional")
#: From this many machines on ``auto`` uses the compositional test (:mod:`.compositional`).
COMPOSE_ABOVE = 40


def certify(case: Case, gains: str = "designed", *, full_P: bool = False, out: Path | None = None,
            case_file: Path | None = None, lmi_form: str = "auto") -> CertifyResult:
    r"""Certify the closed loop with the given gains at the case's [design] bounds.

    The S-procedure LMI of Theorem 3.1 (:mod:`symdfl.certification.lmi`):

    .. math::
        \begin{bmatrix} A_{cl}^T P + P A_{cl} + \sum_c \tau_c N_c & \alpha P G \\
        \alpha G^T P & -\mathrm{diag}(\tau) \end{bmatrix} \prec 0, \quad P \succ 0

    with P block diagonal (V = sum_i x_i^T P_i x_i), at alpha = 1 and bisected for alpha*;
    from :data:`~symdfl.certification.lmi.LUMP_ABOVE` machines on in the lumped form (one
    flux and one speed input per machine; its certificate is a per-channel one, checked as
    any other), from :data:`COMPOSE_ABOVE` on by the compositional test (one LMI per machine
    and an M-matrix coupling test, :mod:`.compositional`; its certificate is one of the lumped
    LMI, checked by ``lumpedcheck.py``); ``lmi_form`` says which.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    gains : str
        ``designed``, ``paper``, ``paper-alt`` or a JSON file ``{"K": [[...]]}``.
    full_P : bool
        Also solve with a full P (not decentralized) and bisect its alpha*; otherwise the
        result's ``full_P`` entries are None.
    out : Path, optional
        Write a certificate there (at alpha = 1 if certified, else at the largest alpha found).
    case_file : Path, optional
        The case file the certificate names (default: the case's own file).
    lmi_form : str
        ``auto`` or a form of :data:`LMI_FORMS` (:func:`lmi_form_for`).

    Returns
    -------
    CertifyResult
    """
    source, K = resolve_gains(case, gains)
    if case.classical_names:
        return _not_covered(case, source, K)
    n = case.n
    form = lmi_form_for(n, lmi_form)
    if form == "compositional":
        data, A, B = case_lumped_data(case, K)
        res = solve_compositional(data, 1.0)
        a_star = compositional_alpha_star(data)
    else:
        Acl, G, Ns, chans, A, B = certification_data(case, K)
        lumped = form == "lumped"
        res = solve_lmi(Acl, G, Ns, alpha=1.0, n=n, lumped=lumped)
        a_star = alpha_star(Acl, G, Ns, n=n, lumped=lumped)
    full_info = {"feasible": None, "margin": None, "alpha_star": None}
    if full_P:                        # the dense 3n x 3n problem only when it is asked for
        Acl, G, Ns, _, _, _ = certification_data(case, K)
        full = solve_lmi(Acl, G, Ns, alpha=1.0, n=n, full_P=True)
        full_info = {"feasible": full.feasible, "margin": full.margin,
                     "alpha_star": alpha_star(Acl, G, Ns, n=n, full_P=True)}
    margin = res.margin if res.margin is not None and np.isfinite(res.margin) else None
    result = CertifyResult(source, K, res.feasible, margin, a_star, full_info,
                           _machine_inequalities(case, source, A, B, K), lmi_form=form,
                           coupling_rho=getattr(res, "rho", None), lmi_status=res.status)
    if out is not None:
        cert_alpha = 1.0 if res.feasible else None
        if cert_alpha is None and a_star > 0:
            cert_alpha = float(np.floor(a_star * 1000) / 1000)
            res = (solve_compositional(data, cert_alpha) if form == "compositional" else
                   solve_lmi(Acl, G, Ns, alpha=cert_alpha, n=n, lumped=lumped))
        if cert_alpha is not None and res.feasible and form == "compositional":
            result.certificate = str(write_lumped_certificate(case, source, K, res.P, res.tau,
                                                              cert_alpha, Path(out), case_file))
        elif cert_alpha is not None and res.feasible:
            result.certificate = str(write_certificate(case, source, K, res.P, res.tau, chans,
                                                       cert_alpha, Path(out), case_file))
    return result


def lmi_form_for(n: int, lmi_form: str = "auto") -> str:
    """The LMI form :func:`certify` solves for n machines: ``auto`` is the per-channel LMI up to
    10 machines, the lumped form from :data:`~symdfl.certification.lmi.LUMP_ABOVE` and the
    compositional test from :data:`COMPOSE_ABOVE` on; any other value is that form.

    Parameters
    ----------
    n : int
        Machines.
    lmi_form : str
        One of :data:`LMI_FORMS`.
    """
    if lmi_form not in LMI_FORMS:
        raise DataError(f"lmi_form: one of {', '.join(LMI_FORMS)}, got {lmi_form!r}")
    if lmi_form != "auto":
        return lmi_form
    return "per-channel" if n < LUMP_ABOVE else ("lumped" if n < COMPOSE_ABOVE else "compositional")


def _machine_inequalities(case: Case, source: str, A, B, K) -> list[dict]:
    """The per-machine strict Riccati inequalities (25)-(26) for these gains."""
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
    return machines


#: Why a case with classical machines gets no certificate.
CLASSICAL_NOT_COVERED = (
    "not covered: {names} {verb} classical (constant E', not excited); Theorem 3.1's "
    "V = sum x_i' P_i x_i needs every machine to be a subsystem (16) with its own DFL input, "
    "and a classical machine's swing (delta_j, omega_j) is not one, so no certificate is "
    "attempted (the flux-decay machines' designs treat its speed as a bounded speed channel)")


def _classical_why(case: Case) -> str:
    names = case.classical_names
    return CLASSICAL_NOT_COVERED.format(names=", ".join(names),
                                        verb="is" if len(names) == 1 else "are")


def _not_covered(case: Case, source: str, K: np.ndarray) -> CertifyResult:
    why = _classical_why(case)
    machines = [{"name": m.name, "inequality_feasible": None, "max_eig_normalized": None}
                for m in case.machines]
    return CertifyResult(source, K, False, None, 0.0,
                         {"feasible": None, "margin": None, "alpha_star": None}, machines,
                         lmi_form="none", not_covered=why)


def _synthesize_for_kappa(A, B, chans, kappa: float):
    """(largest alpha, its synthesis result) for gains with ||K_i|| <= kappa, or (0.0, None)."""
    found = {}

    def ok(a):
        r = synthesize_lmi(A, B, chans, alpha=a, kappa=kappa)
        if r.feasible:
            found[a] = r
        return r.feasible
    lo, hi = bracket_up(ok, 1.0, tries=10)            # 1, 2, ..., 512
    if hi is not None and lo == 0.0:                  # 1 fails: halve down to 1e-4
        lo, hi = bracket_down(ok, 1.0, tries=14)
        if lo is None:
            return 0.0, None
    if hi is not None:
        lo, _ = bisect_boundary(ok, lo, hi, tol=1e-3, relative=True, floor=1e-3)
    return lo, found[lo]


def synthesize(case: Case, *, kappa: float | None = None, alpha: float = 1.0) -> dict:
    """Decentralized gains from the synthesis LMI (:func:`symdfl.certification.synthesis.synthesize_lmi`).

    With ``kappa``: the largest alpha (bisection) for gains with ||K_i|| <= kappa.  Without:
    the smallest gain bound that certifies ``alpha``.  The gains are then re-certified by the
    primal LMI (the analysis of :func:`certify`), and compared with the Riccati design.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    kappa : float, optional
        The bound on every ||K_i||.
    alpha : float
        The bound factor to certify (without ``kappa``).

    Returns
    -------
    dict
        ``feasible``, ``alpha``, ``kappa``, ``K`` and, when feasible, ``gain_norms``,
        ``alpha_star``, ``primal_margin`` and ``riccati_design``.
    """
    if kappa is not None and not kappa > 0:
        raise DataError(f"kappa: must be > 0, got {kappa}")
    if not alpha > 0:
        raise DataError(f"alpha: must be > 0, got {alpha}")
    if case.classical_names:
        raise DataError(f"{case.source}: synthesis {_classical_why(case)}")
    _, _, _, chans, A, B = certification_data(case, np.zeros((case.n, 3)))
    if kappa is None:
        r = synthesize_lmi(A, B, chans, alpha=alpha, kappa=None)
        if not r.feasible:
            return {"feasible": False, "alpha": alpha, "kappa": None, "K": None,
                    "reason": f"no decentralized gains certify alpha = {alpha:g} ({r.status})"}
        K, a_used, kap = r.K, alpha, r.kappa
    else:
        a_used, best = _synthesize_for_kappa(A, B, chans, kappa)
        if best is None:
            return {"feasible": False, "alpha": 0.0, "kappa": kappa, "K": None,
                    "reason": f"no gains with ||K_i|| <= {kappa:g} certify any alpha"}
        K, kap = best.K, kappa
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
    except SymdflError as exc:        # a design without solution: say so, keep the synthesis
        out["riccati_design"] = {"error": str(exc)}
    return out
