"""The IEEE 39-bus case against its published power-flow solution (MATPOWER case39)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from symdfl.data.load import load_case, loads_case
from symdfl.errors import DataError
from symdfl.grid.network import bus_index, ybus
from symdfl.grid.powerflow import solve_power_flow

ROOT = Path(__file__).resolve().parents[1]


def _tables():
    spec = importlib.util.spec_from_file_location("make_ieee39", ROOT / "examples" / "make_ieee39_case.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def ieee39():
    c = load_case("ieee39")
    return c, solve_power_flow(c, c.operating_points[0])


def test_case_file_is_the_transcribed_tables():
    """The shipped TOML is what the transcription script writes (nothing edited by hand)."""
    mod = _tables()
    text = (ROOT / "symdfl" / "data" / "cases" / "ieee39.toml").read_text()
    assert mod.render(mod.design_section()) == text


def test_published_power_flow_reproduced(ieee39):
    """Every bus: |V| to 1e-7 p.u. and the angle to 1e-5 deg of the published solution (printed
    to 1e-7 .. 1e-8 p.u. and 1e-6 .. 1e-7 deg; the slack's Pg = 677.871 MW printed to 1 kW
    leaves ~1e-5 deg of freedom); the infinite bus injects the published 1000 MW, 78.4674 MVAr."""
    c, op = ieee39
    mod = _tables()
    idx = bus_index(c)
    for b, (_pd, _qd, Vm, Va) in mod.BUS.items():
        V = op.V[idx[str(b)]]
        assert abs(abs(V) - Vm) < 1e-7, b
        assert abs(np.degrees(np.angle(V)) - Va) < 1e-5, b
    S = op.V * np.conj(ybus(c, c.lines) @ op.V)
    k = idx["39"]
    gen39 = S[k] + complex(c.buses[k].load_p, c.buses[k].load_q)
    assert abs(gen39.real - 10.0) < 1e-5 and abs(gen39.imag - 0.784674) < 1e-5


def test_scenarios_cover_both_ends_of_every_line():
    c = load_case("ieee39")
    lines = [ln.name for ln in c.lines if ln.tap == 1.0 and ln.name.startswith("L")]
    assert len(lines) == 34
    faulted = {sc.fault.line for sc in c.scenarios}
    assert faulted == set(lines) - {"L16-19"}          # L16-19 islands buses 19, 20, 33, 34
    locs = sorted(sc.fault.location for sc in c.scenarios if sc.fault.line == "L1-2")
    assert locs == [0.01, 0.99]


def test_tap_admittance_matches_ideal_transformer_in_series():
    """A tap t at the from end equals an ideal t:1 transformer feeding the series branch: the
    currents into both ends, computed from first principles, equal Y_bus @ V."""
    c = load_case("ieee39")
    ln = next(x for x in c.lines if x.name == "T2-30")
    Y = ybus(c, (ln,))
    idx = bus_index(c)
    i, j = idx["2"], idx["30"]
    V = np.zeros(len(idx), complex)
    V[i], V[j] = 1.02 * np.exp(0.1j), 0.97 * np.exp(-0.2j)
    y, t = 1 / complex(ln.r, ln.x), ln.tap
    I_series = y * (V[i] / t - V[j])            # current on the secondary side
    I = Y @ V
    assert abs(I[i] - I_series / t) < 1e-12 and abs(I[j] + I_series) < 1e-12


def _with_scenario(fault: str) -> str:
    text = (ROOT / "symdfl" / "data" / "cases" / "wscc9.toml").read_text()
    return text + f'\n[[scenario]]\nname = "bad"\noperating_point = "base"\nfault = {fault}\nt_end = 1.0\n'


def test_islanding_scenario_is_rejected():
    with pytest.raises(DataError, match=r"scenario \(bad\)\.fault\.line: opening line 'T3-9' "
                                        r"islands buses 3 \(machines G3\)"):
        loads_case(_with_scenario('{ line = "T3-9", location = 0.5, t_fault = 0.1, t_open = 0.2 }'))


def test_fault_inside_tapped_branch_is_rejected():
    text = (ROOT / "symdfl" / "data" / "cases" / "wscc9.toml").read_text().replace(
        'x = 0.0576\n', 'x = 0.0576\ntap = 1.05\n', 1)
    text += ('\n[[line]]\nname = "T1-4b"\nfrom = "1"\nto = "4"\nx = 0.0576\ntap = 1.05\n'
             '[[scenario]]\nname = "bad"\noperating_point = "base"\n'
             'fault = { line = "T1-4b", location = 0.5, t_fault = 0.1, t_open = 0.2 }\nt_end = 1.0\n')
    with pytest.raises(DataError, match=r"fault\.location: a fault inside line 'T1-4b' is not "
                                        r"defined: it is a transformer \(tap"):
        loads_case(text)


@pytest.mark.parametrize("controller", ["robust", "avr_pss"])
def test_ten_second_fault_run_matches_reference(controller):
    """The 39-bus 10 s run (9 machines, fault near bus 16 on L16-17) against the numpy + Radau
    reference: delta within 1e-6 rad (measured 1.5e-7 robust, by Rodas4 since it is stiff for
    RK4 (2.1e-8 with RK4 at 79 us steps); 6.8e-7 AVR + PSS, by RK4; with two located limiter
    switches per step the AVR + PSS run was 3.8e-5)."""
    from symdfl.sim.reference import reference_run
    from symdfl.control.controllers import controller_gains
    from symdfl.grid.stages import prepare
    from symdfl.sim.simulate import simulate
    c = load_case("ieee39")
    prep = prepare(c, "L16-17@16")
    tr = simulate(c, "L16-17@16", controller, prepared=prep)
    assert tr.stable
    X = reference_run(c, prep, controller, controller_gains(c, controller), tr.v0, tr.t)
    assert np.abs(X[:, :c.n] - tr.delta).max() < 1e-6
