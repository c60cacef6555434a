"""The proof file of a DFL certified CCT (format ``symdfl-cct-dfl-v1``, issue 15): what the
producer proved — every piece of fault durations with the sets recorded at its checkpoints
(:class:`.clearing.FaultProof`), the terminal region, the operating point's ball and the
method's settings — for the independent checker (:mod:`.dflcheck`) to re-verify.
"""

from __future__ import annotations

import hashlib
import math
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..data.load import case_file
from ..data.types import Case
from ..errors import DataError
from .interval import PREC_BITS
from .terminal import TerminalRegion

#: The format this module writes.
FORMAT = "symdfl-cct-dfl-v1"


def exact_cct(d_start: float, pieces: list) -> tuple[float, Fraction]:
    """(the certified CCT to 1 ms, the upper end U of the durations) of consecutive pieces
    [d, d + w] from ``d_start``: ⌊U − d_start⌋ to 1 ms, in exact arithmetic (what the checker
    computes).

    Parameters
    ----------
    d_start : float
        The first piece's start (s).
    pieces : list of (float, float)
        (d, w) of each piece proved, in order.
    """
    hi = Fraction(d_start)
    for d, w in pieces:
        hi = max(hi, Fraction(d) + Fraction(w))
    return float(Fraction(math.floor((hi - Fraction(d_start)) * 1000), 1000)), hi


def dfl_proof(case: Case, scenario: str, controller: str, K: np.ndarray, region: TerminalRegion,
              x0: np.ndarray, method: dict, pieces: list, reason: str) -> dict:
    """The proof file's content.

    Parameters
    ----------
    case : Case
        The case (read from a file: the proof names it and its sha256).
    scenario, controller : str
        What was proved.
    K : ndarray
        The gains (n x 3).
    region : TerminalRegion
        The final network's certified terminal region.
    x0 : ndarray
        The centre of the operating point's ball.
    method : dict
        ``h``, ``h_switch``, ``check_every``, ``r0``, ``d_start`` (s).
    pieces : list of (float, float, tuple)
        (d, w, checkpoints) of every piece proved, in order.
    reason : str
        Why the producer stopped.
    """
    path = case_file(case)
    if path is None:
        raise DataError(f"{case.source}: a proof names its case file, and this case was not read "
                        f"from one")
    cct, hi = exact_cct(method["d_start"], [(d, w) for d, w, _ in pieces])
    return {"format": FORMAT, "precision_bits": PREC_BITS,
            "case": {"file": Path(path).name,
                     "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()},
            "scenario": scenario, "controller": controller, "K": np.asarray(K, float).tolist(),
            "Td0_uncertainty": 0.0, "method": dict(method),
            "operating_point": {"x0": np.asarray(x0, float).tolist()},
            "terminal": {"stage": "open" if case.scenario(scenario).fault.t_reclose is None
                         else "reclosed", "x_star": region.x_star.tolist(),
                         "P": region.P.tolist(), "c": region.c, "q": region.q},
            "pieces": [{"d": d, "w": w, "checkpoints": list(cps)} for d, w, cps in pieces],
            "claim": {"certified_cct_s": cct, "durations_s": [method["d_start"], float(hi)],
                      "reason": reason}}
