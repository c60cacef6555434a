"""Reliability: no traceback, hang, crash, wrong threaded result or forged verdict (issue 14).

Each test is a regression test for a failure measured on main before the fix."""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import symdfl
from symdfl.certification.proofcheck import Rejected, check, payload_digest
from symdfl.errors import DataError
from symdfl.outputs import json_text
from symdfl.sim import integrators
from symdfl.symbolic import codegen
from tests.threads import in_threads

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "symdfl" / "data" / "cases" / "wang1997.toml"


def cli(*args, env=None, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "symdfl.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=timeout)


def summary(p):
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    s.pop("wall_time_s")
    return s


# ---------------------------------------------------------------------------- code cache

def test_vm_fallback_without_a_compiler_on_path(tmp_path):
    """No C compiler on PATH: one warning line, backend 'vm', the same run as compiled code
    (this crashed with a TypeError on single-output Functions)."""
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env.update(PATH=str(Path(sys.executable).parent), SYMDFL_CACHE=str(tmp_path / "c"))
    assert shutil.which("cc", path=env["PATH"]) is None and shutil.which("gcc", path=env["PATH"]) is None
    args = ("simulate", "--scenario", "case2", "--controller", "robust", "--t-end", "1", "--json")
    vm = cli(*args, env=env)
    s_vm = summary(vm)
    assert s_vm.pop("backend") == "vm"
    lines = vm.stderr.strip().splitlines()
    assert len(lines) == 1 and "no C compiler found" in lines[0], vm.stderr
    s_c = summary(cli(*args))
    assert s_c.pop("backend") == "c"
    assert s_vm == s_c


def test_corrupt_cached_library_is_rebuilt(case, tmp_path, monkeypatch):
    """A truncated library in the cache gave SIGBUS/SIGSEGV and never healed: its checksum no
    longer matches, so it is rebuilt."""
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    integrators.clear_cache()
    first = integrators.integrator(case.n, "const")
    lib = first.step.library
    bad = tmp_path / "truncated"
    bad.write_bytes(lib.read_bytes()[:1000])
    os.replace(bad, lib)          # truncated (a new file: this process has the old one mapped)
    integrators.clear_cache()
    again = integrators.integrator(case.n, "const")
    assert again.step.compiled_now and again.step.library == lib
    assert lib.with_name(lib.name + ".sha256").read_text().strip() == codegen._sha256(lib)
    integrators.clear_cache()
    tr = symdfl.simulate(case, "case2", "none", t_end=0.5)
    assert tr.stable


@pytest.mark.parametrize("kind", ["file", "read-only", "uncreatable", "empty"])
def test_unusable_cache_directory_falls_back(tmp_path, kind):
    """SYMDFL_CACHE pointing at a file, at a read-only directory, or empty gave tracebacks (or
    compiled into the working directory); now one warning (or the default) and a normal run."""
    if kind == "file":
        target = tmp_path / "afile"
        target.write_text("x")
    elif kind == "read-only":
        target = tmp_path / "ro"
        target.mkdir()
        target.chmod(0o500)
        if os.access(target, os.W_OK):                    # root ignores permissions
            pytest.skip("running as a user who can write to a read-only directory")
    elif kind == "uncreatable":
        target = Path("/proc/symdfl-cache")             # not creatable, even by root
    else:
        target = ""
    env = dict(os.environ, SYMDFL_CACHE=str(target))
    p = cli("simulate", "--scenario", "case2", "--controller", "none", "--t-end", "0.5", "--json",
            env=env, cwd=tmp_path)
    s = summary(p)
    assert s["backend"] == "c" and s["stable"]
    if kind != "empty":
        assert p.stderr.count("symdfl: warning:") == 1 and "not a writable directory" in p.stderr
    assert not list(tmp_path.glob("*.so")) and not list(tmp_path.glob("*.c"))


# ---------------------------------------------------------------------------- threads

def test_simulations_from_four_threads_equal_serial_ones(case):
    """Four threads simulating at once aborted ('malloc(): corrupted') or returned 15 samples
    instead of 1001: the C entry points shared their work buffers."""
    jobs = [(sc.name, c) for sc in case.scenarios[:4] for c in ("paper", "robust", "avr_pss")]
    serial = {j: symdfl.simulate(case, *j) for j in jobs}
    out = {}

    def work(k):
        for j in jobs[k::4]:
            out[j] = symdfl.simulate(case, *j)
    for _ in range(2):
        assert not in_threads(work, 4)
        for j in jobs:
            assert out[j].t.size == serial[j].t.size, j
            np.testing.assert_array_equal(out[j].delta, serial[j].delta)


def test_cold_builds_from_threads(case, tmp_path, monkeypatch):
    """Several threads building the same integrator at once (CasADi construction) get one
    consistent result."""
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    integrators.clear_cache()
    res = [None] * 3

    def build(k):
        res[k] = integrators.integrator(case.n, "lin")
    threads = [threading.Thread(target=build, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert res[0] is res[1] is res[2]
    integrators.clear_cache()


# ---------------------------------------------------------------------------- certificates

def _cert(tmp_path):
    shutil.copy(CASE, tmp_path / "wang1997.toml")
    d = json.loads((ROOT / "proofs" / "wang1997_designed.json").read_text())
    d["case"]["file"] = "wang1997.toml"
    d["digest"] = payload_digest(d)
    return d


def _write(tmp_path, d, name="c.json", digest=True):
    if digest and isinstance(d, dict):
        d["digest"] = payload_digest(d)
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return p


def test_verdict_is_built_from_what_was_checked(tmp_path):
    """A certificate whose claim_short was rewritten (digest recomputed) was printed as VALID
    with the forged text; the verdict now names the case file's name, the checked gains, alpha
    and P's structure, and never the file's text."""
    d = _cert(tmp_path)
    d["claim_short"] = "case ieee39, gains paper, bounds x 100"
    d["claim"] = "anything"
    out = check(_write(tmp_path, d))
    assert "VALID" in out and "ieee39" not in out and "x 100" not in out
    assert "case wang1997" in out and "every bound x 1 " in out and "block-diagonal P" in out
    assert "K = [-2870.11" in out


@pytest.mark.parametrize("edit, why", [
    (lambda d: d.pop("P"), "field P is missing"),
    (lambda d: d.pop("multipliers"), "field multipliers is missing"),
    (lambda d: d["P"][0].__setitem__(0, "1/0"), "not a rational number"),
    (lambda d: d.__setitem__("P", "x"), "field P has the wrong type"),
    (lambda d: d["gains"].__setitem__("K", [[1, 2]]), "gains.K must be a 2 x 3 array"),
    (lambda d: d.__setitem__("alpha", "-1"), "alpha must be > 0"),
    (lambda d: d["multipliers"][0].__setitem__("tau", {"a": 1}), "multipliers[0].tau"),
    (lambda d: d["P"][0].__setitem__(0, "9" * 20000), "a number of 20000 characters"),
])
def test_malformed_certificates_are_rejected_with_a_reason(tmp_path, edit, why):
    d = _cert(tmp_path)
    edit(d)
    with pytest.raises(Rejected, match=__import__("re").escape(why)):
        check(_write(tmp_path, d))


@pytest.mark.parametrize("text", ["[]", "3", '"x"', "null", "[" * 100000 + "]" * 100000, "{",
                                  "\xff\xfe"])
def test_non_object_json_is_rejected(tmp_path, text):
    p = tmp_path / "c.json"
    p.write_bytes(text.encode("latin-1"))
    with pytest.raises(Rejected):
        check(p)


def test_checker_cli_rejects_without_traceback(tmp_path):
    d = _cert(tmp_path)
    d["P"][0][0] = "1/0"
    p = _write(tmp_path, d)
    r = subprocess.run([sys.executable, "-S", str(ROOT / "proofs" / "check.py"), str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "REJECTED" in r.stdout and "Traceback" not in r.stderr + r.stdout


# ---------------------------------------------------------------------------- command line

def test_broken_pipe_is_quiet():
    p = subprocess.run(f"{sys.executable} -m symdfl.cli audit --json --points 50 | head -c 10",
                       shell=True, capture_output=True, text=True)
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr


@pytest.mark.parametrize("args", [
    ["certify", "--out", "/no/such/dir/c.json"],
    ["run", "--out", "/no/such/dir/report"],
    ["cct", "--all", "--out", "/no/such/dir/t"],
    ["simulate", "--scenario", "case1", "--plot", "/no/such/dir/p.png"],
])
def test_output_paths_are_checked_before_the_work(args):
    t0 = time.perf_counter()
    p = cli(*args)
    assert p.returncode == 2 and "does not exist" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert time.perf_counter() - t0 < 20          # refused at once, not after the computation


def test_interrupt_exits_130_with_one_line_and_leaves_nothing(tmp_path):
    """Ctrl-C during a batch printed a 29-line traceback and left temporary directories."""
    env = dict(os.environ, SYMDFL_CACHE=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "symdfl.cli", "study", "--samples", "4000",
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(6)
    os.killpg(proc.pid, signal.SIGINT)            # as a terminal does: the whole group
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "symdfl: interrupted" and "Traceback" not in err
    for _ in range(30):          # workers stop at once; a compiler they started may run briefly
        left = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout
        if not left.strip():
            break
        time.sleep(0.5)
    assert left.strip() == "", "processes still running 15 s after the parent exited"
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith((".so", ".sha256"))] == []


@pytest.mark.parametrize("t_end", ["1e9", "inf", "nan", "-1", "0"])
def test_t_end_is_bounded(t_end):
    p = cli("simulate", "--scenario", "case1", "--controller", "paper", "--t-end", t_end)
    assert p.returncode == 2 and "--t-end: must be in (0, 600] s" in p.stderr


def test_long_fixed_step_run_is_refused_before_it_starts(case):
    from symdfl.options import SimOptions
    with pytest.raises(DataError, match="above the limit of 1,000,000: use a shorter run"):
        symdfl.simulate(case, "case1", "robust", t_end=100.0, method="rk4",
                        options=SimOptions(max_output_values=1_000_000))


def test_auto_never_picks_a_fixed_step_run_it_would_refuse(case):
    """`auto` takes Rodas4 where RK4's samples would exceed the output limit (a 500-machine
    `certify` failed so: its audit's 5 s RK4 run at 0.1 ms steps), where `rk4` is refused."""
    from symdfl.options import SimOptions
    opts = SimOptions(max_output_values=20_000)        # 8 s at 5 ms: 30,400 numbers
    tr = symdfl.simulate(case, "case2", "none", t_end=8.0, options=opts)
    assert tr.method == "rodas4" and tr.stable and tr.t[-1] == 8.0
    with pytest.raises(DataError, match="above the limit of 20,000"):
        symdfl.simulate(case, "case2", "none", t_end=8.0, method="rk4", options=opts)
    assert symdfl.simulate(case, "case2", "none", t_end=1.0, options=opts).method == "rk4"


@pytest.mark.parametrize("method", ["rodas4", "dopri5"])
def test_an_adaptive_run_beyond_the_output_limit_is_refused(case, method):
    """RK4's runs are refused before they start where their samples would exceed
    max_output_values; an adaptive run had no limit (a 118-bus run with the law's guard acting
    held 187,000 samples, 2.7 GB).  It is refused as soon as its accepted steps exceed it,
    with the count and the time reached; one just under the limit runs."""
    from symdfl.options import SimOptions
    tr = symdfl.simulate(case, "case1", "paper", method=method)
    per = tr.delta.shape[1] * 3 + tr.Pe.shape[1] * 3 + 1         # states + outputs per sample
    with pytest.raises(symdfl.errors.SolverError,
                       match=rf"steps by t = [0-9.]+ s \(stage \d of 4\), {per} numbers each: "
                             r"the run's output would exceed the limit of 1,000 numbers"):
        symdfl.simulate(case, "case1", "paper", method=method,
                        options=SimOptions(max_output_values=1000))
    ok = symdfl.simulate(case, "case1", "paper", method=method,
                         options=SimOptions(max_output_values=tr.t.size * per))
    np.testing.assert_array_equal(ok.delta, tr.delta)


@pytest.mark.parametrize("method", ["rodas4", "dopri5"])
def test_a_stage_too_short_to_step_is_passed_over(case, method):
    """A run ending 1e-14 s after a stage starts (as a float sum of event times can) stalled
    the adaptive integrators until the attempt limit, 1,000,000 attempts, then a SolverError; a
    run of 2e-13 s was refused ("step size 1.2e-12 s below 1e-10 s") after its last step.  The
    stage's remainder cannot move the state: the run ends there, at the state the stage began."""
    a = symdfl.simulate(case, "case1", "paper", method=method, t_end=0.1)
    b = symdfl.simulate(case, "case1", "paper", method=method, t_end=0.1 + 1e-14)
    assert b.stable and b.t[-1] == 0.1 + 1e-14
    np.testing.assert_array_equal(b.t[:-1], a.t[:-1])
    np.testing.assert_array_equal(b.delta[-1], a.delta[-1])
    np.testing.assert_array_equal(b.Eq_p[-1], a.Eq_p[-1])
    short = symdfl.simulate(case, "case1", "paper", method=method, t_end=2e-13)
    assert short.stable and short.t[-1] == 2e-13



@pytest.mark.parametrize("method", ["rodas4", "dopri5"])
def test_a_stage_shorter_than_h_min_is_no_collapse(case, method):
    """A fault stage of 1e-12 s (cleared that long after it began) is stepped in one step of
    1e-12 s, and the next stage starts from a step of ~6e-12 s.  Where a roll-out call ended
    just there (every attempt with ``rodas_roll=1``; one call in 16 above 12 machines), that
    step was taken for a collapse ("step size 6e-12 s below 1e-10 s ... the error test keeps
    failing there").  The run must be the same whatever the calls' length."""
    import dataclasses
    from symdfl.grid.stages import prepare
    from symdfl.options import SimOptions
    sc = case.scenario("case1")
    f = sc.fault
    prep = prepare(case, dataclasses.replace(sc, fault=dataclasses.replace(f, t_open=f.t_fault + 1e-12)))
    runs = [symdfl.simulate(case, "case1", "paper", prepared=prep, method=method, t_end=0.3,
                            options=SimOptions(rodas_roll=r)) for r in (256, 1, 3)]
    for tr in runs:
        assert tr.stable and tr.t[-1] == 0.3
        np.testing.assert_array_equal(tr.t, runs[0].t)
        np.testing.assert_array_equal(tr.delta, runs[0].delta)
    assert 0 < prep.stages[2].t_start - prep.stages[1].t_start < 2e-12    # the short stage is run

# ---------------------------------------------------------------------------- case values

@pytest.mark.parametrize("old, new, field", [
    ("xd = 1.863", "xd = 1e30", r"machine\[0\] \(G1\)\.xd: must be in \[0\.0001, 10\] p\.u\."),
    ("Td0_p = 6.9", "Td0_p = 1e300", r"Td0_p: must be in \[0\.001, 100\] s"),
    ("G1 = [-40.19, -13.24, 84.58]", "G1 = [nan, -13.24, 84.58]", r"paper_gains\.G1: expected"),
    ("G1 = [-40.19, -13.24, 84.58]", "G1 = [inf, -13.24, 84.58]", r"paper_gains\.G1: expected"),
    ("H = 4.0", "H = 1e-300", r"\.H: must be in \[0\.001, 10000\] s"),
    ("omega0 = ", "omega0 = 1e300 #", r"system\.omega0: must be in"),
])
def test_values_outside_their_range_are_refused(tmp_path, old, new, field):
    text = CASE.read_text()
    assert old in text, old
    p = tmp_path / "c.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(DataError, match=field):
        symdfl.load_case(p)


def test_infinite_Q_is_refused(tmp_path):
    text = CASE.read_text()
    import re
    p = tmp_path / "c.toml"
    p.write_text(re.sub(r"Q = \[([^,\]]+),", "Q = [inf,", text, count=1))
    with pytest.raises(DataError, match=r"\.Q: expected the diagonal of Q_i as 3 numbers"):
        symdfl.load_case(p)


def test_excitation_beyond_its_ceiling_is_a_warning(tmp_path):
    """x_d = 1e30 was accepted with E_f0 = 7e29, far beyond the ceiling, and no word."""
    text = CASE.read_text().replace("xd = 1.863", "xd = 9.5", 1)
    p = tmp_path / "c.toml"
    p.write_text(text)
    c = symdfl.load_case(p)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        op = symdfl.solve_power_flow(c, c.operating_points[0])
    msgs = [str(x.message) for x in w if "E_f0" in str(x.message)]
    assert op.Ef0[0] > c.machines[0].Ef_max and len(msgs) == 1
    assert "machine G1" in msgs[0] and "beyond the ceiling" in msgs[0]


def test_json_is_always_valid():
    text = json_text({"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64(2.5)})
    d = json.loads(text)
    assert d["a"] is None and d["b"] == [1.0, None] and d["c"] == 2.5
    assert d["non_finite"]["fields"] == ["a", "b[1]"]
    assert "NaN" not in text and "Infinity" not in text
    assert math.isfinite(json.loads(json_text({"x": 1.0}))["x"])


def test_design_and_certify_from_threads_equal_serial(case):
    """The other public calls from several threads at once: design, certify, power flow."""
    serial = (symdfl.design(case).K, symdfl.certify(case, "paper").alpha_star,
              symdfl.solve_power_flow(case, case.operating_points[2]).delta0)
    out = [None] * 4

    def work(k):
        out[k] = (symdfl.design(case).K, symdfl.certify(case, "paper").alpha_star,
                  symdfl.solve_power_flow(case, case.operating_points[2]).delta0)
    assert not in_threads(work, 4)
    for r in out:
        np.testing.assert_array_equal(r[0], serial[0])
        assert r[1] == serial[1]
        np.testing.assert_array_equal(r[2], serial[2])


def test_a_batch_forked_while_another_thread_builds(case, tmp_path, monkeypatch):
    """A worker forked while another thread of the parent holds the build lock gets the lock
    back unlocked (it would wait forever otherwise)."""
    from symdfl.concurrency import BUILD_LOCK
    held, release = threading.Event(), threading.Event()

    def hold():
        with BUILD_LOCK:
            held.set()
            release.wait(60)
    t = threading.Thread(target=hold)
    t.start()
    held.wait(10)
    try:
        rows = symdfl.analysis.cct.batch(case, ["none"], workers=2, scenarios=["case2", "case4"])
    finally:
        release.set()
        t.join()
    assert [r["scenario"] for r in rows] == ["case2", "case4"]


def test_casadi_warnings_become_one_line():
    """CasADi printed hundreds of 'Inf detected' lines (C++, straight to fd 2) before symdfl's
    own message; inside casadi_warnings they become one Python warning with the count."""
    code = (
        "import casadi as ca, warnings\n"
        "from symdfl.chatter import casadi_warnings\n"
        "warnings.simplefilter('always')\n"
        "x = ca.SX.sym('x')\n"
        "rf = ca.rootfinder('rf', 'newton', ca.Function('g', [x], [x**2 - 1e300*x]),"
        " {'error_on_fail': False})\n"
        "with casadi_warnings('test solve'):\n"
        "    for _ in range(5):\n"
        "        rf(1e308)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    lines = [ln for ln in p.stderr.strip().splitlines() if "CasADi" in ln]
    assert p.returncode == 0 and len(lines) == 1, p.stderr
    assert "test solve: CasADi warned 5 time(s); the first: rf:jac_g_x failed: Inf detected" in lines[0]


def test_the_dfl_law_is_refused_where_it_is_singular(tmp_path):
    """A machine that delivers no active power (a synchronous condenser: MATPOWER's 118-bus
    case has 35 of 53) has I_q = 0 at the operating point, where the law (15) divides by I_q:
    the simulator's guard took over, E_f jumped from E_f0 to 0 at t = 0 and a "stable" run
    showed the guard, not the design.  The DFL controllers are refused there, naming the
    machine; a controller without the law still runs."""
    p = tmp_path / "c.toml"
    text = CASE.read_text()
    assert "Pm = { G1 = 0.3, G2 = 0.4 }" in text
    p.write_text(text.replace("Pm = { G1 = 0.3, G2 = 0.4 }", "Pm = { G1 = 0.3, G2 = 0.0 }"))
    case = symdfl.load_case(p)
    for ctl in ("paper", "robust"):
        with pytest.raises(DataError, match=r"the DFL law \(15\) divides by I_q, which is below "
                                            r"0.001 p.u. at the operating point for 1 machine\(s\): "
                                            r"G2 \(I_q = 0\)"):
            symdfl.simulate(case, "case2", ctl, t_end=0.5)
    assert symdfl.simulate(case, "case2", "avr", t_end=0.5).stable
    out = cli("simulate", str(p), "--scenario", "case2", "--controller", "paper")
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0 and "G2 (I_q = 0)" in out.stderr
