"""Derivation audit: the CasADi derivation against the paper's hand forms.

For every machine and every distinct fault-stage network of a case, each
derived expression is evaluated at many points sampled over the operating
region and compared with the hand form of ``symdfl.symbolic.handforms``.  Sampling is
evidence, not proof; the structural checks (affinity, decentralization) are
exact statements about the expression graphs.

Residuals: ``max_abs = max_k |d_k - h_k|`` and ``max_rel = max_k |d_k - h_k| /
max(|h_k|, s)`` with ``s`` the root-mean-square of ``h`` over the sample
(relative for ordinary values, relative-to-scale where the identity passes
through zero).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..parallel import parallel_map
from ..symbolic import handforms as hf
from ..data.types import Case
from ..symbolic.dfl import derive
from ..symbolic.model import infinite_bus_phasor, machine_params
from ..grid.network import ReducedNetwork
from ..grid.powerflow import OperatingPoint
from ..grid.stages import prepare
from .identities import evaluate_lossy_stage, evaluate_stage, mapped, residual

#: Tolerance on max_rel for every identity (lossless, no saturation).
AUDIT_RTOL = 1e-10
#: Sampled points with some |I_q| below this are resampled (law singular at I_q = 0).
IQ_EXCLUDE = 0.05
#: Sampling region around the operating point.
DELTA_SPAN = np.pi / 2          # rad, +- around delta_i0
OMEGA_SPAN = 5.0                # rad/s
EQ_P_RANGE = (0.6, 1.5)         # multiples of E'_qi0
V_SPAN = 50.0                   # |v_fi| range for the law identities
#: Redrawing stops after this many times the sample size has been drawn.
SAMPLE_ROUNDS = 20


@dataclass(frozen=True)
class Identity:
    """One identity's residual at one machine and stage (relative residual below AUDIT_RTOL)."""

    name: str
    machine: str
    stage: str
    max_abs: float
    max_rel: float
    passed: bool
    points: int


@dataclass
class AuditResult:
    """The derivation audit: every identity's residual, the structural checks and the
    saturation residual (:func:`run_audit`)."""

    case: str
    points: int
    identities: list[Identity] = field(default_factory=list)
    decentralized: bool = False
    dependency: list[str] = field(default_factory=list)
    affine_structural: bool = False
    affine_sampled_max: float = 0.0
    input_coupling: list[list[bool]] = field(default_factory=list)
    singular_set: str = ""
    resampled: int = 0
    saturation: list[dict] = field(default_factory=list)
    stages: list[str] = field(default_factory=list)
    lossy: list[dict] = field(default_factory=list)
    classical: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Every identity within tolerance, the law decentralized and affine in u."""
        return (all(i.passed for i in self.identities) and self.decentralized
                and self.affine_structural)

    def to_json(self) -> dict:
        """The result as JSON-ready data."""
        d = asdict(self)
        d["passed"] = self.passed
        return d


def sample_points(case: Case, op: OperatingPoint, net: ReducedNetwork, N: int,
                  rng: np.random.Generator) -> tuple[dict[str, np.ndarray], int]:
    """N points of the region; points with some |I_q| < IQ_EXCLUDE are redrawn, at most
    SAMPLE_ROUNDS times the sample; if a stage keeps I_q small (a fault next to a machine),
    the sample is completed with the points of largest min |I_q| and the count says so.

    Parameters
    ----------
    case : Case
        The case.
    op : OperatingPoint
        The operating point (the region's centre).
    net : ReducedNetwork
        The stage's network.
    N : int
        Points.
    rng : numpy.random.Generator
        The seeded generator.

    Returns
    -------
    (points, redrawn) : tuple
    """
    n, e_inf = case.n, infinite_bus_phasor(case)
    # a classical machine's u is not used (E'_q constant): any finite range will do
    Ef_min = np.array([0.0 if m.classical else m.Ef_min / m.kc for m in case.machines])
    Ef_max = np.array([1.0 if m.classical else m.Ef_max / m.kc for m in case.machines])
    good: list[np.ndarray] = []
    spare_d, spare_E, spare_q = [], [], []
    kept, drawn = 0, 0
    while kept < N and drawn < SAMPLE_ROUNDS * N:
        M = 2 * (N - kept) + 16
        d = op.delta0 + rng.uniform(-DELTA_SPAN, DELTA_SPAN, (M, n))
        E = op.Eq_p0 * rng.uniform(*EQ_P_RANGE, (M, n))
        q = np.abs(hf.currents(d, E, np.asarray(net.B), e_inf)[0]).min(axis=1) if net.lossless else \
            _iq_min(case, d, E, net)
        drawn += M
        ok = q >= IQ_EXCLUDE
        take = np.flatnonzero(ok)[: N - kept]
        good.append(np.hstack([d[take], E[take]]))
        kept += take.size
        spare_d.append(d[~ok]), spare_E.append(E[~ok]), spare_q.append(q[~ok])
    DE = np.vstack(good) if good else np.zeros((0, 2 * n))
    short = N - DE.shape[0]
    if short > 0:                               # complete with the best of the rest
        sq = np.concatenate(spare_q)
        order = np.argsort(-sq)[:short]
        DE = np.vstack([DE, np.hstack([np.vstack(spare_d)[order], np.vstack(spare_E)[order]])])
    out = {"delta": DE[:, :n], "Eq_p": DE[:, n:],
           "omega": rng.uniform(-OMEGA_SPAN, OMEGA_SPAN, (N, n)),
           "u": rng.uniform(Ef_min, Ef_max, (N, n)), "v": rng.uniform(-V_SPAN, V_SPAN, (N, n))}
    return out, drawn - N + max(short, 0)


def _iq_min(case, d, E, net) -> np.ndarray:
    """min_i |I_qi| on a lossy network (numpy, for sampling only)."""
    n = case.n
    e_inf = infinite_bus_phasor(case)
    Y = np.asarray(net.G) + 1j * np.asarray(net.B)
    Ec = np.hstack([E * np.exp(1j * d), np.full((d.shape[0], 1), complex(*e_inf))])
    I = (Ec @ Y.T)[:, :n] * np.exp(-1j * d)
    return np.abs(I.real).min(axis=1)


def _stage_list(case: Case):
    """Distinct (operating point, network) pairs over every scenario's stages."""
    seen: dict[bytes, str] = {}
    out = []
    for sc in case.scenarios:
        prep = prepare(case, sc)
        for st in prep.stages:
            key = prep.op.name.encode() + np.asarray(st.G).tobytes() + np.asarray(st.B).tobytes()
            label = f"{sc.name}/{st.name}"
            if key in seen:
                continue
            seen[key] = label
            out.append((label, prep.op, st))
    return out


#: Sampled points per identity and stage up to 12 machines.
AUDIT_POINTS = 10_000


def default_points(n: int) -> int:
    """Points per identity for an n-machine case: :data:`AUDIT_POINTS` up to 12 machines, then
    falling like 1/n^2 (a point's cost grows like the n^2 network sums), at least 500 (45
    machines: 700 points, about 30 s; 10,000 took 27 min).

    Parameters
    ----------
    n : int
        Machines.
    """
    return AUDIT_POINTS if n <= 12 else max(500, int(round(AUDIT_POINTS * (12 / n) ** 2, -2)))


def run_audit(case: Case, *, points: int | None = None, seed: int = 1997,
              K: np.ndarray | None = None) -> AuditResult:
    """Audit the derivation on every distinct stage network of ``case``: the derived law and
    Pe_dot against the paper's hand forms (11), (14), (15), (27) at sampled points,
    decentralization (Remark 3.1) and affinity in u structurally, and saturation's residual.

    Parameters
    ----------
    case : Case
        The case.
    points : int, optional
        Sampled points per identity and stage (default :func:`default_points`).
    seed : int
        The sampling seed.
    K : ndarray, optional
        Gains for the closed-loop identity (27) (default the printed gains).

    Returns
    -------
    AuditResult
    """
    points = default_points(case.n) if points is None else points
    deriv = derive(case.n)
    rng = np.random.default_rng(seed)
    if K is None:
        K = np.array(case.paper_gains) if case.paper_gains else np.tile([-40.0, -13.0, 80.0], (case.n, 1))
    result = AuditResult(case.name, points)
    result.classical = list(case.classical_names)
    result.decentralized = deriv.decentralized
    result.dependency = deriv.dependency_report()
    result.affine_structural = deriv.affine_structural
    result.input_coupling = deriv.input_coupling.tolist()
    result.singular_set = ("b_i = dPe_dot_i/du_i = k_ci I_qi / T'd0i (checked below), so the law "
                           "is singular exactly where I_qi = 0")
    # the points are drawn here, stage after stage from one generator (the same points
    # whatever the workers); each stage's identities are evaluated in a worker process
    jobs = []
    for label, op, net in _stage_list(case):
        S, extra = sample_points(case, op, net, points, rng)
        result.stages.append(label)
        result.resampled += extra
        jobs.append((label, op, net, S, K))
    # the first stage here, the rest on the workers: what it builds and compiles (or the
    # warning that there is no compiler) happens once, before the workers fork
    done = [_stage_audit(case, jobs[0])] + parallel_map(_stage_audit, case, jobs[1:]) if jobs else []
    affine_max = 0.0
    for (label, *_), (rows, info, affine, sat) in zip(jobs, done, strict=True):
        if info is not None:
            result.lossy.append(dict(info, stage=label))
        result.identities += [Identity(name, case.machines[i].name, label, mabs, mrel,
                                       mrel < AUDIT_RTOL, points) for name, i, mabs, mrel in rows]
        affine_max = max(affine_max, affine)
        result.saturation.append(sat)
    result.affine_sampled_max = affine_max
    return result


def _stage_audit(case: Case, job) -> tuple:
    """One stage's audit (a worker's job): the identities' residuals per machine as (name,
    machine index, max_abs, max_rel), the lossy split's info (None on a lossless stage), the
    sampled affinity and the saturation residual."""
    label, op, net, S, K = job
    deriv = derive(case.n)
    info = None
    if net.lossless:
        identities = evaluate_stage(case, deriv, op, net, S, K)
    else:
        identities, info = evaluate_lossy_stage(case, deriv, op, net, S)
    fd = [i for i, m in enumerate(case.machines) if not m.classical]   # classical: no law
    rows = []
    for name, (dv, hv) in identities.items() if fd else ():   # every machine classical: no law
        mabs, mrel = residual(dv[:, fd], hv[:, fd])
        rows += [(name, i, float(mabs[k]), float(mrel[k])) for k, i in enumerate(fd)]
    return (rows, info, _affinity_sampled(case, deriv, op, net, S),
            _saturation_residual(case, deriv, op, net, S, label))


def _affinity_sampled(case, deriv, op, net, S) -> float:
    """Second difference of Pe_dot in u (sampled evidence beside the structural proof)."""
    N = S["delta"].shape[0]
    X = np.hstack([S["delta"], S["omega"], S["Eq_p"]]).T
    mach = machine_params(case, op.Pm0, saturation=False)
    kw = {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": infinite_bus_phasor(case)}
    F = mapped(deriv.lie, N)
    u = S["u"].T
    f = [np.asarray(F(x=X, u=u + s, mach=mach, **kw)["Pe_dot"]) for s in (-1.0, 0.0, 1.0)]
    scale = np.abs(f[1]).max() + 1e-300
    return float(np.abs(f[0] - 2 * f[1] + f[2]).max() / scale)


def _saturation_residual(case, deriv, op, net, S, label) -> dict:
    """Model error the law leaves when the plant saturates: remainder(sat) - remainder(no sat)."""
    N = S["delta"].shape[0]
    X = np.hstack([S["delta"], S["omega"], S["Eq_p"]]).T
    kw = {"G": np.asarray(net.G), "B": np.asarray(net.B), "e_inf": infinite_bus_phasor(case)}
    m_law = machine_params(case, op.Pm0, saturation=False)
    m_sat = machine_params(case, op.Pm0, saturation=True)
    F = mapped(deriv.compensated, N)
    r0 = np.asarray(F(x=X, v=S["v"].T, mach_plant=m_law, mach_law=m_law, **kw)["remainder"])
    r1 = np.asarray(F(x=X, v=S["v"].T, mach_plant=m_sat, mach_law=m_law, **kw)["remainder"])
    err = np.abs(r1 - r0)
    # the same at the operating-region core (|delta - delta0| < 30 deg, E'_q within 10 %)
    core = (np.all(np.abs(S["delta"] - op.delta0) < np.radians(30), axis=1)
            & np.all(np.abs(S["Eq_p"] / op.Eq_p0 - 1) < 0.1, axis=1))
    return {"stage": label,
            "max_abs": {m.name: float(err[i].max()) for i, m in enumerate(case.machines)},
            "core_max_abs": {m.name: float(err[i, core].max()) if core.any() else None
                             for i, m in enumerate(case.machines)},
            "core_points": int(core.sum())}
