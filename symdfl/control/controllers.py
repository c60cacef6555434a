"""The controller registry: names, compiled kinds, gains, and which controllers a case supports.

``robust``: the derived DFL law (15) with the gains symdfl designs (:mod:`.robust`);
``paper``: the same law with the printed gains; ``none``: constant E_f = E_f0; ``lqr``: the
linear baseline E_f = E_f0 - K z (:mod:`.lqr`, no DFL law); ``avr``: a static exciter with a
high-gain AVR on V_t; ``avr_pss``: the same with a speed-input PSS (:mod:`.exciter`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..data.types import Case
from ..errors import DataError
from ..options import DEFAULT_OPTIONS
from .exciter import exciter_table
from .loop import design_point, linearize_loop, loop_parameters
from .lqr import lqr_gains
from .robust import robust_gains

#: Every controller, in report order.
CONTROLLERS = ("robust", "paper", "none", "lqr", "avr", "avr_pss")
#: The compiled closed-loop kind of each controller (:func:`symdfl.symbolic.closedloop.closed_loop`).
KIND = {"robust": "dfl", "paper": "dfl", "none": "const", "lqr": "lin", "avr": "avr",
        "avr_pss": "pss"}
#: Controllers that take gains K (the others have none).
WITH_GAINS = ("robust", "paper", "lqr")


def check_controller(controller: str) -> str:
    """``controller`` if it is known; DataError naming the known ones otherwise.

    Parameters
    ----------
    controller : str
        A controller name.

    Returns
    -------
    str
    """
    if controller not in CONTROLLERS:
        raise DataError(f"controller: unknown controller {controller!r} "
                        f"(choose from {', '.join(CONTROLLERS)})")
    return controller


def check_gains(case: Case, K, where: str = "K") -> np.ndarray:
    """K as a finite n x 3 float array, or DataError naming ``where``.

    Parameters
    ----------
    case : Case
        The case (its n).
    K : array_like
        Gains [k_delta, k_omega, k_Pe] per machine.
    where : str
        What the error names (a file and field, or ``K``).

    Returns
    -------
    ndarray
    """
    try:
        A = np.array(K, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: expected a finite {case.n} x 3 matrix ({exc})") from None
    if A.shape != (case.n, 3) or not np.all(np.isfinite(A)):
        raise DataError(f"{where}: expected a finite {case.n} x 3 matrix, got shape {A.shape}"
                        + ("" if A.shape != (case.n, 3) else " with non-finite entries"))
    return A


def controller_gains(case: Case, controller: str, K: np.ndarray | None = None) -> np.ndarray:
    """K (n x 3) of a controller: ``K`` if given, else the printed gains (``paper``), the robust
    design (``robust``), the LQR baseline (``lqr``), or zeros (the others, unused).

    Parameters
    ----------
    case : Case
        The case.
    controller : str
        One of :data:`CONTROLLERS`.
    K : ndarray, optional
        Gains that replace the controller's own (checked).

    Returns
    -------
    ndarray
        A new array (the caller may change it).
    """
    if K is not None:
        return check_gains(case, K)
    if controller == "paper":
        if case.paper_gains is None:
            raise DataError(f"{case.source}: paper_gains: controller 'paper' needs a "
                            f"[paper_gains] table in the case")
        return np.array(case.paper_gains, dtype=float)
    if controller == "robust":
        return robust_gains(case).copy()
    if controller == "lqr":
        return lqr_gains(case).copy()
    return np.zeros((case.n, 3))


def resolve_gains(case: Case, gains: str) -> tuple[str, np.ndarray]:
    """(source label, K) for ``designed``, ``paper``, ``paper-alt`` (the case's other reading of
    the printed gains) or a JSON file ``{"K": [[...], ...]}``.

    Parameters
    ----------
    case : Case
        The case.
    gains : str
        The gains' name or file.

    Returns
    -------
    (label, K) : tuple
    """
    if gains == "designed":
        return "designed", controller_gains(case, "robust")
    if gains == "paper":
        return "paper", controller_gains(case, "paper")
    if gains == "paper-alt":
        if case.paper_gains_alt is None:
            raise DataError(f"{case.source}: paper_gains_alt: the case has no alternative reading")
        return "paper-alt", np.array(case.paper_gains_alt, dtype=float)
    p = Path(gains)
    if not p.is_file():
        raise DataError(f"gains: {gains!r} is neither 'designed', 'paper', 'paper-alt' nor a JSON file")
    try:
        K = json.loads(p.read_text())["K"]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: K: expected {{\"K\": [[k_delta, k_omega, k_Pe], ...]}} ({exc})") from None
    return str(p), check_gains(case, K, f"{p}: K")


def applicable_controllers(case: Case) -> list[str]:
    """Every controller the case has data for (``paper`` needs printed gains, ``robust`` and
    ``lqr`` a [design] section).

    Parameters
    ----------
    case : Case
        The case.

    Returns
    -------
    list of str
    """
    return [c for c in CONTROLLERS if not (c == "paper" and case.paper_gains is None)
            and not (c in ("robust", "lqr") and case.design is None)]


def closed_loop_parameters(case: Case, op, prefault, controller: str, *, K=None,
                           saturation: bool = True, Td0_scale=1.0, sx_max_n: int = 12,
                           iq_guard: float = DEFAULT_OPTIONS.iq_guard):
    """(K, the Layout fields but the network, x0, v0) of a controller's loop at an operating
    point (:func:`symdfl.control.loop.loop_parameters` with the controller's gains and table).

    Parameters
    ----------
    case : Case
        The case.
    op : OperatingPoint
        The operating point.
    prefault : ReducedNetwork
        The pre-fault network.
    controller : str
        One of :data:`CONTROLLERS`.
    K : ndarray, optional
        Gains replacing the controller's own.
    saturation : bool
        Saturation in the plant.
    Td0_scale : float or ndarray
        Plant T'd0 scale.
    sx_max_n : int
        SX expansion limit for the law's v0 evaluation.
    iq_guard : float
        The DFL law's guard on |I_q| (p.u.): below it at the operating point the law is refused.

    Returns
    -------
    (K, common, x0, v0) : tuple
    """
    Kc = controller_gains(case, controller, K)
    common, x0, v0 = loop_parameters(case, op, prefault, KIND[controller], Kc,
                                     exciter_table(case, op, controller), saturation=saturation,
                                     Td0_scale=Td0_scale, sx_max_n=sx_max_n, iq_guard=iq_guard)
    return Kc, common, x0, v0


def linearize(case: Case, controller: str, *, operating_point: str | None = None, K=None):
    """(A, x0, p): the Jacobian of a controller's closed loop at an operating point.

    Parameters
    ----------
    case : Case
        The case.
    controller : str
        One of :data:`CONTROLLERS`.
    operating_point : str, optional
        Default the first.
    K : ndarray, optional
        Gains replacing the controller's own.

    Returns
    -------
    (A, x0, p) : tuple
    """
    check_controller(controller)
    spec, op, net = design_point(case, operating_point)
    Kc = controller_gains(case, controller, K)
    return linearize_loop(case, spec, op, net, KIND[controller], Kc,
                          exciter_table(case, op, controller))
