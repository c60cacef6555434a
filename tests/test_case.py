"""Case-file validation: every error names the file and field and says what is wrong."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from symdfl.data.load import load_case, loads_case
from symdfl.errors import DataError

BASE = (Path(__file__).resolve().parents[1] / "symdfl" / "data" / "cases" / "wang1997.toml").read_text()


def edited(old: str, new: str, count: int = 1) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, count)


def test_builtin_case_loads(case):
    assert case.machine_names == ("G1", "G2")
    assert len(case.operating_points) == 4
    names = {s.name for s in case.scenarios}
    assert {"case1", "case2", "case3_l005", "case3_l050", "case3_l095", "case4"} <= names
    assert {n + "_single" for n in ("case1", "case2", "case3_l005", "case4")} <= names
    assert case.paper_gains == ((-40.19, -13.24, 84.58), (-31.07, -12.71, 77.89))


BAD = [
    ("unknown bus", ('from = "T1"', 'from = "T9"'), r"line\[0\] \(T1-B1\)\.from: unknown bus 'T9'"),
    ("duplicate bus", ('id = "T2"', 'id = "T1"'), r"bus: duplicate name 'T1'"),
    ("duplicate line", ('name = "L12b"', 'name = "L12a"'), r"line: duplicate name 'L12a'"),
    ("duplicate machine", ('name = "G2"', 'name = "G1"'), r"machine: duplicate name 'G1'"),
    ("machine without bus", ('bus = "T1"\n', ''), r"machine\[0\] \(G1\)\.bus: machine has no terminal bus"),
    ("machine on unknown bus", ('bus = "T1"\n', 'bus = "X"\n'), r"machine\[0\] \(G1\)\.bus: unknown bus 'X'"),
    ("tiny reactance", ('x = 0.53', 'x = -1e-9'), r"line\[4\] \(L13\)\.x: \|x\| must be in \[1e-05, 100\] p\.u\. \(x < 0 is a series capacitor\), got -1e-09"),
    ("zero reactance", ('x = 0.129', 'x = 0.0'), r"line\[0\] \(T1-B1\)\.x: \|x\| must be in \[1e-05, 100\]"),
    ("negative xd_p", ('xd_p = 0.257', 'xd_p = -0.257'), r"machine\[0\] \(G1\)\.xd_p: must be > 0"),
    ("fault location > 1", ('location = 0.2,', 'location = 1.2,'),
     r"scenario\[0\] \(case1\)\.fault\.location: fault location must be in \[0, 1\], got 1.2"),
    ("fault location < 0", ('location = 0.2,', 'location = -0.1,'), r"fault location must be in \[0, 1\]"),
    ("fault on missing line", ('line = "L12a", location = 0.2', 'line = "L99", location = 0.2'),
     r"scenario\[0\] \(case1\)\.fault\.line: fault on a line that does not exist: 'L99'"),
    ("open before fault", ('t_fault = 0.1, t_open = 0.25', 't_fault = 0.3, t_open = 0.25'),
     r"fault\.t_open: events out of order: t_open = 0.25 must be after t_fault = 0.3"),
    ("reclose before open", ('t_open = 0.25, t_reclose = 1.0', 't_open = 0.25, t_reclose = 0.2'),
     r"fault\.t_reclose: events out of order"),
    ("end before reclose", ('t_end = 5.0', 't_end = 0.5'), r"scenario\[0\] \(case1\)\.t_end: events out of order"),
    ("missing field", ('H = 4.0\n', ''), r"machine\[0\] \(G1\)\.H: required field is missing"),
    ("wrong type", ('H = 4.0', 'H = "four"'), r"machine\[0\] \(G1\)\.H: expected a finite number, got 'four'"),
    ("unknown field", ('H = 4.0', 'H = 4.0\nHH = 1'), r"machine\[0\] \(G1\): unknown field\(s\) HH"),
    ("unknown operating point", ('operating_point = "case2"', 'operating_point = "caseX"'),
     r"scenario\[1\] \(case2\)\.operating_point: no operating point named 'caseX'"),
    ("line_x unknown line", ('line_x = { L12a = 1.4,', 'line_x = { L77 = 1.4,'), r"line_x\.L77: no line named 'L77'"),
    ("Pm for unknown machine", ('Pm = { G1 = 1.1, G2 = 1.0 }', 'Pm = { G1 = 1.1, G2 = 1.0, G7 = 1 }'),
     r"operating_point\[0\] \(case1\)\.Pm: unknown field\(s\) G7"),
    ("bad paper gains", ('G1 = [-40.19, -13.24, 84.58]', 'G1 = [-40.19, -13.24]'),
     r"paper_gains\.G1: expected \[k_delta, k_omega, k_Pe\]"),
    ("non-positive tap", ('x = 0.53', 'x = 0.53\ntap = 0.0'), r"line\[4\] \(L13\)\.tap: must be > 0, got 0.0"),
    ("negative AVR gain", ('Ef_ceiling_factor = 5.0', 'Ef_ceiling_factor = 5.0\n[design.avr]\nK_A = -5'),
     r"design\.avr\.K_A: must be > 0, got -5.0"),
    ("unknown AVR field", ('Ef_ceiling_factor = 5.0', 'Ef_ceiling_factor = 5.0\n[design.avr]\nKA = 200'),
     r"design\.avr: unknown field\(s\) KA"),
    ("zero PSS damping target", ('Ef_ceiling_factor = 5.0', 'Ef_ceiling_factor = 5.0\n[design.pss]\nzeta = 0'),
     r"design\.pss\.zeta: must be > 0, got 0.0"),
    ("non-positive PSS T2", ('Ef_ceiling_factor = 5.0', 'Ef_ceiling_factor = 5.0\n[design.pss]\nT2 = -0.05'),
     r"design\.pss\.T2: must be > 0"),
]


@pytest.mark.parametrize("old_new, pattern", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_validation_errors(old_new, pattern):
    text = edited(*old_new)
    with pytest.raises(DataError, match=pattern) as exc:
        loads_case(text, "case.toml")
    assert str(exc.value).startswith("case.toml: ")
    assert "\n" not in str(exc.value)


def test_island_without_infinite_bus():
    text = BASE + '\n[[bus]]\nid = "B9"\n[[bus]]\nid = "B10"\n[[line]]\nname = "L910"\nfrom = "B9"\nto = "B10"\nx = 0.1\n'
    with pytest.raises(DataError, match=r"buses B9, B10 form an island without the infinite bus 'B3'"):
        loads_case(text, "case.toml")


def test_fault_at_infinite_bus_refused(case):
    from symdfl.grid.stages import prepare
    text = edited('line = "L12a", location = 0.2', 'line = "L13", location = 1.0')
    c = loads_case(text, "case.toml")
    with pytest.raises(DataError, match=r"a fault at the infinite bus 'B3' is not defined"):
        prepare(c, "case1")


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"case.toml: not a valid TOML file"):
        loads_case("[system\nname=1", "case.toml")
    with pytest.raises(DataError, match=r"no such case file"):
        load_case(tmp_path / "nope.toml")


def test_cli_bad_case_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(edited('x = 0.53', 'x = 0'))
    proc = subprocess.run([sys.executable, "-m", "symdfl.cli", "powerflow", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert re.search(rf"{re.escape(str(bad))}: line\[4\] \(L13\)\.x: \|x\| must be in", lines[0])


def test_paper_gains_alt_errors():
    no_base = BASE.replace("[paper_gains]\nG1 = [-40.19, -13.24, 84.58]\nG2 = [-31.07, -12.71, 77.89]\n", "")
    with pytest.raises(DataError, match=r"paper_gains_alt: needs \[paper_gains\]"):
        loads_case(no_base, "case.toml")
    with pytest.raises(DataError, match=r"paper_gains_alt\.G2: expected \[k_delta, k_omega, k_Pe\]"):
        loads_case(edited("G2 = [-31.07, -12.71, 77.39]", "G2 = [1, 2]"), "case.toml")
    with pytest.raises(DataError, match=r"paper_gains_alt: unknown field\(s\) G9"):
        loads_case(edited("G2 = [-31.07, -12.71, 77.39]", "G9 = [1, 2, 3]"), "case.toml")


@pytest.mark.parametrize("old, new, message", [
    ('id = "B1"', 'id = "B1"\nbs = nan', r"bus\[2\] \(B1\)\.bs: expected a finite number, got nan"),
    ('id = "B1"', 'id = "B1"\ngs = 1e300', r"bus\[2\] \(B1\)\.gs: must be in \[-100, 100\] p\.u\."),
    ('id = "B1"', 'id = "B1"\nbs = "x"', r"bus\[2\] \(B1\)\.bs: expected a finite number"),
    ('name = "L13"', 'name = "L13"\nshift_deg = 200.0', r"line\[4\] \(L13\)\.shift_deg: must be in \[-90, 90\] deg"),
    ('name = "L13"', 'name = "L13"\nshift_deg = inf', r"line\[4\] \(L13\)\.shift_deg: expected a finite number"),
    ('name = "L13"', 'name = "L13"\nb = -1e300', r"line\[4\] \(L13\)\.b: must be in \[-100, 100\] p\.u\."),
])
def test_new_network_fields_refuse_bad_values(old, new, message):
    assert old in BASE
    with pytest.raises(DataError, match=message):
        loads_case(BASE.replace(old, new, 1))


def test_fault_inside_a_phase_shifter_is_refused():
    text = BASE.replace('name = "L13"', 'name = "L13"\nshift_deg = 5.0', 1)
    text = text.replace('fault = { line = "L12a", location = 0.1', 'fault = { line = "L13", location = 0.1', 1)
    with pytest.raises(DataError, match=r"fault\.location: a fault inside line 'L13' is not defined: "
                                        r"it is a transformer \(tap 1\.0, shift 5 deg"):
        loads_case(text)


@pytest.mark.parametrize("old, new, message", [
    ('scenario = "case2"', 'scenario = "nope"', r"paper\.claim\[1\]\.scenario: no scenario named 'nope'"),
    ('controller = "none"', 'controller = "robust"', r"paper\.claim\[6\]\.controller: expected 'paper' or 'none'"),
    ('case1 = { G1 = 60.78, G2 = 60.64 }', 'case9 = { G1 = 60.78, G2 = 60.64 }',
     r"paper\.printed_delta_deg: unknown field\(s\) case9"),
    ('case1 = { G1 = 60.78, G2 = 60.64 }', 'case1 = { G1 = nan, G2 = 60.64 }',
     r"paper\.printed_delta_deg\.case1\.G1: expected a finite number"),
    ('t_end = 15.0\nlabel', 't_end = 1e9\nlabel', r"paper\.claim\[6\]\.t_end: must be in"),
    ('claims_note = ', 'claims_nite = ', r"paper: unknown field\(s\) claims_nite"),
])
def test_paper_section_refuses_bad_values(old, new, message):
    assert old in BASE, old
    with pytest.raises(DataError, match=message):
        loads_case(BASE.replace(old, new, 1))
