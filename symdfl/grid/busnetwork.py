"""The stages' networks before the Kron reduction, on one sparsity pattern: what a sparse
linear solve through the network needs (:mod:`symdfl.sim.netsolve`).

The reduced network's machine block is Ŷ = Y_kk − Y_ke Y_ee⁻¹ Y_ek (:mod:`.network`): k the
machines' internal nodes (Y_kk = diag y_i, y_i = 1/(j x'_d,i)), e the buses (Y_ee the bus
admittance matrix with the loads as impedances, the fault's shunts, and each y_i added at its
machine's bus; Y_ke = −y_i at (i, bus of i)).  Ŷ is dense; Y_ee is as sparse as the grid.
The infinite bus (fixed voltage) is kept by the reduction, so it is not in e; a bus grounded
by a fault is not either: it stays in the pattern with an identity row and column (its
voltage decoupled).  The pattern holds every line of the case (out of service or not) and the
diagonal, so every stage and every scenario of a case share it, and with it the generated
code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.types import Case, Scenario
from .network import bus_index, internal_node_network, stage_definitions


@dataclass(frozen=True)
class BusNetworks:
    """The unreduced networks of a scenario's stages on one pattern (module docstring).

    Attributes
    ----------
    buses : tuple of str
        The buses e, in order (every bus but the infinite bus).
    rows, cols : ndarray of int
        The pattern of Y_ee (its diagonal included), column-major.
    values : ndarray of complex, shape (stages, nnz)
        Y_ee's entries on the pattern, per stage.
    machine_bus : ndarray of int
        Each machine's bus, as a position in ``buses``.
    y_machine : ndarray of complex
        y_i = 1/(j x'_d,i) (Y_kk).
    y_coupling : ndarray of complex, shape (stages, n)
        −Y_ke: y_i, or 0 in a stage whose fault grounds the machine's bus.
    """

    buses: tuple[str, ...]
    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    machine_bus: np.ndarray
    y_machine: np.ndarray
    y_coupling: np.ndarray

    @property
    def pattern(self) -> tuple:
        """What the generated code depends on: (buses, rows, cols, machine_bus) as a hashable
        tuple of ints."""
        return (len(self.buses), tuple(map(int, self.rows)), tuple(map(int, self.cols)),
                tuple(map(int, self.machine_bus)))

    def dense(self, stage: int) -> np.ndarray:
        """Y_ee of one stage as a dense matrix (for tests and checks).

        Parameters
        ----------
        stage : int
            The stage's index.
        """
        Y = np.zeros((len(self.buses),) * 2, dtype=complex)
        Y[self.rows, self.cols] = self.values[stage]
        return Y


def bus_networks(case: Case, scenario: Scenario, V: np.ndarray,
                 base_line_x: tuple[tuple[str, float], ...] = ()) -> BusNetworks:
    """The stages of ``scenario`` before reduction (module docstring); the same stages as
    :func:`.network.stage_networks`, from the same definitions.

    Parameters
    ----------
    case, scenario
        The case and one of its scenarios.
    V : ndarray of complex
        Bus voltages of the operating point (for the load admittances).
    base_line_x
        The operating point's reactance overrides.

    Returns
    -------
    BusNetworks
    """
    idx = bus_index(case)
    inf = idx[case.infinite_bus.bus]
    buses = [b.id for b in case.buses if idx[b.id] != inf]
    pos = {b: k for k, b in enumerate(buses)}
    nb = len(case.buses)
    y = np.array([1.0 / (1j * m.xd_p) for m in case.machines])
    mats, coupling = [], []
    for _, _, lines, shunts, grounded in stage_definitions(case, scenario, V, base_line_x):
        Y, _ = internal_node_network(case, lines, shunts, grounded)
        coupling.append(np.where([m.bus in grounded for m in case.machines], 0.0, y))
        alive = [k for k in range(nb) if case.buses[k].id not in grounded]   # Y's bus order
        E = np.eye(len(buses), dtype=complex)                                 # grounded: identity
        at = [pos[case.buses[k].id] for k in alive if k != inf]
        bus_rows = [r for r, k in enumerate(alive) if k != inf]
        E[np.ix_(at, at)] = Y[np.ix_(bus_rows, bus_rows)]
        mats.append(E)
    mask = np.eye(len(buses), dtype=bool)
    for E in mats:
        mask |= E != 0
    for ln in case.lines:              # every line of the case, in service or not: one pattern
        if ln.from_bus in pos and ln.to_bus in pos:           # per case, whatever the scenario
            a, b = pos[ln.from_bus], pos[ln.to_bus]
            mask[a, b] = mask[b, a] = True
    cols, rows = np.nonzero(mask.T)                                           # column-major
    values = np.array([E[rows, cols] for E in mats])
    machine_bus = np.array([pos[m.bus] for m in case.machines], dtype=int)
    y_coupling = np.array(coupling)
    for arr in (rows, cols, values, machine_bus, y, y_coupling):
        arr.setflags(write=False)
    return BusNetworks(tuple(buses), rows, cols, values, machine_bus, y, y_coupling)


def sparse_values(net: BusNetworks, stage: int) -> np.ndarray:
    """One stage's values as the sparse solve takes them after the loop's parameters
    (:func:`symdfl.sim.netsolve.sparse_network_solver`): [Re, Im of Y_ee on the pattern;
    Re, Im of y (Y_kk); Re, Im of the couplings -Y_ke].

    Parameters
    ----------
    net : BusNetworks
        The scenario's networks.
    stage : int
        The stage's index.
    """
    v, yc = net.values[stage], net.y_coupling[stage]
    return np.concatenate([v.real, v.imag, net.y_machine.real, net.y_machine.imag,
                           yc.real, yc.imag])
