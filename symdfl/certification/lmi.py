r"""LMI certification of the decentralized Lyapunov function (Theorem 3.1), cvxpy + Clarabel.

The closed loop of the uncertain interconnected model (16) with v_i = -K_i x_i is written
with one scalar input per uncertainty or interconnection *channel* c,

.. math::
    \dot x = A_{cl} x + \sum_c \alpha\, G_c u_c, \qquad u_c^2 \le x^T N_c x,

where ``G_c`` is the channel's L vector (|mu_i|max, |gamma_1ij|max or |gamma_2ij|max along
ΔPe_i), ``alpha`` scales every bound, and ``N_c`` encodes the Assumption:

* uncertainty of machine i: ``u = F_i (E_1i - E_2i K_i) x_i`` with ``F F^T <= I`` (17):
  ``N = (E_1 - E_2 K_i)^T (E_1 - E_2 K_i)`` on block i;
* flux channel (i, j): ``|g_1ij| <= |Δδ_i| + |Δδ_j|``, squared with (a+b)^2 <= 2a^2 + 2b^2:
  ``N = 2 (e_δi e_δi^T + e_δj e_δj^T)``;
* speed channel (i, j) (j = i: the self term): ``|g_2ij| = |ω_j|``: ``N = e_ωj e_ωj^T``.

V = x^T P x decreases along every admissible trajectory if, for multipliers tau_c >= 0
(S-procedure),

.. math::
    M = \begin{bmatrix} A_{cl}^T P + P A_{cl} + \sum_c \tau_c N_c & \alpha P G \\
        \alpha G^T P & -\mathrm{diag}(\tau) \end{bmatrix} \prec 0, \qquad P \succ 0.

P is block diagonal (decentralized, V = Σ x_i^T P_i x_i) or, for comparison, full.

With P block diagonal the LMI separates by machine.  A_cl is block diagonal, each G_c is
nonzero only in the rows of the machine whose equation the channel enters, and every N_c is
a sum of 3 x 3 blocks on single machines (no cross terms: the uncertainty acts on x_i, the flux
channel on δ_i and δ_j separately, the speed channel on ω_j).  Grouping each machine's states
with the inputs of its own channels, M is, up to a permutation, the direct sum of n blocks

.. math::
    M_i = \begin{bmatrix} A_{cl,i}^T P_i + P_i A_{cl,i} + \sum_c \tau_c N_{c,ii}
          & \alpha P_i G_{C_i} \\ \alpha G_{C_i}^T P_i & -\mathrm{diag}(\tau_{C_i})
          \end{bmatrix},

coupled only through the scalars τ_c (a channel's τ appears in the block of the machine it
enters and in the blocks of the machines whose states it measures).  So M ≺ 0 ⇔ every
M_i ≺ 0: the same LMI, solved as n cones of size 3 + 2n instead of one of size 3n + 2n², with
the same optimum (issue 17: "exploit the channel structure").

**Lumped form** (``lumped=True``; :data:`LUMP_ABOVE` machines and up): a machine's flux
channels, and its speed channels, enter one input each, w = Σ_c g_c u_c (g_c the channel's
bound), with one multiplier τ_g and N_g = (Σ_c g_c) Σ_c g_c N_c.  A solution is a solution of
the per-channel LMI with τ_c = τ_g (Σ_k g_k) g_c: by Cauchy–Schwarz
w² ≤ (Σ_c g_c²/τ_c) Σ_c τ_c u_c² = Σ_c τ_c u_c² / τ_g, so the per-channel quadratic form is
at most the lumped one.  The cones are 3 + 3 wide whatever n is; the certificate returned is
the per-channel one (P and those τ_c), checked as any other (and by ``proofcheck.py``).  It
is more conservative: tests and BENCHMARKS.md give α* of both for n ≤ 10.
This is definition version :data:`LMI_VERSION`; ``symdfl/certification/proofcheck.py`` rebuilds the same
blocks from the case file alone and checks them in exact rational arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..control.bounds import case_bounds
from ..control.controllers import check_gains
from ..errors import DataError, SolverError
from ..numerics import largest_true
from ..symbolic.dfl import derive_law, linear_matrices
from ..symbolic.model import machine_params
from .lmiforms import (EIG_MARGIN, SOLVER, ChannelN, dense_N, machine_blocks,
                       machine_channels, solve_full, solve_lumped, solve_separated)

LMI_VERSION = "wgh97-sproc-v1"

#: From this many machines on :func:`alpha_star` and the certification use the lumped form.
LUMP_ABOVE = 11


@dataclass(frozen=True)
class Channel:
    kind: str           # "unc", "flux" or "speed"
    i: int              # machine whose ΔPe-equation the channel enters
    j: int | None       # the other machine (None for "unc")
    bound: float        # |mu|max, |gamma_1ij|max or |gamma_2ij|max

    def label(self, names) -> str:
        """The channel as certificates name it (``flux G1<-G2``).

        Parameters
        ----------
        names : sequence of str
            Machine names.
        """
        return (f"{self.kind} {names[self.i]}" if self.j is None
                else f"{self.kind} {names[self.i]}<-{names[self.j]}")


def channels(case, bounds_list) -> list[Channel]:
    """Every channel of (16) with complete coupling between machines (lossless model).

    Parameters
    ----------
    case : Case
        The case.
    bounds_list : list of Bounds
        Every machine's bounds.
    """
    names = list(case.machine_names)
    out = []
    for i in range(case.n):
        b = bounds_list[i]
        out.append(Channel("unc", i, None, b.mu))
        for j in range(case.n):
            if j != i:
                out.append(Channel("flux", i, j, b.gamma1[names[j]]))
            out.append(Channel("speed", i, j, b.gamma2[names[j]]))
    return out


def blocks(A: np.ndarray, B: np.ndarray, K: np.ndarray, chans: list[Channel]):
    """(A_cl, G, [N_c]) for n machines: A (n,3,3), B (n,3), K (n,3); each N_c a
    :class:`ChannelN` (its blocks on single machines).

    Parameters
    ----------
    A : ndarray
        Linear parts (n, 3, 3).
    B : ndarray
        Input vectors (n, 3).
    K : ndarray
        Gains (n, 3).
    chans : list of Channel
        The channels.
    """
    n = A.shape[0]
    Acl = np.zeros((3 * n, 3 * n))
    for i in range(n):
        Acl[3 * i:3 * i + 3, 3 * i:3 * i + 3] = A[i] - np.outer(B[i], K[i])
    G = np.zeros((3 * n, len(chans)))
    Ns = []
    for c, ch in enumerate(chans):
        G[3 * ch.i + 2, c] = ch.bound
        if ch.kind == "unc":
            C = np.eye(3) + np.outer([0, 0, 1.0], K[ch.i])          # E1 - E2 K
            Ns.append(ChannelN(n, {ch.i: C.T @ C}, "unc"))
        elif ch.kind == "flux":
            e = np.diag([2.0, 0.0, 0.0])
            Ns.append(ChannelN(n, {ch.i: e, ch.j: e.copy()}, "flux"))
        else:
            Ns.append(ChannelN(n, {ch.j: np.diag([0.0, 1.0, 0.0])}, "speed"))
    return Acl, G, Ns


def lmi_matrix(Acl, G, Ns, P, tau, alpha, cols=None):
    """The numeric M of the module docstring (numpy); with ``cols``, one machine's block M_i
    (``Acl``, ``G``, ``Ns`` restricted to its rows, ``cols`` its own channels).

    Parameters
    ----------
    Acl : ndarray
        The closed loop's A_cl (3n x 3n).
    G : ndarray
        The channels' input columns (3n x channels).
    Ns : list of ndarray
        Each channel's N_c (3n x 3n).
    P : ndarray
        The Lyapunov matrix.
    tau : ndarray
        The S-procedure multipliers.
    alpha : float
        The bound factor.
    cols : ndarray, optional
        The channels of one machine's block.
    """
    M11 = Acl.T @ P + P @ Acl + sum(t * dense_N(N) for t, N in zip(tau, Ns, strict=True))
    if cols is not None:
        G, tau = G[:, cols], np.asarray(tau)[cols]
    PG = alpha * P @ G
    return np.block([[M11, PG], [PG.T, -np.diag(tau)]])


@dataclass
class LMIResult:
    feasible: bool
    alpha: float
    margin: float | None         # -lambda_max(M) / max|M| at the solution (scale-free)
    t: float | None
    P: np.ndarray | None
    tau: np.ndarray | None
    status: str


def pow2(x: np.ndarray) -> np.ndarray:
    """The nearest powers of 2 of |x| (scalings that keep a congruence exact).

    Parameters
    ----------
    x : ndarray
        Positive scales.
    """
    return np.exp2(np.round(np.log2(np.maximum(np.abs(x), 1e-300))))


def scaling(Acl: np.ndarray, Ns: list[np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact (power-of-2) scalings that condition the LMI: a state scaling ``d`` (x = d z,
    from balancing each machine's closed-loop block) and a channel scaling ``s`` (= 4^k,
    so that sqrt(s) is exact too).  The scaled LMI is congruent to the original one, so
    definiteness carries over exactly; P = D^-1 P_z D^-1 and tau = tau' / s map back.

    Parameters
    ----------
    Acl : ndarray
        The closed loop's A_cl.
    Ns : list of ndarray
        Each channel's N_c.
    n : int
        Machines.
    """
    d = np.ones(3 * n)
    for i in range(n):
        blk = Acl[3 * i:3 * i + 3, 3 * i:3 * i + 3]
        _, (sc, _) = sla.matrix_balance(blk, permute=False, separate=True)
        d[3 * i:3 * i + 3] = sc
    d = pow2(d)

    def peak(N) -> float:
        if isinstance(N, ChannelN):
            return max(float(np.abs(d[3 * i:3 * i + 3, None] * b * d[None, 3 * i:3 * i + 3]).max())
                       for i, b in N.blocks.items())
        return float(np.abs(d[:, None] * N * d[None, :]).max())
    s = np.array([np.exp2(2 * np.round(np.log2(max(peak(N), 1e-300)) / 2)) for N in Ns])
    return d, s


def solve_lmi(Acl, G, Ns, *, alpha: float, n: int, full_P: bool = False,
              lumped: bool = False) -> LMIResult:
    """Maximize t: M' <= -t I, P_z >= t I, tr P_z + sum tau' = 1 on the scaled LMI.

    The LMI is homogeneous in (P, tau); the equality normalization excludes the trivial
    P = 0, tau = 0 (so that an uncertifiable case has a strictly negative optimum rather
    than a degenerate t = 0) and keeps the problem bounded.  The problem is solved in the
    exactly scaled coordinates of :func:`scaling` (high-gain designs put 8 orders of
    magnitude into M otherwise).  A solution counts when the scaled M' is negative definite
    by more than float rounding (:data:`EIG_MARGIN`); the exact rational check in
    ``proofcheck.py`` is the final judge.  ``margin`` is -lambda_max(M')/max|M'|.

    Raises
    ------
    SolverError
        Clarabel failed or returned a status other than optimal or infeasible.

    Parameters
    ----------
    Acl : ndarray
        The closed loop's A_cl (3n x 3n).
    G : ndarray
        The channels' input columns (3n x channels).
    Ns : list of ndarray
        Each channel's N_c (3n x 3n).
    alpha : float
        The bound factor.
    n : int
        Machines.
    full_P : bool
        A full P instead of block-diagonal.
    lumped : bool
        Solve the lumped form (module docstring; block-diagonal P only).

    Returns
    -------
    LMIResult
    """
    m = len(Ns)
    d, s = scaling(Acl, Ns, n)
    Az = Acl * d[None, :] / d[:, None]                       # D^-1 A D
    Gz = (G / d[:, None]) * np.sqrt(s)[None, :]              # D^-1 G sqrt(s)
    Nz = [N.scaled(d, sc) if isinstance(N, ChannelN) else d[:, None] * N * d[None, :] / sc
          for N, sc in zip(Ns, s, strict=True)]
    solve = solve_full if full_P else (solve_lumped if lumped else solve_separated)
    status, Pz, tz, t_val = solve(Az, Gz, Nz, alpha, n, m)
    if status in ("infeasible", "unbounded"):
        return LMIResult(False, alpha, None, None, None, None, status)
    if lumped and status == "optimal_inaccurate" and Pz is not None:
        pass              # the lumped form's candidate is judged by the check below, as any
    elif status != "optimal":
        raise SolverError(f"LMI: {SOLVER} returned status {status!r} (only 'optimal' is "
                          f"accepted; alpha = {alpha:g})")
    if full_P:
        Ms = [lmi_matrix(Az, Gz, Nz, Pz, tz, alpha)]
    else:
        Ms = [lmi_matrix(*machine_blocks(Az, Gz, Nz, i), Pz[3 * i:3 * i + 3, 3 * i:3 * i + 3],
                         tz, alpha, cols=machine_channels(Gz, i)) for i in range(n)]
    for Mz in Ms:
        if not np.allclose(Mz, Mz.T, rtol=0, atol=1e-9 * np.abs(Mz).max()):
            raise SolverError("LMI: the assembled matrix is not symmetric (a formulation error)")
    lam = max(np.linalg.eigvalsh((Mz + Mz.T) / 2).max() for Mz in Ms)
    scale = max(np.abs(Mz).max() for Mz in Ms)
    margin = float(-lam / scale)
    ok = lam < -EIG_MARGIN * scale and np.linalg.eigvalsh(Pz).min() > 0
    P = Pz / d[:, None] / d[None, :]                          # exact: powers of 2
    return LMIResult(bool(ok), alpha, margin, t_val, P, tz / s, status)


def alpha_star(Acl, G, Ns, *, n: int, full_P: bool = False, rel_tol: float = 1e-3,
               alpha_max: float = 1e3, lumped: bool = False) -> float:
    """Largest alpha with a certificate (bisection; 0 if none even for tiny alpha).  A trial
    the solver cannot settle (status other than optimal, e.g. 'optimal_inaccurate' near the
    boundary) counts as not certified, so the result is a lower bound; at alpha = 1 (the
    certificate itself) such a failure is raised.

    Parameters
    ----------
    Acl, G, Ns
        The LMI's blocks (:func:`certification_data`).
    n : int
        Machines.
    full_P : bool
        A full P instead of block-diagonal.
    rel_tol : float
        Relative width of the final bracket.
    alpha_max : float
        Doubling stops past this.
    lumped : bool
        The lumped form (module docstring).

    Returns
    -------
    float
    """
    def ok(a):
        try:
            return solve_lmi(Acl, G, Ns, alpha=a, n=n, full_P=full_P, lumped=lumped).feasible
        except SolverError:
            if a == 1.0:
                raise
            return False
    return largest_true(ok, up_tries=math.ceil(math.log2(alpha_max)), rel_tol=rel_tol)


def linear_parts(case, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K checked, A, B): the gains and the linear parts (12)-(14) every LMI form starts from,
    after checking that the case has its [design] bounds.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    K : ndarray
        Gains (n x 3).
    """
    if case.design is None:
        raise DataError(f"{case.source}: design: certification needs the [design] bounds")
    K = check_gains(case, K, "gains")
    A, B = linear_matrices(derive_law(case.n), machine_params(case, np.zeros(case.n), saturation=False))
    return K, A, B


def certification_data(case, K: np.ndarray):
    """(A_cl, G, N_c, channels, A, B) for the case's design bounds and the gains K.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    K : ndarray
        Gains (n x 3).

    Returns
    -------
    tuple
    """
    K, A, B = linear_parts(case, K)
    bl = case_bounds(case)
    chans = channels(case, bl)
    Acl, G, Ns = blocks(A, B, K, chans)
    return Acl, G, Ns, chans, A, B
