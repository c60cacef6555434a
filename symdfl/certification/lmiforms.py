"""The LMI of :mod:`.lmi` as cvxpy problems: the monolithic form with a full P, the per-channel
form with a block-diagonal P solved as n separated cones, and the lumped form; the sparse
channel matrices N_c they share (:mod:`.lmi`'s docstring has the mathematics)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..errors import DataError, SolverError

SOLVER = "CLARABEL"
#: A solution is a certificate candidate when the recomputed M has
#: lambda_max(M) < -EIG_MARGIN * max|M| (well above float rounding of M; the exact
#: rational check in proofcheck.py is the final judge).
EIG_MARGIN = 1e-12
#: Clarabel settings: more iterations than the default 200.  (On the unscaled problem it
#: returned 'optimal_inaccurate' near the feasibility boundary; with the exact scaling of
#: :func:`scaling` the defaults are accurate, and a smaller static regularization made the
#: full-P problem fail.)
SOLVER_OPTS = {"max_iter": 1000}

#: Every LMI of symdfl judges Clarabel's status itself ('optimal_inaccurate' is a failed trial
#: of a bisection, or a candidate checked exactly), so cvxpy's warning about it, repeated at
#: every trial, is not shown for solves called from symdfl's certification modules (cvxpy
#: attributes the warning to its caller).
warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning,
                        module=r"symdfl\.certification\.")


@dataclass(frozen=True)
class ChannelN:
    """A channel's N_c as its 3 x 3 blocks on single machines (there are no cross terms):
    ``blocks`` maps machine index -> block; ``n`` machines in all."""

    n: int
    blocks: dict
    kind: str = ""

    def dense(self) -> np.ndarray:
        """N_c as a 3n x 3n array."""
        N = np.zeros((3 * self.n, 3 * self.n))
        for i, b in self.blocks.items():
            N[3 * i:3 * i + 3, 3 * i:3 * i + 3] = b
        return N

    def scaled(self, d: np.ndarray, s: float) -> "ChannelN":
        """D N D / s.

        Parameters
        ----------
        d : ndarray
            The state scaling (3n).
        s : float
            The channel scaling.
        """
        return ChannelN(self.n, {i: d[3 * i:3 * i + 3, None] * b * d[None, 3 * i:3 * i + 3] / s
                                 for i, b in self.blocks.items()}, self.kind)


def dense_N(N) -> np.ndarray:
    """A channel matrix as a dense array (a :class:`ChannelN` or already an array).

    Parameters
    ----------
    N : ChannelN or ndarray
        The channel matrix.
    """
    return N.dense() if isinstance(N, ChannelN) else np.asarray(N)


def machine_channels(Gz: np.ndarray, i: int) -> np.ndarray:
    """The channels whose input enters machine i's equations (G_c nonzero in its rows).

    Parameters
    ----------
    Gz : ndarray
        The channel columns (3n x m).
    i : int
        The machine.
    """
    return np.flatnonzero(np.any(Gz[3 * i:3 * i + 3] != 0, axis=0))


def machine_blocks(Az, Gz, Nz, i: int):
    """(A_cl,i, G restricted to machine i's rows, [N_c,ii]) of the separated LMI.

    Parameters
    ----------
    Az, Gz : ndarray
        The scaled A_cl and channel columns.
    Nz : list of ChannelN or ndarray
        The scaled channel matrices.
    i : int
        The machine.
    """
    I = slice(3 * i, 3 * i + 3)
    zero = np.zeros((3, 3))
    return Az[I, I], Gz[I], [N.blocks.get(i, zero) if isinstance(N, ChannelN) else N[I, I]
                             for N in Nz]


def solve_problem(prob) -> str:
    """Solve with Clarabel (:data:`SOLVER_OPTS`); its status.

    Parameters
    ----------
    prob : cvxpy.Problem
        The problem.
    """
    try:
        prob.solve(solver=SOLVER, **SOLVER_OPTS)
    except cp.error.SolverError as exc:
        raise SolverError(f"LMI: {SOLVER} failed: {exc}") from None
    return prob.status


def solve_full(Az, Gz, Nz, alpha, n, m):
    """The monolithic LMI with a full P.

    Parameters
    ----------
    Az, Gz : ndarray
        The scaled A_cl (3n x 3n) and channel columns (3n x m).
    Nz : list of ChannelN
        The scaled channel matrices.
    alpha : float
        The bound factor.
    n, m : int
        Machines and channels.

    Returns
    -------
    (str, ndarray or None, ndarray or None, float or None)
        Clarabel's status, P_z, the per-channel tau' and t (None unless solved).
    """
    N3 = 3 * n
    Pm = cp.Variable((N3, N3), symmetric=True)
    tau, t = cp.Variable(m, nonneg=True), cp.Variable()
    Nflat = np.stack([dense_N(N).ravel(order="F") for N in Nz], axis=1)   # sum tau_c N_c
    M11 = Az.T @ Pm + Pm @ Az + cp.reshape(Nflat @ tau, (N3, N3), order="F")
    PG = alpha * (Pm @ Gz)
    M = cp.bmat([[M11, PG], [PG.T, -cp.diag(tau)]])
    # cvxpy's >> constrains the symmetric part; M is symmetric by construction (checked after)
    prob = cp.Problem(cp.Maximize(t), [(M + M.T) / 2 << -t * np.eye(N3 + m), Pm >> t * np.eye(N3),
                                       cp.trace(Pm) + cp.sum(tau) == 1])
    status = solve_problem(prob)
    if status != "optimal":
        return status, None, None, None
    Pz = np.asarray(Pm.value, dtype=float)
    return status, (Pz + Pz.T) / 2, np.asarray(tau.value, dtype=float).clip(min=0), float(t.value)


def channel_groups(Gz: np.ndarray, Nz: list, n: int) -> list[list[list[int]]]:
    """Per machine, its channels in groups: each uncertainty channel alone, then the flux
    channels, then the speed channels.

    Parameters
    ----------
    Gz : ndarray
        The channel columns.
    Nz : list of ChannelN
        The channel matrices (their ``kind``).
    n : int
        Machines.
    """
    out = []
    for i in range(n):
        C = list(machine_channels(Gz, i))
        kinds = {k: [c for c in C if Nz[c].kind == k] for k in ("unc", "flux", "speed")}
        if len(kinds["unc"]) + len(kinds["flux"]) + len(kinds["speed"]) != len(C):
            raise DataError("LMI: the lumped form needs every channel's kind (unc, flux, speed)")
        out.append([g for g in ([[c] for c in kinds["unc"]] + [kinds["flux"], kinds["speed"]]) if g])
    return out


def _block_diagonal(Ps: list) -> np.ndarray:
    """The solved 3 x 3 blocks as one symmetric block-diagonal array."""
    Pz = np.zeros((3 * len(Ps), 3 * len(Ps)))
    for i, Pi in enumerate(Ps):
        v = np.asarray(Pi.value, dtype=float)
        Pz[3 * i:3 * i + 3, 3 * i:3 * i + 3] = (v + v.T) / 2
    return Pz


def solve_lumped(Az, Gz, Nz, alpha, n, m):
    """The lumped form (:mod:`.lmi`): one flux and one speed input per machine, the
    per-channel multipliers rebuilt from the lumped ones.

    Parameters
    ----------
    Az, Gz : ndarray
        The scaled A_cl (3n x 3n) and channel columns (3n x m).
    Nz : list of ChannelN
        The scaled channel matrices.
    alpha : float
        The bound factor.
    n, m : int
        Machines and channels.

    Returns
    -------
    (str, ndarray or None, ndarray or None, float or None)
        Clarabel's status, P_z, the per-channel tau' and t (None unless solved).
    """
    groups = [g for i, gs in enumerate(channel_groups(Gz, Nz, n)) for g in [(i, c) for c in gs]]
    Ps = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    tg, t = cp.Variable(len(groups), nonneg=True), cp.Variable()
    weight = []                                      # per group: (Σ g_c, {c: g_c})
    touching = [[] for _ in range(n)]
    for k, (i, chans) in enumerate(groups):
        g = {c: float(Gz[3 * i + 2, c]) for c in chans}
        total = sum(g.values())
        weight.append((total, g))
        lump: dict[int, np.ndarray] = {}
        for c in chans:
            for j, b in Nz[c].blocks.items():
                lump[j] = lump.get(j, 0) + total * g[c] * b
        peak = max(float(np.abs(b).max()) for b in lump.values())
        sigma = float(np.exp2(2 * np.round(np.log2(max(peak, 1e-300)) / 2)))   # 4^k: exact
        weight[-1] = (total, g, sigma)                 # w = sqrt(sigma) w', tau' = sigma tau
        for j, b in lump.items():
            touching[j].append((k, b / sigma))
    cons = [cp.trace(sum(Ps)) + cp.sum(tg) == 1]
    for i in range(n):
        I = slice(3 * i, 3 * i + 3)
        mine = [k for k, (gi, _) in enumerate(groups) if gi == i]
        Nflat = np.stack([b.ravel(order="F") for _, b in touching[i]], axis=1)
        M11 = Az[I, I].T @ Ps[i] + Ps[i] @ Az[I, I] + cp.reshape(
            Nflat @ tg[[k for k, _ in touching[i]]], (3, 3), order="F")
        e3 = np.zeros((3, len(mine)))
        e3[2, :] = [np.sqrt(weight[k][2]) for k in mine]
        PG = alpha * (Ps[i] @ e3)
        M = cp.bmat([[M11, PG], [PG.T, -cp.diag(tg[mine])]])
        cons += [(M + M.T) / 2 << -t * np.eye(3 + len(mine)), Ps[i] >> t * np.eye(3)]
    status = solve_problem(cp.Problem(cp.Maximize(t), cons))
    if status not in ("optimal", "optimal_inaccurate") or tg.value is None:
        return status, None, None, None
    Pz = _block_diagonal(Ps)
    tau = np.zeros(m)
    tv = np.asarray(tg.value, dtype=float).clip(min=0)
    for k, (total, g, sigma) in enumerate(weight):
        for c, gc in g.items():
            tau[c] = tv[k] / sigma * total * gc
    floor = 1e-12 * max(tau.max(), 1e-300)           # a zero-bound channel keeps -tau < 0
    return status, Pz, np.maximum(tau, floor), float(t.value)


def solve_separated(Az, Gz, Nz, alpha, n, m):
    """The per-channel LMI with a block-diagonal P, as n separated cones (:mod:`.lmi`).

    Parameters
    ----------
    Az, Gz : ndarray
        The scaled A_cl (3n x 3n) and channel columns (3n x m).
    Nz : list of ChannelN
        The scaled channel matrices.
    alpha : float
        The bound factor.
    n, m : int
        Machines and channels.

    Returns
    -------
    (str, ndarray or None, ndarray or None, float or None)
        Clarabel's status, P_z, the per-channel tau' and t (None unless solved).
    """
    Ps = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    tau, t = cp.Variable(m, nonneg=True), cp.Variable()
    cons = [cp.trace(sum(Ps)) + cp.sum(tau) == 1]
    touching = [[] for _ in range(n)]                 # machine -> [(channel, its block)]
    for c, N in enumerate(Nz):
        for i, b in (N.blocks.items() if isinstance(N, ChannelN) else
                     ((i, N[3 * i:3 * i + 3, 3 * i:3 * i + 3]) for i in range(n))):
            if np.any(b):
                touching[i].append((c, b))
    for i in range(n):
        I = slice(3 * i, 3 * i + 3)
        A_i, G_i = Az[I, I], Gz[I]
        touch = [c for c, _ in touching[i]]
        Nflat = np.stack([b.ravel(order="F") for _, b in touching[i]], axis=1)
        M11 = A_i.T @ Ps[i] + Ps[i] @ A_i + cp.reshape(Nflat @ tau[touch], (3, 3), order="F")
        C = machine_channels(Gz, i)
        PG = alpha * (Ps[i] @ G_i[:, C])
        M = cp.bmat([[M11, PG], [PG.T, -cp.diag(tau[C])]])
        cons += [(M + M.T) / 2 << -t * np.eye(3 + len(C)), Ps[i] >> t * np.eye(3)]
    status = solve_problem(cp.Problem(cp.Maximize(t), cons))
    if status != "optimal":
        return status, None, None, None
    Pz = _block_diagonal(Ps)
    return status, Pz, np.asarray(tau.value, dtype=float).clip(min=0), float(t.value)
