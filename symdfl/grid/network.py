"""Network: bus admittance matrices, fault stages and Kron reduction.

The reduced network keeps one node per machine (its internal EMF node behind
``x'_d``) and the infinite bus as the last node, as in the paper's sums
(6)-(9), which run over all internal nodes, the infinite bus included.
``Y_red = G + jB``; the paper's lossless network has ``G = 0``.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, replace

import numpy as np

from ..data.types import Case, Line, Scenario
from ..errors import DataError, NetworkError

#: A reduced network whose eliminated block has a reciprocal condition number
#: below this is treated as singular (an isolated bus, a floating sub-network).
RCOND_MIN = 1e-12


@dataclass(frozen=True, slots=True)
class ReducedNetwork:
    """Kron-reduced network of one stage.

    Attributes
    ----------
    name : str
        Stage name (``prefault``, ``fault``, ``open``, ``reclosed``).
    t_start : float
        Time (s) at which the stage begins.
    G, B : ndarray, shape (n+1, n+1)
        Real and imaginary parts of the reduced admittance (p.u.); rows and
        columns in machine order, then the infinite bus.
    """

    name: str
    t_start: float
    G: np.ndarray
    B: np.ndarray

    @property
    def lossless(self) -> bool:
        return bool(np.all(self.G == 0.0))


def effective_lines(case: Case, line_x: tuple[tuple[str, float], ...] = (),
                    lines_out: tuple[str, ...] = ()) -> tuple[Line, ...]:
    """The case's lines with reactance overrides applied and ``lines_out`` removed.

    Parameters
    ----------
    case : Case
        The case.
    line_x : tuple of (str, float)
        Reactance overrides.
    lines_out : tuple of str
        Lines out of service.
    """
    over = dict(line_x)
    out = set(lines_out)
    return tuple(replace(ln, x=over.get(ln.name, ln.x)) for ln in case.lines if ln.name not in out)


def bus_index(case: Case) -> dict[str, int]:
    """Bus id -> row of the bus admittance matrix (case order).

    Parameters
    ----------
    case : Case
        The case.
    """
    return {b.id: k for k, b in enumerate(case.buses)}


def ybus(case: Case, lines: tuple[Line, ...], shunts: dict[str, complex] | None = None) -> np.ndarray:
    """Bus admittance matrix (complex, bus order of the case), pi-model lines; a tap t
    (ideal transformer t:1 at the ``from`` end) gives Y_ff = (y + jb/2)/t^2, Y_ft = Y_tf = -y/t;
    with a phase shift θ, a = t e^{jθ}: Y_ft = -y/conj(a), Y_tf = -y/a.  Bus shunts gs + j bs
    are added on the diagonal.

    Parameters
    ----------
    case : Case
        The case (its buses).
    lines : tuple of Line
        The lines in service.
    shunts : dict, optional
        Shunt admittance per bus id (loads as impedances, faults).
    """
    idx = bus_index(case)
    Y = np.zeros((len(idx), len(idx)), dtype=complex)
    for ln in lines:
        i, j = idx[ln.from_bus], idx[ln.to_bus]
        y = 1.0 / complex(ln.r, ln.x)
        ysh = 0.5j * ln.b
        t = ln.tap
        Y[i, i] += (y + ysh) / t ** 2
        Y[j, j] += y + ysh
        if ln.shift == 0.0:
            Y[i, j] -= y / t
            Y[j, i] -= y / t
        else:                              # complex ratio a = t e^{j shift}
            a = t * complex(math.cos(ln.shift), math.sin(ln.shift))
            Y[i, j] -= y / a.conjugate()
            Y[j, i] -= y / a
    for b in case.buses:                   # bus shunts (reactors, capacitor banks)
        if b.gs or b.bs:
            Y[idx[b.id], idx[b.id]] += complex(b.gs, b.bs)
    for bus, y in (shunts or {}).items():
        Y[idx[bus], idx[bus]] += y
    return Y


def kron_reduce(Y: np.ndarray, keep: list[int], *, what: str = "network") -> np.ndarray:
    """Eliminate every node not in ``keep``: ``Y_kk - Y_ke Y_ee^{-1} Y_ek``.

    Raises
    ------
    NetworkError
        The eliminated block is singular (an isolated bus or floating island).

    Parameters
    ----------
    Y : ndarray
        The admittance matrix.
    keep : list of int
        The nodes kept.
    what : str
        What the network is (errors name it).
    """
    n = Y.shape[0]
    elim = [k for k in range(n) if k not in set(keep)]
    Ykk = Y[np.ix_(keep, keep)]
    if not elim:
        return Ykk.copy()
    Yee = Y[np.ix_(elim, elim)]
    if np.linalg.cond(Yee) > 1.0 / RCOND_MIN:
        raise NetworkError(f"{what}: cannot Kron-reduce, the block of eliminated buses is "
                           f"singular (an isolated bus or an island without machines)")
    return Ykk - Y[np.ix_(keep, elim)] @ np.linalg.solve(Yee, Y[np.ix_(elim, keep)])


def internal_node_network(case: Case, lines: tuple[Line, ...], shunts: dict[str, complex],
                          grounded: set[str]) -> tuple[np.ndarray, list[int]]:
    """The bus network with an internal node behind x'_d per machine, grounded buses removed:
    (Y, keep), ``keep`` the positions of the machines' internal nodes and then the infinite
    bus (the nodes a Kron reduction keeps); the other positions are the buses left.

    Parameters
    ----------
    case : Case
        The case.
    lines : tuple of Line
        The lines in service.
    shunts : dict
        Shunt admittance per bus id.
    grounded : set of str
        Buses at zero voltage (a bus fault).
    """
    Yb = ybus(case, lines, shunts)
    nb, n = Yb.shape[0], case.n
    idx = bus_index(case)
    Y = np.zeros((nb + n, nb + n), dtype=complex)
    Y[:nb, :nb] = Yb
    for i, m in enumerate(case.machines):
        y = 1.0 / (1j * m.xd_p)
        a, k = idx[m.bus], nb + i
        Y[a, a] += y
        Y[k, k] += y
        Y[a, k] -= y
        Y[k, a] -= y
    alive = [k for k in range(nb + n) if k >= nb or case.buses[k].id not in grounded]
    pos = {k: p for p, k in enumerate(alive)}
    keep = [pos[nb + i] for i in range(n)] + [pos[idx[case.infinite_bus.bus]]]
    return Y[np.ix_(alive, alive)], keep


def _reduce(case: Case, lines: tuple[Line, ...], shunts: dict[str, complex],
            grounded: set[str], what: str) -> np.ndarray:
    """Full network with internal machine nodes, grounded buses removed, reduced."""
    Y, keep = internal_node_network(case, lines, shunts, grounded)
    return kron_reduce(Y, keep, what=what)


def load_shunts(case: Case, V: np.ndarray) -> dict[str, complex]:
    """Constant-impedance loads ``y = (P - jQ) / |V|^2`` at the power-flow voltages.

    Parameters
    ----------
    case : Case
        The case.
    V : ndarray
        Complex bus voltages of the power flow.
    """
    out = {}
    for k, b in enumerate(case.buses):
        if b.load_p or b.load_q:
            out[b.id] = complex(b.load_p, -b.load_q) / abs(V[k]) ** 2
    return out


def stage_definitions(case: Case, scenario: Scenario, V: np.ndarray,
                      base_line_x: tuple[tuple[str, float], ...] = ()) -> tuple[tuple, ...]:
    """What each stage's network is made of: (name, t_start, lines, shunts, grounded buses).

    Parameters
    ----------
    case, scenario
        The case and one of its scenarios.
    V : ndarray of complex
        Bus voltages of the operating point (for the load admittances).
    base_line_x
        The operating point's reactance overrides (the scenario's own apply on top).

    Returns
    -------
    tuple of (str, float, tuple of Line, dict, set)
        ``prefault`` (t = 0), ``fault`` (t_fault), ``open`` (t_open) and, if the line
        recloses, ``reclosed`` (t_reclose).
    """
    f = scenario.fault
    lx = tuple(base_line_x) + tuple(scenario.line_x)
    lines = effective_lines(case, lx, scenario.lines_out)
    shunts = load_shunts(case, V)
    faulted = next(ln for ln in lines if ln.name == f.line)
    others = tuple(ln for ln in lines if ln.name != f.line)
    lam = f.location
    sh = dict(shunts)
    grounded: set[str] = set()
    z = complex(faulted.r, faulted.x)
    if lam == 0.0:
        grounded.add(faulted.from_bus)
    elif lam == 1.0:
        grounded.add(faulted.to_bus)
    else:
        # line split at the fault point, which is grounded: each segment becomes a shunt
        sh[faulted.from_bus] = sh.get(faulted.from_bus, 0) + 1 / (lam * z) + 0.5j * faulted.b * lam
        sh[faulted.to_bus] = (sh.get(faulted.to_bus, 0) + 1 / ((1 - lam) * z)
                              + 0.5j * faulted.b * (1 - lam))
    if case.infinite_bus.bus in grounded:
        raise DataError(f"{case.source}: scenario ({scenario.name}).fault.location: a fault at "
                        f"the infinite bus {case.infinite_bus.bus!r} is not defined (its voltage "
                        f"is fixed)")
    # a bus fault keeps the faulted line: its far end sees the grounded bus through it
    out = [("prefault", 0.0, lines, shunts, set()),
           ("fault", f.t_fault, lines if grounded else others, sh, grounded),
           ("open", f.t_open, others, shunts, set())]
    if f.t_reclose is not None:
        out.append(("reclosed", f.t_reclose, lines, shunts, set()))
    return tuple(out)


def stage_networks(case: Case, scenario: Scenario, V: np.ndarray,
                   base_line_x: tuple[tuple[str, float], ...] = ()) -> tuple[ReducedNetwork, ...]:
    """Reduced networks of the stages of ``scenario`` (:func:`stage_definitions`).

    Parameters
    ----------
    case, scenario
        The case and one of its scenarios.
    V : ndarray of complex
        Bus voltages of the operating point (for the load admittances).
    base_line_x
        The operating point's reactance overrides (the scenario's own apply on top).

    Returns
    -------
    tuple of ReducedNetwork
        ``prefault`` (t = 0), ``fault`` (t_fault), ``open`` (t_open) and, if the line
        recloses, ``reclosed`` (t_reclose).
    """
    what = f"scenario {scenario.name!r}"
    labels = {"prefault": "pre-fault", "fault": "fault", "open": "line-open"}
    reduced = {}
    stages = []
    for name, t0, lines, shunts, grounded in stage_definitions(case, scenario, V, base_line_x):
        if name == "reclosed":                       # the pre-fault network again
            Y = reduced["prefault"]
        else:
            Y = reduced[name] = _reduce(case, lines, shunts, grounded,
                                        f"{what}, {labels[name]} stage")
        G, B = Y.real.copy(), Y.imag.copy()
        G.setflags(write=False)
        B.setflags(write=False)
        stages.append(ReducedNetwork(name, t0, G, B))
    return tuple(stages)


def prefault_network(case: Case, V: np.ndarray, line_x: tuple[tuple[str, float], ...] = (),
                     lines_out: tuple[str, ...] = ()) -> ReducedNetwork:
    """Reduced network of the intact system (no scenario).

    Parameters
    ----------
    case : Case
        The case.
    V : ndarray
        Complex bus voltages of the power flow (for the load impedances).
    line_x : tuple of (str, float)
        Reactance overrides.
    lines_out : tuple of str
        Lines out of service.

    Returns
    -------
    ReducedNetwork
    """
    lines = effective_lines(case, line_x, lines_out)
    Y = _reduce(case, lines, load_shunts(case, V), set(), "pre-fault network")
    G, B = Y.real.copy(), Y.imag.copy()
    G.setflags(write=False)
    B.setflags(write=False)
    return ReducedNetwork("prefault", 0.0, G, B)
