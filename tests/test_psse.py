"""PSS/E import (issue 16): the raw reader and the dyr mapping.  The files are written by the
test from built-in cases (in the layouts of v33 and v35), plus small records written out
literally; the public PSS/E files the reader was also checked on (Kundur, IEEE 14, WECC 179,
NPCC 140) are not shipped: docs/case-format.md gives their numbers."""

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import symdfl
from symdfl.data.dyr import flux_decay_machine, read_dyr
from symdfl.data.matpower import matpower_to_toml
from symdfl.data.psse import read_raw, tokens
from symdfl.errors import DataError
from symdfl.grid.network import ybus

KV = 345.0


def write_raw(path, case, op, *, rev=33, mbase=250.0, transformer_kv=False):
    """A PSS/E raw file of a symdfl case; lines with a tap (and the wscc9 T lines) become
    transformer records: CW = 2, CZ = 2 (kV, winding base) when ``transformer_kv``."""
    slack = case.infinite_bus.bus
    gens = {m.bus: i for i, m in enumerate(case.machines)}
    out = [f"0, 100.0, {rev}, 0, 1, 60.0 / written by symdfl's tests", "TEST CASE, 'QUOTED'", ""]
    if rev >= 35:
        out += ["GENERAL, THRSHZ=0.0001, PQBRAK=0.7, BLOWUP=5.0", "0 / END OF SYSTEM-WIDE DATA"]
    for k, b in enumerate(case.buses):
        ide = 3 if b.id == slack else (2 if b.id in gens else 1)
        out.append(f"{b.id}, 'BUS {b.id}', {KV}, {ide}, 1, 1, 1, {float(abs(op.V[k]))!r}, "
                   f"{float(np.degrees(np.angle(op.V[k])))!r}, 1.1, 0.9, 1.1, 0.9")
    out.append("0 / END OF BUS DATA, BEGIN LOAD DATA")
    for b in case.buses:
        if b.load_p or b.load_q:
            out.append(f"{b.id}, '1', 1, 1, 1, {b.load_p * 100!r}, {b.load_q * 100!r}, 0, 0, 0, 0, 1, 1, 0")
    out.append("0 / END OF LOAD DATA, BEGIN FIXED SHUNT DATA")
    for b in case.buses:
        if b.gs or b.bs:
            out.append(f"{b.id}, '1', 1, {b.gs * 100!r}, {b.bs * 100!r}")
    out.append("0 / END OF FIXED SHUNT DATA, BEGIN GENERATOR DATA")
    nreg = ", 0" if rev >= 35 else ""
    rows = [(slack, 0.0, float(case.infinite_bus.V))] + [(m.bus, float(op.Pm0[i] * 100), float(op.Vt[i]))
                                                   for i, m in enumerate(case.machines)]
    for bus, pg, vs in rows:
        out.append(f"{bus}, '1', {pg!r}, 0.0, 9999.0, -9999.0, {vs!r}, 0{nreg}, {mbase}, 0.0, 0.25, "
                   f"0.0, 0.0, 1.0, 1, 100.0, 9999.0, -9999.0, 1, 1.0")
    out.append("0 / END OF GENERATOR DATA, BEGIN BRANCH DATA")
    xf = [ln for ln in case.lines if ln.tap != 1.0 or ln.name.startswith("T")]
    for ln in case.lines:
        if ln in xf:
            continue
        rates = "'NAME', " + ", ".join(["0.0"] * 12) if rev >= 34 else "0.0, 0.0, 0.0"
        out.append(f"{ln.from_bus}, {ln.to_bus}, '1', {ln.r!r}, {ln.x!r}, {ln.b!r}, {rates}, "
                   f"0.0, 0.0, 0.0, 0.0, 1, 1, 0.0, 1, 1.0")
    if rev >= 34:
        out.append("0 / END OF BRANCH DATA, BEGIN SYSTEM SWITCHING DEVICE DATA")
        out.append("0 / END OF SYSTEM SWITCHING DEVICE DATA, BEGIN TRANSFORMER DATA")
    else:
        out.append("0 / END OF BRANCH DATA, BEGIN TRANSFORMER DATA")
    for ln in xf:
        if transformer_kv:                          # winding base 200 MVA, windings in kV
            out += [f"{ln.from_bus}, {ln.to_bus}, 0, '1', 2, 2, 1, 0.0, 0.0, 2, 'X', 1, 1, 1.0",
                    f"{ln.r * 2!r}, {ln.x * 2!r}, 200.0",
                    f"{ln.tap * KV!r}, 0.0, {math.degrees(ln.shift)!r}, 0, 0, 0, 0, 0, 1.1, 0.9, 1.1, 0.9, 33, 0, 0, 0",
                    f"{KV}, 0.0"]
        else:
            out += [f"{ln.from_bus}, {ln.to_bus}, 0, '1', 1, 1, 1, 0.0, 0.0, 2, 'X', 1, 1, 1.0",
                    f"{ln.r!r}, {ln.x!r}, 100.0",
                    f"{ln.tap!r}, 0.0, {math.degrees(ln.shift)!r}, 0, 0, 0, 0, 0, 1.1, 0.9, 1.1, 0.9, 33, 0, 0, 0",
                    "1.0, 0.0"]
    out.append("0 / END OF TRANSFORMER DATA, BEGIN AREA DATA")
    out += ["1, 0, 0.0, 10.0, 'AREA 1'", "0 / END OF AREA DATA"] + ["0 / END"] * 9
    out += ["Q"]
    path.write_text("\n".join(out) + "\n")
    return path


def write_dyr(path, case, *, mbase=250.0, sat=(0.0, 0.0), extra=""):
    k = mbase / 100.0                              # system base -> machine base (impedance)
    recs = []
    for m in case.machines:
        xl = m.xd - m.xad
        recs.append(f"{m.bus} 'GENROU' 1 {m.Td0_p!r} 0.03 0.4 0.05 {m.H / k!r} {m.D / k!r}\n"
                    f"   {m.xd * k!r} {m.xd * k * 0.95!r} {m.xd_p * k!r} {m.xd_p * k * 1.5!r}\n"
                    f"   {m.xd_p * k * 0.8!r} {xl * k!r} {sat[0]!r} {sat[1]!r} /")
        recs.append(f"{m.bus} 'IEEET1' 1 0.0 400 0.04 7.3 -7.3 1 0.8 0 0.03 1 0 0 0 0 /")
    path.write_text("\n".join(recs) + extra + "\n")
    return path


@pytest.fixture(scope="module")
def wscc9():
    case = symdfl.load_case("wscc9")
    return case, symdfl.solve_power_flow(case, case.operating_points[0])


def _import(raw, dyr):
    mp = read_raw(raw)
    recs, others, _ = read_dyr(dyr)
    text, info = matpower_to_toml(mp, dynamics=(recs, str(dyr)), scenarios="none")
    return symdfl.loads_case(text), info, others, mp


def test_tokens_of_a_record():
    assert tokens("1, 'A, /B', 3.0 / comment, 4") == ["1", "A, /B", "3.0"]
    assert tokens("1,,3") == ["1", None, "3"]
    assert tokens("  7   'X Y'  2.5  ") == ["7", "X Y", "2.5"]
    assert tokens("5, '', 1") == ["5", "", "1"]


@pytest.mark.parametrize("rev, kv", [(33, False), (35, False), (34, True), (32, True)])
def test_a_written_case_comes_back(wscc9, tmp_path, rev, kv):
    """wscc9 written as PSS/E v32-v35 (transformers per unit or in kV on a 200 MVA winding
    base; machines on a 250 MVA base) imports as the same network, machines and operating
    point: Y_bus equal to 1e-12, machine data to 1e-12, the stored voltages reproduced."""
    case, op = wscc9
    raw = write_raw(tmp_path / "w.raw", case, op, rev=rev, transformer_kv=kv)
    dyr = write_dyr(tmp_path / "w.dyr", case)
    c, info, others, mp = _import(raw, dyr)
    assert mp.name == "TEST CASE, 'QUOTED'" and mp.frequency == 60.0
    assert c.omega0 == pytest.approx(2 * math.pi * 60)
    assert others == {"IEEET1": 2} and set(info["Xq_p_over_Xd_p"].values()) == {1.5}
    idx = {b.id: k for k, b in enumerate(c.buses)}
    perm = [idx[b.id] for b in case.buses]
    np.testing.assert_allclose(ybus(c, c.lines)[np.ix_(perm, perm)], ybus(case, case.lines),
                               rtol=0, atol=1e-12)
    for a, b in zip(case.machines, c.machines, strict=True):
        assert a.bus == b.bus
        for f in ("H", "D", "xd", "xd_p", "Td0_p", "xad"):
            assert getattr(b, f) == pytest.approx(getattr(a, f), rel=1e-12, abs=1e-15), f
    op2 = symdfl.solve_power_flow(c, c.operating_points[0])
    np.testing.assert_allclose(op2.V[perm], op.V, atol=1e-9)


def test_a_three_winding_transformer_is_its_star(wscc9, tmp_path):
    """T1-4 replaced by a three-winding transformer 1-4-5 (windings on 100, 50 and 80 MVA
    bases): three branches to a new star bus whose pairwise sums are Z12, Z23, Z31."""
    case, op = wscc9
    text = write_raw(tmp_path / "w.raw", case, op).read_text()
    head = "1, 4, 0, '1', 1, 1, 1, 0.0, 0.0, 2, 'X', 1, 1, 1.0\n"
    assert head in text
    start = text.index(head)
    old = "".join(text[start:].splitlines(keepends=True)[:4])     # the record's four lines
    three = ("1, 4, 5, '1', 1, 2, 1, 0.0, 0.0, 2, 'X3', 1, 1, 1.0\n"
             "0.001, 0.06, 100.0, 0.002, 0.05, 50.0, 0.003, 0.07, 80.0, 1.01, -2.0\n"
             "1.02, 0.0, 0.0\n1.0, 0.0, 0.0\n0.98, 0.0, 5.0\n")
    (tmp_path / "t.raw").write_text(text.replace(old, three))
    mp = read_raw(tmp_path / "t.raw")
    assert mp.notes["three_winding"] == 1
    star = [br for br in mp.branch if br[1] == 10]
    z = {int(br[0]): complex(br[2], br[3]) for br in star}
    z12, z23, z31 = complex(0.001, 0.06), complex(0.002, 0.05) * 2, complex(0.003, 0.07) * 1.25
    assert abs(z[1] + z[4] - z12) < 1e-15 and abs(z[4] + z[5] - z23) < 1e-15
    assert abs(z[5] + z[1] - z31) < 1e-15
    taps = {int(br[0]): (br[8], br[9]) for br in star}
    assert taps == {1: (1.02, 0.0), 4: (1.0, 0.0), 5: (0.98, 5.0)}
    assert mp.bus[-1][0] == 10 and mp.bus[-1][7] == 1.01 and mp.bus[-1][8] == -2.0


def test_saturation_goes_through_both_points():
    from symdfl.data.dyr import DyrRecord
    rec = DyrRecord("2", "GENROU", "1", (6.0, 0.03, 0.4, 0.05, 3.2, 0.0, 1.8, 1.7, 0.3, 0.55,
                                         0.25, 0.2, 0.09, 0.38), 1)
    d, ratio = flux_decay_machine(rec, 900.0, 100.0, "x.dyr")
    s = d["saturation"]
    assert s["b"] / s["a"] == pytest.approx(0.09)
    assert s["b"] / s["a"] * 1.2 ** (s["n"] - 1) == pytest.approx(0.38)
    assert d["H"] == pytest.approx(3.2 * 9) and d["xd"] == pytest.approx(0.2)
    assert d["xad"] == pytest.approx(1.6 / 9) and ratio == pytest.approx(0.55 / 0.3)


@pytest.mark.parametrize("edit, message", [
    (("0, 100.0, 33,", "0, 100.0, 31,"), "REV: PSS/E version 31 is not read"),
    (("4, 5, '1', 0.01, 0.085", "4, 55, '1', 0.01, 0.085"), "branch 4-55: unknown bus 55"),
    (("4, 5, '1', 0.01, 0.085", "4, 5, '1', 0.01, abc"), "field X (number 5): 'abc' is not a number"),
    (("0 / END OF AREA DATA\n0 / END", "0 / END OF AREA DATA\n1, 2, 'DC'\n0 / END"),
     "two-terminal DC lines: the model cannot represent them"),
])
def test_bad_raw_files_are_named(wscc9, tmp_path, edit, message):
    case, op = wscc9
    text = write_raw(tmp_path / "w.raw", case, op).read_text()
    assert edit[0] in text
    (tmp_path / "b.raw").write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(DataError, match=rf"b\.raw(, line \d+)?: .*{re.escape(message)}"):
        read_raw(tmp_path / "b.raw")
    (tmp_path / "c.raw").write_text(text[:400])
    with pytest.raises(DataError, match="c.raw"):
        read_raw(tmp_path / "c.raw")


def test_bad_dynamic_data_is_named(wscc9, tmp_path):
    case, op = wscc9
    raw = write_raw(tmp_path / "w.raw", case, op)
    bad = tmp_path / "b.dyr"
    bad.write_text("2 'GENROU' 1 6.0 0.03 0.4 0.05 3.2\n")
    with pytest.raises(DataError, match=r"b\.dyr: record from line 1: not ended by '/'"):
        read_dyr(bad)
    bad.write_text("2 'GENROU' 1 6.0 0.03 0.4 /\n")
    with pytest.raises(DataError, match=r"line 1: GENROU at bus 2 needs 14 finite parameters"):
        read_dyr(bad)
    write_dyr(bad, case, extra="\n3 'GENCLS' 2 3.0 0.0 /\n1 'GENROU' 1 8 .03 .4 .05 5 0 1.8 1.7 .3 .55 .25 .2 0 0 /")
    assert _import(raw, bad)[1]["dyr_generators_unused"] == ["3/2"]      # bus 1 is the infinite bus
    bad.write_text(bad.read_text() + "\n3 'GENSAL' 1 " + " ".join(["1.0"] * 12) + " /")
    with pytest.raises(DataError, match=r"generator '1' at bus 3 has two generator records"):
        read_dyr(bad)
    bad.write_text(write_dyr(tmp_path / "ok.dyr", case).read_text().replace("3 'GENROU' 1", "3 'GENCLS' 1"))
    with pytest.raises(DataError, match=r"line 5: GENCLS at bus 3 needs 2 finite parameters "
                                        r"\(H, D\), got 14"):
        read_dyr(bad)
    bad.write_text(write_dyr(tmp_path / "ok.dyr", case).read_text().split("/")[0] + "/\n")
    with pytest.raises(DataError, match=r"no generator record .* for generator '1' at bus 3"):
        _import(raw, bad)


def test_gencls_becomes_a_classical_machine(wscc9, tmp_path):
    """GENCLS (H, D on MBASE) with the raw file's ZX as x'_d, converted to the system base."""
    case, op = wscc9
    raw = write_raw(tmp_path / "w.raw", case, op)
    dyr = write_dyr(tmp_path / "w.dyr", case)
    text = re.sub(r"(?s)3 'GENROU' 1 .*? /", "3 'GENCLS' 1 3.0 1.5 /", dyr.read_text(), count=1)
    dyr.write_text(text)
    c, info, _, _ = _import(raw, dyr)
    m = {x.bus: x for x in c.machines}["3"]
    assert m.classical and info["classical"] == ["G3"]
    assert m.H == pytest.approx(3.0 * 2.5) and m.D == pytest.approx(1.5 * 2.5)
    assert m.xd_p == pytest.approx(0.25 / 2.5)                 # ZX = 0.25 on 250 MVA
    raw.write_text(raw.read_text().replace("250.0, 0.0, 0.25", "250.0, 0.0, 0.0"))
    with pytest.raises(DataError, match=r"GENCLS of generator '1' at bus 3: .*ZX, which is 0.0"):
        _import(raw, dyr)


def _split_bus2(raw_text, dyr_text):
    """The raw file with bus 2's generator as two units of half the power on 125 MVA each, and
    their two GENROU records (the same per-unit data on their own base as the 250 MVA unit)."""
    line = next(ln for ln in raw_text.splitlines() if ln.startswith("2, '1', "))
    f = line.split(", ")
    f[2] = repr(float(f[2]) / 2)
    f[8] = "125.0"
    units = [", ".join(f), ", ".join([f[0], "'2'"] + f[2:])]
    rec = re.search(r"(?s)2 'GENROU' 1 .*? /", dyr_text).group(0)
    return raw_text.replace(line, "\n".join(units)), rec + "\n" + rec.replace("'GENROU' 1", "'GENROU' 2", 1)


def test_units_on_one_bus_are_aggregated(wscc9, tmp_path):
    """Two identical units of 125 MVA on bus 2 give the machine of one 250 MVA unit: H and D
    summed, reactances in parallel (exact for identical units), the same power flow."""
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    one, _, _, _ = _import(raw, dyr)
    raw2, recs2 = _split_bus2(raw.read_text(), dyr.read_text())
    (tmp_path / "s.raw").write_text(raw2)
    dyr_two = re.sub(r"(?s)2 'GENROU' 1 .*? /", lambda _: recs2, dyr.read_text(), count=1)
    (tmp_path / "s.dyr").write_text(dyr_two)
    two, info, _, _ = _import(tmp_path / "s.raw", tmp_path / "s.dyr")
    assert info["generators_aggregated"] == 1
    a, b = ({m.bus: m for m in c.machines}["2"] for c in (one, two))
    for f in ("H", "D", "xd", "xd_p", "Td0_p", "xad"):
        assert getattr(b, f) == pytest.approx(getattr(a, f), rel=1e-12), f
    pa = symdfl.solve_power_flow(one, one.operating_points[0])
    pb = symdfl.solve_power_flow(two, two.operating_points[0])
    assert np.allclose(pa.delta0, pb.delta0, atol=1e-10)
    assert "exact: identical units" in matpower_to_toml(
        read_raw(tmp_path / "s.raw"), dynamics=(read_dyr(tmp_path / "s.dyr")[0], "s.dyr"), scenarios="none")[0]


def test_unknown_generator_models(wscc9, tmp_path):
    """A unit whose records are all of models symdfl does not read: an error listing them, or
    with unknown_models='classical' a classical machine (x'_d = ZX, typical H, D = 0)."""
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    dyr.write_text(dyr.read_text().replace("3 'GENROU' 1", "3 'GENTPJ' 1", 1))
    recs, _, models = read_dyr(dyr)
    with pytest.raises(DataError, match=r"generator '1' at bus 3; its records: GENTPJ, IEEET1 "
                                        r"\(.*--unknown-models classical"):
        matpower_to_toml(read_raw(raw), dynamics=(recs, str(dyr), models), scenarios="none")
    text, info = matpower_to_toml(read_raw(raw), dynamics=(recs, str(dyr), models),
                                  scenarios="none", unknown_models="classical")
    m = {x.bus: x for x in symdfl.loads_case(text).machines}["3"]
    assert m.classical and m.D == 0 and m.H == pytest.approx(4.25 * 2.5)
    assert m.xd_p == pytest.approx(0.1) and "assumed: classical" in text
    with pytest.raises(DataError, match="unknown_models: one of error, classical"):
        matpower_to_toml(read_raw(raw), dynamics=(recs, str(dyr)), unknown_models="skip")


def test_classical_and_flux_decay_units_on_one_bus_are_refused(wscc9, tmp_path):
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    raw2, recs2 = _split_bus2(raw.read_text(), dyr.read_text())
    (tmp_path / "s.raw").write_text(raw2)
    mixed = recs2.rsplit("2 'GENROU' 2", 1)[0] + "2 'GENCLS' 2 3.0 0.0 /"
    (tmp_path / "s.dyr").write_text(re.sub(r"(?s)2 'GENROU' 1 .*? /", lambda _: mixed, dyr.read_text(), count=1))
    with pytest.raises(DataError, match="bus 2 has classical and flux-decay units"):
        _import(tmp_path / "s.raw", tmp_path / "s.dyr")
def test_cli_imports_raw_and_dyr(wscc9, tmp_path):
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    out = tmp_path / "w.toml"
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(raw), "--dyr", str(dyr),
                        "--out", str(out), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert rep["stored_state"]["within"] and rep["machines"] == 2 and rep["infinite_bus"] == "1"
    assert rep["dyr_records_left_out"] == {"IEEET1": 2} and rep["converted"]["three_winding"] == 0
    assert "excitation assumed" in rep["machine_data"]
    assert symdfl.load_case(out).n == 2


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.sampled_from(["raw", "dyr"]), cut=st.integers(0, 3000),
       junk=st.sampled_from(["", "nan", "'", "/", ",,,", "0", "1e999", "-", "\n0\n", "Q"]))
def test_fuzzed_psse_files_never_give_a_traceback(wscc9, tmp_path_factory, which, cut, junk):
    case, op = wscc9
    d = tmp_path_factory.mktemp("p")
    raw, dyr = write_raw(d / "g.raw", case, op), write_dyr(d / "g.dyr", case)
    target = raw if which == "raw" else dyr
    text = target.read_text()
    target.write_text(text[:cut] + junk + text[cut + len(junk):])
    from symdfl.cli import main
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["import", str(raw), "--dyr", str(dyr), "--scenarios", "none",
                   "--out", str(d / "o.toml")])
    assert rc in (0, 2, 5), err.getvalue()
    lines = [ln for ln in err.getvalue().strip().splitlines() if ln]
    assert all(ln.startswith("symdfl: ") for ln in lines) and "Traceback" not in err.getvalue()


def test_a_generated_design_solves_and_follows_its_rule(wscc9, tmp_path):
    """--design: every machine's v is 0.7 x the largest solvable v (two digits), the loss factor
    covers the intact network, and the robust design of the imported case then solves; at
    1.05 x the largest v found a machine has no solution (so it is the largest, to 5 %)."""
    from symdfl.control.design_rule import generated_design
    from symdfl.control.robust import design_case, with_design_v
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    out = tmp_path / "w.toml"
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(raw), "--dyr", str(dyr),
                        "--design", "--out", str(out), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)["design"]
    c = symdfl.load_case(out)
    res = design_case(c)
    assert res.solved
    needed = res.channels["loss_factor_needed"]
    for i, m in enumerate(c.design.machines):
        assert m.v == float(f"{0.7 * d['largest_v'][m.name]:.2g}")
        assert m.loss_factor == d["loss_factor"][m.name] >= needed[i] >= 1.0
        assert m.loss_factor - needed[i] < 0.01
    worst = max(d["largest_v"].values())
    assert not design_case(with_design_v(c, 1.05 * worst), search=False).solved
    section, again = generated_design(out.read_text().split("# [design] generated")[0], "w")
    assert again == d


def test_design_without_solution_is_listed(wscc9, tmp_path, monkeypatch):
    """--design on a grid where a machine has no stabilizing solution for any v: the case is
    written (v = 0.7 and a comment), the import warns with the machine named and its JSON lists
    it with the reason; the design of that case then fails for it."""
    from symdfl.control import design_rule
    case, op = wscc9
    raw, dyr = write_raw(tmp_path / "w.raw", case, op), write_dyr(tmp_path / "w.dyr", case)
    real = design_rule.design_case

    def g2_unsolvable(c, **kw):
        res = real(c, **kw)
        m = res.machines[0]
        m.solvable, m.nearest, m.reason = False, None, "no stabilizing solution"
        return res
    monkeypatch.setattr(design_rule, "design_case", g2_unsolvable)
    text, _ = matpower_to_toml(read_raw(raw), dynamics=(read_dyr(dyr)[0], str(dyr)), scenarios="none")
    section, info = design_rule.generated_design(text, "w")
    assert info["unsolvable"] == {"G2": "no stabilizing solution"} and "G2" not in info["largest_v"]
    assert "[design.machine.G2]" in section and "no v in (0, 1]" in section
    from symdfl.cli import main
    import contextlib
    import io
    out = tmp_path / "w.toml"
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["import", str(raw), "--dyr", str(dyr), "--design", "--out", str(out), "--json"])
    assert rc == 0 and json.loads(buf.getvalue())["design"]["unsolvable"] == {"G2": "no stabilizing solution"}
    assert re.search(r"warning: .*--design: 1 machine\(s\) .*: G2; the robust", err.getvalue())
    assert out.exists()


def test_unknown_models_needs_a_dyr_file(wscc9, tmp_path, capsys):
    from symdfl.cli import main
    case, op = wscc9
    raw = write_raw(tmp_path / "w.raw", case, op)
    rc = main(["import", str(raw), "--typical-machines", "--unknown-models", "classical",
               "--out", str(tmp_path / "w.toml")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.endswith("--unknown-models: applies to a dyr file's records (give --dyr)")
    assert len(err.splitlines()) == 1


def test_generator_on_an_unknown_bus_and_an_island_are_named(wscc9, tmp_path):
    """A generator record on a bus the raw file does not have: the line and the bus; a bus no
    branch reaches (here one with a load and no branch): the import names it as an island."""
    case, op = wscc9
    text = write_raw(tmp_path / "w.raw", case, op).read_text()
    gen = next(ln for ln in text.splitlines() if ln.startswith("2, '1', "))
    (tmp_path / "g.raw").write_text(text.replace(gen, "77" + gen[1:], 1))
    with pytest.raises(DataError, match=r"g\.raw, line \d+: .*generator: unknown bus 77"):
        read_raw(tmp_path / "g.raw")
    bus9 = next(ln for ln in text.splitlines() if ln.startswith("9, 'BUS 9'"))
    lone = bus9.replace("9, 'BUS 9'", "99, 'BUS 99'", 1)
    load = "99, '1', 1, 1, 1, 10.0, 2.0, 0, 0, 0, 0, 1, 1, 0"
    isl = text.replace(bus9, bus9 + "\n" + lone, 1).replace(
        "0 / END OF LOAD DATA", load + "\n0 / END OF LOAD DATA", 1)
    (tmp_path / "i.raw").write_text(isl)
    dyr = write_dyr(tmp_path / "w.dyr", case)
    text_i, _ = matpower_to_toml(read_raw(tmp_path / "i.raw"), dynamics=(read_dyr(dyr)[0], str(dyr)),
                                 scenarios="none")
    with pytest.raises(DataError, match=r"i\.toml: bus: buses 99 form an island"):
        symdfl.loads_case(text_i, "i.toml")
