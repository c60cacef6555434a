"""The built-in kundur case, Kundur's two-area system (Example 12.6 of Kundur 1994): a real grid of
four 900 MVA units (three flux-decay machines and G3 as the infinite bus), its power flow
against the book's, its design, and one fault with the robust controller."""

import math
from pathlib import Path

import numpy as np
import pytest

import symdfl
from symdfl.grid.network import bus_index, effective_lines, ybus
from symdfl.grid.powerflow import solve_power_flow

CASE = Path(symdfl.__file__).resolve().parent / "data" / "cases" / "kundur.toml"
#: Example 12.6's generation (MW, MVAr on 100 MVA) and terminal voltages (p.u., deg).
BOOK = {"1": (7.00, 1.85, 1.03, 20.2), "2": (7.00, 2.35, 1.01, 10.5),
        "3": (7.19, 1.76, 1.03, -6.8), "4": (7.00, 2.02, 1.01, -17.0)}


@pytest.fixture(scope="module")
def case():
    return symdfl.load_case(CASE)


def test_power_flow_reproduces_the_book(case):
    """Every unit's P and Q within the book's rounding (0.5 MW/MVAr = 0.005 p.u.; G3, the
    infinite bus, is the slack: its P and Q are results) and the terminal angles within 0.1 deg
    (the book rounds the magnitudes to 0.01 p.u. and the angles to 0.1 deg)."""
    op = solve_power_flow(case, case.operating_point("base"))
    V = op.V
    S = V * np.conj(ybus(case, effective_lines(case)) @ V)      # no load on the generator buses
    idx = bus_index(case)
    for bus, (P, Q, Vm, ang) in BOOK.items():
        i = idx[bus]
        assert abs(S[i].real - P) < 5e-3 and abs(S[i].imag - Q) < 5e-3, (bus, S[i])
        assert abs(abs(V[i]) - Vm) < 1e-9
        assert abs(math.degrees(np.angle(V[i])) - ang) < 0.1, (bus, np.angle(V[i]))


def test_design_and_a_fault(case):
    """The generated design is solvable for the three machines, and the robust controller
    survives the tie-line fault at bus 9 that the conventional AVR + PSS does not."""
    res = symdfl.design(case)
    assert res.solved
    robust = symdfl.simulate(case, "tie_8_9", "robust")
    assert robust.stable, robust.reason
    assert not symdfl.simulate(case, "tie_8_9", "avr_pss").stable
