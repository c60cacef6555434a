"""The power flow against the voltages an imported file stores (issue 16: check the import)."""

from __future__ import annotations

import numpy as np

from ..data.types import Case
from .powerflow import OperatingPoint

#: Above these the solved state is said to differ from the stored one.
VM_TOL = 1e-4
VA_TOL_DEG = 0.01


def compare_stored(case: Case, op: OperatingPoint, stored: dict[str, tuple[float, float]]) -> dict:
    """The worst difference between the solved bus voltages and the stored ones.

    Parameters
    ----------
    case : Case
        The imported case.
    op : OperatingPoint
        Its solved power flow.
    stored : dict
        Bus id -> (|V| in p.u., angle in degrees) as the file stores them.

    Returns
    -------
    dict
        ``vm_pu`` and ``va_deg`` (the worst differences), the buses where they occur, and
        ``within`` (both below :data:`VM_TOL`, :data:`VA_TOL_DEG`).
    """
    vm, va = np.abs(op.V), np.degrees(np.angle(op.V))
    dvm, dva = {}, {}
    for k, b in enumerate(case.buses):
        if b.id in stored:
            m, a = stored[b.id]
            dvm[b.id] = abs(vm[k] - m)
            dva[b.id] = abs((va[k] - a + 180.0) % 360.0 - 180.0)
    bm, ba = max(dvm, key=dvm.get), max(dva, key=dva.get)
    return {"vm_pu": float(dvm[bm]), "vm_bus": bm, "va_deg": float(dva[ba]), "va_bus": ba,
            "within": bool(dvm[bm] <= VM_TOL and dva[ba] <= VA_TOL_DEG),
            "tolerance": {"vm_pu": VM_TOL, "va_deg": VA_TOL_DEG}}
