"""Small-signal analysis: eigenvalues, damping and frequencies of the closed loop.

The closed-loop right-hand side that the simulator integrates (plant with saturation,
controller, limiter inactive at the operating point) is linearized by CasADi's Jacobian at
the pre-fault operating point (:func:`symdfl.control.controllers.linearize`).
"""

from __future__ import annotations

import numpy as np

from ..data.types import Case
from ..control.controllers import linearize


def modes(case: Case, controller: str, *, operating_point: str | None = None, K=None) -> list[dict]:
    """Eigenvalues of the linearized closed loop with damping ratio and frequency, slowest-damped
    first: for each eigenvalue :math:`\\lambda`, damping :math:`-\\mathrm{Re}\\,\\lambda / |\\lambda|`
    and frequency :math:`|\\mathrm{Im}\\,\\lambda| / 2\\pi`.

    Parameters
    ----------
    case : Case
        The case.
    controller : str
        One of :data:`symdfl.control.controllers.CONTROLLERS`.
    operating_point : str, optional
        Default the first.
    K : ndarray, optional
        Gains replacing the controller's own.

    Returns
    -------
    list of dict
        ``{"re", "im", "damping", "freq_hz"}`` per eigenvalue.
    """
    A, _, _ = linearize(case, controller, operating_point=operating_point, K=K)
    ev = np.linalg.eigvals(A)
    out = []
    for z in sorted(ev, key=lambda z: (-z.real / max(abs(z), 1e-300), abs(z))):
        mag = abs(z)
        out.append({"re": float(z.real), "im": float(z.imag),
                    "damping": float(-z.real / mag) if mag > 1e-12 else None,
                    "freq_hz": float(abs(z.imag) / (2 * np.pi))})
    return out
