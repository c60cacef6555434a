"""A scenario made ready to run: its operating point and its stage networks."""

from __future__ import annotations

from dataclasses import dataclass

from ..data.types import Case, Scenario
from ..grid.network import ReducedNetwork, stage_networks
from ..grid.powerflow import OperatingPoint, solve_power_flow


@dataclass(frozen=True)
class PreparedScenario:
    """Operating point solved on the scenario's network, and its reduced stages."""

    scenario: Scenario
    op: OperatingPoint
    stages: tuple[ReducedNetwork, ...]


def prepare(case: Case, scenario: Scenario | str) -> PreparedScenario:
    """Solve the power flow on the scenario's network and reduce every stage.

    Parameters
    ----------
    case : Case
        The case.
    scenario : Scenario or str
        The scenario or its name.

    Returns
    -------
    PreparedScenario
    """
    sc = case.scenario(scenario) if isinstance(scenario, str) else scenario
    spec = case.operating_point(sc.operating_point)
    op = solve_power_flow(case, spec, line_x=sc.line_x, lines_out=sc.lines_out)
    return PreparedScenario(sc, op, stage_networks(case, sc, op.V, spec.line_x))
