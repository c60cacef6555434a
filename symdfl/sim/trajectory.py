"""A simulated run and its metrics (numpy only: nothing here needs CasADi)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..data.types import Case

#: Settling: |delta - delta_final| stays below this (deg) from the settling time on.
SETTLE_DEG = 1.0


@dataclass(frozen=True)
class Trajectory:
    """A simulated run; arrays over time (rows) and machines (columns)."""

    case: str
    scenario: str
    controller: str
    t: np.ndarray
    delta: np.ndarray
    omega: np.ndarray
    Eq_p: np.ndarray
    Pe: np.ndarray
    Vt: np.ndarray
    Ef: np.ndarray
    machines: tuple[str, ...]
    stable: bool
    reason: str
    guard_events: int
    t_end: float
    wall_time_s: float
    backend: str
    v0: np.ndarray
    angle_ref: float
    events: tuple[float, ...] = field(default_factory=tuple)
    method: str = "rk4"

    def summary(self, case: Case) -> dict:
        """The JSON summary of ``symdfl simulate --json``.

        Parameters
        ----------
        case : Case
            The case simulated (its E_f limits).

        Returns
        -------
        dict
        """
        deg = np.degrees(self.delta - self.angle_ref)
        dev = np.abs(deg - deg[0])
        dt = np.diff(self.t, append=self.t[-1])
        Efmin = np.array([m.Ef_min for m in case.machines])
        Efmax = np.array([m.Ef_max for m in case.machines])
        at_lim = (np.isclose(self.Ef, Efmin, atol=1e-9) | np.isclose(self.Ef, Efmax, atol=1e-9))
        out = {"scenario": self.scenario, "controller": self.controller, "stable": self.stable,
               "reason": self.reason, "t_end": float(self.t[-1]),
               "max_delta_dev_deg": {m: float(dev[:, i].max()) for i, m in enumerate(self.machines)},
               "settling_time_s": {m: settling_time(self.t, deg[:, i]) if self.stable else None
                                   for i, m in enumerate(self.machines)},
               "Ef_at_limit_s": {m: float((dt * at_lim[:, i]).sum()) for i, m in enumerate(self.machines)},
               "guard_events": self.guard_events, "wall_time_s": self.wall_time_s,
               "backend": self.backend, "integrator": self.method, "steps": int(self.t.size - 1)}
        return out


def settling_time(t: np.ndarray, deg: np.ndarray, band: float = SETTLE_DEG) -> float | None:
    """Last time |delta - delta(t_end)| leaves ``band`` degrees (None if never inside).

    Parameters
    ----------
    t : ndarray
        Sample times (s).
    deg : ndarray
        One machine's angle (deg).
    band : float
        The band (deg).

    Returns
    -------
    float or None
    """
    out = np.flatnonzero(np.abs(deg - deg[-1]) > band)
    if out.size == 0:
        return 0.0
    k = out[-1] + 1
    return float(t[k]) if k < t.size else None
