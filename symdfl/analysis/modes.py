"""Small-signal analysis: eigenvalues, damping and frequencies of the closed loop.

The closed-loop right-hand side that the simulator integrates (plant with saturation,
controller, limiter inactive at the operating point) is linearized by CasADi's Jacobian at
the pre-fault operating point (:func:`symdfl.control.controllers.linearize`); a classical
machine's constant E'_q is left out of the state.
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
    # a classical machine's E'_q is a constant, not a state: its (zero) row and column go
    n = case.n
    keep = [k for k in range(A.shape[0]) if not (2 * n <= k < 3 * n and case.classical[k - 2 * n])]
    ev = np.linalg.eigvals(A[np.ix_(keep, keep)])
    out = []
    for z in sorted(ev, key=lambda z: (-z.real / max(abs(z), 1e-300), abs(z))):
        mag = abs(z)
        out.append({"re": float(z.real), "im": float(z.imag),
                    "damping": float(-z.real / mag) if mag > 1e-12 else None,
                    "freq_hz": float(abs(z.imag) / (2 * np.pi))})
    return out
