"""MATPOWER import (issue 16, first part): the network is MATPOWER's (its makeYbus formula,
computed here independently), the power flow reproduces the stored voltages of a solved file,
and bad files give one line.  The MATPOWER files are written by the test from the built-in
39-bus case (MATPOWER's own case files are not shipped: their terms are not the BSD licence
of MATPOWER's code)."""

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("matpowercaseframes")

import symdfl  # noqa: E402
from symdfl.data.matpower import matpower_to_toml, read_matpower  # noqa: E402
from symdfl.grid.network import ybus  # noqa: E402


def _row(values):
    return "\t" + "\t".join(repr(float(v)) for v in values) + ";"


def write_m(path, case, op, *, extra_branch=None, shunt=None, base=100.0):
    """A MATPOWER file of a symdfl case, its stored state the given power flow."""
    slack = case.infinite_bus.bus
    gens = {m.bus: (m, i) for i, m in enumerate(case.machines)}
    bus, gen, branch = [], [], []
    for k, b in enumerate(case.buses):
        btype = 3 if b.id == slack else (2 if b.id in gens else 1)
        gs, bs = (shunt[1], shunt[2]) if shunt and shunt[0] == b.id else (0.0, 0.0)
        bus.append(_row([int(b.id), btype, b.load_p * base, b.load_q * base, gs * base, bs * base,
                         1, abs(op.V[k]), math.degrees(np.angle(op.V[k])), 345, 1, 1.1, 0.9]))
    pinf = 0.0
    gen.append(_row([int(slack), pinf, 0, 999, -999, case.infinite_bus.V, 100, 1, 9999, 0]))
    for busid, (m, i) in gens.items():
        gen.append(_row([int(busid), op.Pm0[i] * base, 0, 999, -999, op.Vt[i], 100, 1,
                         op.Pm0[i] * base + 100, 0]))
    for ln in case.lines:
        branch.append(_row([int(ln.from_bus), int(ln.to_bus), ln.r, ln.x, ln.b, 0, 0, 0,
                            0 if ln.tap == 1 else ln.tap, 0, 1]))
    if extra_branch:
        branch.append(_row(extra_branch))
    text = ("function mpc = gen39\nmpc.version = '2';\nmpc.baseMVA = %g;\n" % base
            + "mpc.bus = [\n" + "\n".join(bus) + "\n];\n"
            + "mpc.gen = [\n" + "\n".join(gen) + "\n];\n"
            + "mpc.branch = [\n" + "\n".join(branch) + "\n];\n")
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def ieee39():
    case = symdfl.load_case("ieee39")
    return case, symdfl.solve_power_flow(case, case.operating_points[0])


def test_import_reproduces_a_solved_file(ieee39, tmp_path):
    case, op = ieee39
    m = write_m(tmp_path / "gen39.m", case, op)
    out = tmp_path / "c.toml"
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(m), "--typical-machines",
                        "--out", str(out), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    import json
    rep = json.loads(p.stdout)
    assert rep["stored_state"]["within"] and rep["stored_state"]["vm_pu"] < 1e-7
    assert rep["stored_state"]["va_deg"] < 1e-5
    assert rep["machines"] == case.n and rep["infinite_bus"] == "39" and rep["buses"] == 39
    imported = symdfl.load_case(out)
    order = [b.id for b in case.buses]
    idx = {b.id: k for k, b in enumerate(imported.buses)}
    perm = [idx[b] for b in order]
    Yi = ybus(imported, imported.lines)[np.ix_(perm, perm)]
    np.testing.assert_allclose(Yi, ybus(case, case.lines), rtol=0, atol=1e-9)
    assert len(imported.scenarios) > 0 and all("@" in s.name for s in imported.scenarios)


def _makeybus(bus, branch, base):
    """MATPOWER's makeYbus, written from its documentation (for the check only)."""
    ids = {int(b[0]): k for k, b in enumerate(bus)}
    Y = np.zeros((len(bus), len(bus)), dtype=complex)
    for br in branch:
        f, t = ids[int(br[0])], ids[int(br[1])]
        ys = 1 / complex(br[2], br[3])
        tap = (br[8] or 1.0) * np.exp(1j * math.radians(br[9]))
        Y[f, f] += (ys + 0.5j * br[4]) / (tap * tap.conjugate())
        Y[t, t] += ys + 0.5j * br[4]
        Y[f, t] += -ys / tap.conjugate()
        Y[t, f] += -ys / tap
    for b in bus:
        Y[ids[int(b[0])], ids[int(b[0])]] += complex(b[4], b[5]) / base
    return Y


def test_network_equals_matpowers_admittance_matrix(ieee39, tmp_path):
    """With a phase shifter and a bus shunt added, the imported network's Y_bus equals
    MATPOWER's makeYbus of the file."""
    case, op = ieee39
    m = write_m(tmp_path / "gen39s.m", case, op, shunt=("5", 0.02, -0.3),
                extra_branch=[3, 18, 0.001, 0.02, 0.01, 0, 0, 0, 1.02, 7.5, 1])
    mp = read_matpower(m)
    text, _ = matpower_to_toml(mp, typical_machines=True, scenarios="none")
    c = symdfl.loads_case(text)
    idx = {b.id: k for k, b in enumerate(c.buses)}
    perm = [idx[str(int(b[0]))] for b in mp.bus]
    Y = ybus(c, c.lines)[np.ix_(perm, perm)]
    np.testing.assert_allclose(Y, _makeybus(mp.bus, mp.branch, mp.base_mva), rtol=0, atol=1e-12)


@pytest.mark.parametrize("args, message", [
    (["import", "/no/such.m", "--typical-machines", "--out", "x.toml"], "no such MATPOWER file"),
    (["import", "GEN", "--out", "x.toml"], "no dynamic data: give --dyr FILE.dyr or --typical-machines"),
    (["import", "GEN", "--dyr", "/no/a.dyr", "--out", "x.toml"], "no such PSS/E dyr file"),
    (["import", "GEN", "--dyr", "a.dyr", "--typical-machines", "--out", "x.toml"], "give one source of machine data"),
    (["import", "GEN", "--typical-machines", "--infinite-bus", "777", "--out", "x.toml"],
     "infinite bus: '777' is not a bus in service"),
])
def test_bad_imports_give_one_line(ieee39, tmp_path, args, message):
    case, op = ieee39
    m = write_m(tmp_path / "g.m", case, op)
    args = [str(m) if a == "GEN" else (str(tmp_path / a) if a == "x.toml" else a) for a in args]
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", *args], capture_output=True, text=True)
    assert p.returncode == 2 and message in p.stderr and len(p.stderr.strip().splitlines()) == 1


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 4000), junk=st.sampled_from(["", "nan", "[", "];", "x", "1e999", ";;"]))
def test_fuzzed_matpower_files_never_give_a_traceback(ieee39, tmp_path_factory, cut, junk):
    case, op = ieee39
    d = tmp_path_factory.mktemp("m")
    text = write_m(d / "g.m", case, op).read_text()
    (d / "f.m").write_text(text[:cut] + junk + text[cut + len(junk):])
    from symdfl.cli import main
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["import", str(d / "f.m"), "--typical-machines", "--scenarios", "none",
                   "--out", str(d / "o.toml")])
    assert rc in (0, 2, 5), err.getvalue()
    lines = [ln for ln in err.getvalue().strip().splitlines() if ln]
    assert all(ln.startswith("symdfl: ") for ln in lines) and "Traceback" not in err.getvalue()


def test_import_flags_refuse_bad_values(ieee39, tmp_path):
    case, op = ieee39
    m = write_m(tmp_path / "g.m", case, op)
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(m), "--typical-machines",
                        "--scenarios", "all", "--out", str(tmp_path / "x.toml")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "argument --scenarios: invalid choice: 'all'" in p.stderr
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(m), "--typical-machines",
                        "--out", "/no/such/dir/x.toml"], capture_output=True, text=True)
    assert p.returncode == 2 and "--out: directory /no/such/dir does not exist" in p.stderr
    with pytest.raises(symdfl.DataError, match="scenarios: 'lines' or 'none', got 'all'"):
        matpower_to_toml(read_matpower(m), typical_machines=True, scenarios="all")


def test_ieee39_comes_back_through_the_importer_with_its_machine_data(ieee39, tmp_path):
    """The built-in 39-bus case written as a MATPOWER file plus a dyr file of its machines
    (GENROU on a 1000 MVA base) imports as the same case: the same network (Y_bus to 1e-9),
    the same machines (H, D, x_d, x'_d, T'd0, x_ad to 1e-12), the same operating point (the
    solved voltages to 1e-9); only the excitation limits differ (assumed by the import)."""
    case, op = ieee39
    m = write_m(tmp_path / "case39.m", case, op)
    k = 10.0                                          # 1000 MVA machine base
    dyr = tmp_path / "case39.dyr"
    dyr.write_text("\n".join(
        f"{mc.bus} 'GENROU' 1 {mc.Td0_p!r} 0.03 0.4 0.05 {mc.H / k!r} {mc.D / k!r} {mc.xd * k!r} "
        f"{mc.xd * k!r} {mc.xd_p * k!r} {mc.xd_p * k!r} {mc.xd_p * k * 0.8!r} "
        f"{(mc.xd - mc.xad) * k!r} 0 0 /" for mc in case.machines) + "\n")
    head, gen = m.read_text().split("mpc.gen = [", 1)
    gen, tail = gen.split("];", 1)
    gen = gen.replace("\t100.0\t1.0\t", "\t1000.0\t1.0\t")          # MBASE of every generator
    assert gen.count("\t1000.0\t") == case.n + 1
    m.write_text(head + "mpc.gen = [" + gen + "];" + tail)
    out = tmp_path / "c.toml"
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "import", str(m), "--dyr", str(dyr),
                        "--out", str(out), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    c = symdfl.load_case(out)
    assert [mc.bus for mc in c.machines] == [mc.bus for mc in case.machines]
    for a, b in zip(case.machines, c.machines, strict=True):
        for f in ("H", "D", "xd", "xd_p", "Td0_p", "xad"):
            assert getattr(b, f) == pytest.approx(getattr(a, f), rel=1e-12, abs=1e-15), (a.name, f)
    order = [b.id for b in case.buses]
    idx = {b.id: k for k, b in enumerate(c.buses)}
    perm = [idx[b] for b in order]
    np.testing.assert_allclose(ybus(c, c.lines)[np.ix_(perm, perm)], ybus(case, case.lines),
                               rtol=0, atol=1e-9)
    op2 = symdfl.solve_power_flow(c, c.operating_points[0])
    np.testing.assert_allclose(op2.V[perm], op.V, atol=1e-9)


def test_design_warns_where_the_dfl_law_is_singular(ieee39, tmp_path):
    """--design on a grid with a synchronous condenser (a generator at P_g = 0: I_q = 0, where
    the law (15) divides by I_q) says at import that the DFL controllers cannot run there,
    naming the machine; simulate then refuses them (MATPOWER's 118-bus case has 35)."""
    import contextlib
    import dataclasses
    import io
    from symdfl.cli import main
    case, op = ieee39
    Pm = np.array(op.Pm0, dtype=float)
    Pm[3] = 0.0
    m = write_m(tmp_path / "g.m", case, dataclasses.replace(op, Pm0=Pm))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["import", str(m), "--typical-machines", "--scenarios", "lines", "--design",
                   "--out", str(tmp_path / "o.toml")])
    assert rc == 0, err.getvalue()
    name = case.machines[3].name
    assert f"--design: the DFL law (15) divides by I_q, which is below 0.001 p.u. at the " \
           f"operating point for 1 machine(s): {name} (I_q = 0)" in err.getvalue()
    imported = symdfl.load_case(tmp_path / "o.toml")
    with pytest.raises(symdfl.errors.DataError, match=f"{name} \\(I_q = 0\\)"):
        symdfl.simulate(imported, imported.scenarios[0].name, "robust", t_end=0.2)
