"""Certified critical clearing times (issue 15): the known answer of a classical machine against
an infinite bus through a case file, soundness against the simulated CCT and the independent
Radau reference, the independent checker, and its tamper and malformed-input tests."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import symdfl
from tests.conftest import certification_imports, tampered
from symdfl.analysis.certified import certified_cct
from symdfl.certification.cctcheck import CctRejected, check_cct_proof
from symdfl.certification.smib import smib_proof

SMIB = Path(symdfl.__file__).resolve().parent / "data" / "cases" / "smib.toml"
#: The lossy variant: resistance on the lines and a fault inside L1 (power still flows while it
#: lasts, and the network has transfer conductances: every term a, b, c of P_e is non-zero).
LOSSY = {'x = 0.4\n[[line]]\nname = "L2"': 'x = 0.4\nr = 0.04\n[[line]]\nname = "L2"',
         'location = 0.0': 'location = 0.3', 'x = 0.4\n\n[[machine]]': 'x = 0.4\nr = 0.04\n\n[[machine]]',
         'D = 0.0': 'D = 1.0'}


def equal_area_cct() -> float:
    """The equal-area CCT of the built-in smib case in closed form, from its data by hand (not by
    any symdfl code): E' from the terminal voltage and power over x_T + x_line/2, then
    delta_u = pi - asin(Pm/Pmax_post), cos delta_c = (Pm (delta_u - delta_0) + Pmax_post cos
    delta_u)/Pmax_post, t_c = sqrt(2 M (delta_c - delta_0)/Pm)."""
    Pm, Vt, V, H, w0, xdp, xT, xL = 0.9, 1.0, 1.0, 3.5, 314.159, 0.3, 0.1, 0.4
    X_pre = xT + xL / 2
    th = math.asin(Pm * X_pre / (Vt * V))                       # terminal angle
    Vtc = complex(Vt * math.cos(th), Vt * math.sin(th))
    I = (Vtc - V) / complex(0, X_pre)
    E = Vtc + 1j * xdp * I
    d0, Ep = math.atan2(E.imag, E.real), abs(E)
    Pmax_post = Ep * V / (xdp + xT + xL)
    du = math.pi - math.asin(Pm / Pmax_post)
    dc = math.acos((Pm * (du - d0) + Pmax_post * math.cos(du)) / Pmax_post)
    M = 2 * H / w0
    return math.sqrt(2 * M * (dc - d0) / Pm)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("cct")
    (d / "smib.toml").write_text(SMIB.read_text())
    lossy = SMIB.read_text()
    for a, b in LOSSY.items():
        assert a in lossy
        lossy = lossy.replace(a, b)
    (d / "lossy.toml").write_text(lossy)
    return d


@pytest.fixture(scope="module")
def proved(work):
    res = certified_cct(symdfl.load_case(work / "smib.toml"), "bolted", "none",
                        proof_path=work / "smib.proof.json")
    return res, json.loads((work / "smib.proof.json").read_text())


def test_known_answer_equal_area(proved):
    """The certified CCT comes within 2 % below the equal-area CCT (0.15666 s), and the range
    the checker verified is below it too (sound)."""
    res, _ = proved
    t_ea = equal_area_cct()
    assert abs(t_ea - 0.15666) < 1e-4                       # the hand computation itself
    assert res["checked"] and res["method"] == "energy"
    assert 0.98 * t_ea <= res["certified_cct_s"] <= res["covered_s"] < t_ea


def test_sound_against_simulation_and_reference(proved, work):
    """Certified <= simulated CCT (bisection to 1 ms), and the independent Radau reference
    keeps the machine in step (angle below 180 deg) at the certified duration."""
    from symdfl.analysis.cct import with_duration
    from symdfl.control.controllers import closed_loop_parameters
    from symdfl.grid.stages import prepare
    from symdfl.sim.reference import reference_run
    res, _ = proved
    assert res["simulated_cct_s"] is not None and res["certified_cct_s"] <= res["simulated_cct_s"]
    assert res["covered_s"] < res["simulated_unstable_s"]
    case = symdfl.load_case(work / "smib.toml")
    sc = with_duration(case.scenario("bolted"), res["covered_s"])
    prep = prepare(case, sc)
    K, _, _, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "none")
    f = sc.fault
    grid = np.concatenate([[0.0, f.t_fault], np.linspace(f.t_open, f.t_open + 3.0, 601)])
    x = reference_run(case, prep, "none", K, v0, grid)
    assert np.all(np.abs(x[:, 0]) < math.pi) and x[:, 0].max() > 2.0   # a near-critical swing


def test_lossy_damped_variant(work, tmp_path):
    """Resistance on the lines, damping and a fault inside the line (every coefficient of P_e
    and the fault-on transfer non-zero): the durations proved end below the shortest one the
    simulation finds unstable, the certified CCT is within 5 % of the simulated one, checked.
    (A tight certified CCT may exceed the simulated one by up to its 1 ms resolution: the
    simulated CCT is the bisection's stable end floored to 1 ms.)"""
    res = certified_cct(symdfl.load_case(work / "lossy.toml"), "bolted", "none",
                        proof_path=tmp_path / "lossy.json")
    assert res["checked"] and res["simulated_cct_s"] is not None
    # sound: below the shortest duration the simulation found unstable; tight: within 5 %
    assert 0.95 * res["simulated_cct_s"] <= res["certified_cct_s"]
    assert res["covered_s"] < res["simulated_unstable_s"]
    (tmp_path / "lossy.toml").write_text((work / "lossy.toml").read_text())
    assert check_cct_proof(tmp_path / "lossy.json")["certified_cct_s"] == res["certified_cct_s"]


def test_checker_accepts_and_cli_exit_codes(proved, work):
    res, _ = proved
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(work / "smib.proof.json")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "VALID" in r.stdout and f"certified CCT {res['certified_cct_s']:.3f} s" in r.stdout
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", str(work / "smib.toml"), "--scenario",
                        "bolted", "--controller", "none", "--certified", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("scenario", "controller", "certified_cct_s", "simulated_cct_s", "ratio",
                "terminal", "boxes", "wall_time_s"):
        assert key in out
    assert set(out["terminal"]) == {"c", "P_eig", "structure"}
    assert out["certified_cct_s"] == res["certified_cct_s"]


def test_check_proof_json_states_what_was_verified(proved, work):
    """`check-proof --json`: one record per file; the claim comes from the check (the
    certified CCT, the steps re-verified), a tampered claim is rejected with valid false and
    exit 1, and a missing file is a record too (no traceback)."""
    res, proof = proved
    bad = json.loads(json.dumps(proof))
    bad["claim"]["certified_cct_s"] = res["certified_cct_s"] + 0.01
    (work / "claimed.json").write_text(json.dumps(bad))
    files = [work / "smib.proof.json", work / "claimed.json", work / "absent.json"]
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", "--json", *map(str, files)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    ok, claimed, absent = json.loads(r.stdout)
    assert ok["valid"] and ok["kind"] == "cct"
    assert ok["proved"]["certified_cct_s"] == res["certified_cct_s"]
    assert ok["proved"]["steps"] == len(proof["steps"])
    assert ok["proved"]["scenario"] == "bolted" and ok["proved"]["controller"] == "none"
    assert not claimed["valid"] and "claim: certified_cct_s" in claimed["verdict"]
    assert not absent["valid"] and absent["proved"] is None
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", "--json", str(files[0])],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and [x["valid"] for x in json.loads(r.stdout)] == [True]


def _tampered(work, proof, name, edit):
    return tampered(work, proof, name, edit, check_cct_proof, CctRejected)


def _shrink(p, k):
    lo, hi = p["steps"][k][2], p["steps"][k][3]
    for i in range(2):
        m, r = (lo[i] + hi[i]) / 2, (hi[i] - lo[i]) / 2 * 0.99
        lo[i], hi[i] = m - r, m + r


def test_mutations_are_rejected_with_the_step_named(proved, work):
    """An enclosure shrunk by 1 %, one step's box edited, the terminal level raised (this
    format's 'P'), a step removed, the claim raised, the case file edited: each rejected, and
    the message names what failed."""
    _, proof = proved
    k = len(proof["steps"]) // 2
    assert f"step {k - 1}: its image is not inside the box of step {k}" in _tampered(
        work, proof, "shrunk", lambda p: _shrink(p, k))

    def move_Y(p):
        p["steps"][k][4][1] += 0.5 * (p["steps"][k][5][1] - p["steps"][k][4][1]) + 1e-3
    assert f"step {k}: the a-priori enclosure fails" in _tampered(work, proof, "Y", move_Y)

    def raise_level(p):
        p["terminal"]["W_c"] = p["terminal"]["W_c"] + 0.01
    assert "terminal region: W(" in _tampered(work, proof, "level", raise_level)
    assert f"step {k}: t = " in _tampered(work, proof, "gap", lambda p: p["steps"].pop(k))

    def claim(p):
        p["claim"]["certified_cct_s"] += 0.001
    assert "claim: certified_cct_s" in _tampered(work, proof, "claim", claim)

    def longer(p):                                   # extra steps past the region's edge
        last = p["steps"][-1]
        p["steps"].append([last[0] + last[1], last[1], *last[2:]])
    assert "not inside" in _tampered(work, proof, "longer", longer)
    # the case file edited (a comment: the numbers are the same, the hash is not)
    edited = work / "edited"
    edited.mkdir(exist_ok=True)
    (edited / "smib.toml").write_text((work / "smib.toml").read_text() + "# edited\n")
    (edited / "p.json").write_text(json.dumps(proof))
    with pytest.raises(CctRejected, match="sha256 .* differs"):
        check_cct_proof(edited / "p.json")


@pytest.mark.parametrize("edit, msg", [
    (lambda p: p.pop("steps"), "field 'steps' missing"),
    (lambda p: p.update(steps=[]), "steps: a non-empty list"),
    (lambda p: p["steps"][3].__setitem__(1, "0.0001"), "step 3.h: a finite number"),
    (lambda p: p["steps"][3].__setitem__(1, -1e-4), "step 3: h = "),
    (lambda p: p["steps"][2].__setitem__(2, [1.0]), "step 2.X: two lists of 2 numbers"),
    (lambda p: p["steps"][2].__setitem__(3, [0.0, 0.0]), "lower bound"),
    (lambda p: p["steps"][0].__setitem__(5, [float("nan"), 1.0]), "a finite number"),
    (lambda p: p.update(format="other"), "not a symdfl-cct-smib-v1 proof"),
    (lambda p: p.update(controller="paper"), "covers the controller 'none'"),
    (lambda p: p.update(scenario="nosuch"), "case: .*no scenario named 'nosuch'"),
    (lambda p: p["case"].update(file="../smib.toml"), "case.file: a file name"),
    (lambda p: p["terminal"].update(phi_hi=4.0), "within \\[-pi, pi\\]"),
])
def test_malformed_proofs_are_named(proved, work, edit, msg):
    _, proof = proved
    p = json.loads(json.dumps(proof))
    edit(p)
    path = work / "bad.json"
    path.write_text(json.dumps(p).replace("NaN", "NaN"))
    with pytest.raises(CctRejected, match=msg):
        check_cct_proof(path)


def test_not_json_and_cli_rejection(work):
    bad = work / "garbage.json"
    bad.write_text("{not json")
    with pytest.raises(CctRejected, match="not readable as JSON"):
        check_cct_proof(bad)
    wrong = work / "wrong.json"
    wrong.write_text(json.dumps({"format": "symdfl-cct-smib-v1", "case": {"file": "smib.toml"}}))
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(wrong)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "REJECTED" in r.stdout and "Traceback" not in r.stdout + r.stderr


def test_outside_the_methods_is_named(work):
    """The energy method refuses a controller or a flux-decay case, each with the reason; bad
    numbers are named."""
    case = symdfl.load_case(work / "smib.toml")
    with pytest.raises(symdfl.DataError, match="DFL controllers .* 'none'"):
        certified_cct(case, "bolted", "avr")
    for kw in ({"budget_s": 0}, {"budget_s": float("nan")}, {"h": 1.0}, {"piece_s": -1},
               {"structure": "diagonal"}, {"pieces": 0}, {"pieces": 2.5}):
        with pytest.raises(symdfl.DataError, match=next(iter(kw))):
            certified_cct(case, "bolted", "none", **kw)
    with pytest.raises(symdfl.DataError, match="--out: the DFL proof files .* nominal plant"):
        certified_cct(symdfl.load_case(), "case1", "paper", robust=True, proof_path=work / "x.json")
    with pytest.raises(symdfl.DataError, match="not read from one"):
        smib_proof(symdfl.loads_case((work / "smib.toml").read_text(), "<string>"), "bolted")


def test_checker_shares_only_the_case_parser():
    """cctcheck and its cctplant import the standard library, python-flint, the case parser and
    the error classes: nothing of the producer (no casadi, numpy, grid, symbolic, interval,
    smib)."""
    mods = certification_imports("cctcheck.py", "cctplant.py", "proofread.py")
    allowed = {"__future__", "hashlib", "json", "math", "dataclasses", "fractions", "pathlib",
               "flint", "..data.load", "..errors", ".cctplant", ".proofread"}
    assert mods <= allowed, mods - allowed


def test_main_job_reports_certified_against_simulated(work, tmp_path):
    """`symdfl run` on the classical example: the certified-CCT table has the energy method's
    row, certified <= simulated, ratio printed."""
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "run", str(work / "smib.toml"), "--out",
                        str(tmp_path / "rep")], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = (tmp_path / "rep" / "report.md").read_text()
    assert "## Certified critical clearing times" in rep
    row = next(ln for ln in rep.splitlines() if ln.startswith("| bolted | none |") and "energy" in ln)
    cells = [c.strip() for c in row.strip("|").split("|")]
    sim, cert, ratio = float(cells[2]), float(cells[3]), float(cells[4])
    assert cert <= sim and abs(ratio - cert / sim) < 1e-3 and ratio >= 0.95
    assert "no identity was compared" in rep            # every machine classical


def test_cli_all_and_flag_errors(work):
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", str(work / "smib.toml"), "--all",
                        "--controllers", "none", "--certified", "--json"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["certified"]
    assert [(x["scenario"], x["controller"]) for x in rows] == [("bolted", "none")]
    for args, msg in ((["--robust"], "--robust, --budget, --gains, --structure, --pieces: only with --certified"),
                      (["--certified", "--gains", "paper"], "--gains: with a DFL controller"),
                      (["--certified", "--budget", "nan"], "--budget: a positive number of seconds"),
                      (["--certified", "--budget", "-1"], "--budget: a positive number of seconds"),
                      (["--certified", "--pieces", "0"], "--pieces: a whole number"),
                      (["--certified", "--all", "--pieces", "2"], "--gains, --pieces: with --certified"),
                      (["--certified", "--out", "/nonexistent/dir/p.json"], "--out: directory")):
        r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", str(work / "smib.toml"),
                            "--scenario", "bolted", "--controller", "none", *args],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode != 0 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_dfl_tube_one_piece_is_sound():
    """Case 1 with the printed gains, a budget of one round of two pieces (two worker
    processes): both consecutive ranges of durations are proved (the plant survives every
    duration in them), the certified CCT rounds down to 0 ms below the simulated 0.25 s, and the
    fast estimate lies below the simulated CCT."""
    case = symdfl.load_case()
    res = certified_cct(case, "case1", "paper", budget_s=1.0, piece_s=1e-4, pieces=2)
    assert res["method"] == "tube" and not res["checked"]
    assert res["proved_range_s"] == pytest.approx([1e-6, 1e-6 + 2e-4])
    assert res["covered_s"] == pytest.approx(2e-4) and "2 at a time" in res["reason"]
    assert res["certified_cct_s"] == 0.0 and res["simulated_cct_s"] == 0.25
    assert res["terminal"]["c"] > 0 and len(res["terminal"]["P_eig"]) == 6
    assert 0 < res["fast_estimate_s"] < res["simulated_cct_s"]


def test_threads_give_the_same_proof(work):
    """Four threads producing the same proof get identical steps (CasADi builds are locked,
    python-flint's precision is set once)."""
    from concurrent.futures import ThreadPoolExecutor
    case = symdfl.load_case(work / "smib.toml")
    with ThreadPoolExecutor(4) as ex:
        proofs = list(ex.map(lambda _: smib_proof(case, "bolted", t_max=0.05), range(4)))
    assert all(p["steps"] == proofs[0]["steps"] for p in proofs[1:])
    assert proofs[0]["claim"]["covered_s"] == pytest.approx(0.05)


def test_fault_inside_the_line_against_the_reference(work, tmp_path):
    """A fault at mid-line (power still flows while it lasts): the proved durations end below
    the bisection's unstable end, and the independent Radau reference stays in step at the
    longest proved duration."""
    from symdfl.analysis.cct import with_duration
    from symdfl.control.controllers import closed_loop_parameters
    from symdfl.grid.stages import prepare
    from symdfl.sim.reference import reference_run
    text = (work / "smib.toml").read_text().replace("location = 0.0", "location = 0.5")
    (tmp_path / "mid.toml").write_text(text)
    case = symdfl.load_case(tmp_path / "mid.toml")
    res = certified_cct(case, "bolted", "none")
    assert res["checked"] and res["covered_s"] < res["simulated_unstable_s"]
    assert res["certified_cct_s"] <= res["simulated_cct_s"] + 1e-3
    sc = with_duration(case.scenario("bolted"), res["covered_s"])
    prep = prepare(case, sc)
    K, _, _, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "none")
    grid = np.concatenate([[0.0, sc.fault.t_fault], np.linspace(sc.fault.t_open, sc.t_end, 801)])
    x = reference_run(case, prep, "none", K, v0, grid)
    assert np.all(np.abs(x[:, 0]) < math.pi)


def test_reclosing_line(work, tmp_path):
    """The line recloses 0.6 s after the clearing: the proof carries a level of the open
    network's energy region that lies inside the reclosed network's, the checker re-proves the
    inclusion (its own subdivision), the durations proved end below the simulation's unstable
    one; a reclosed level lowered by 0.5 or a missing reclosed region is rejected."""
    text = (work / "smib.toml").read_text().replace("t_open = 0.2 }", "t_open = 0.2, t_reclose = 0.8 }")
    (tmp_path / "smib.toml").write_text(text)
    case = symdfl.load_case(tmp_path / "smib.toml")
    res = certified_cct(case, "bolted", "none", proof_path=tmp_path / "p.json")
    assert res["checked"] and res["covered_s"] < res["simulated_unstable_s"]
    assert res["certified_cct_s"] >= 0.95 * res["simulated_cct_s"]
    proof = json.loads((tmp_path / "p.json").read_text())
    assert "reclosed" in proof["terminal"]
    assert check_cct_proof(tmp_path / "p.json")["certified_cct_s"] == res["certified_cct_s"]

    def lower(p):
        p["terminal"]["reclosed"]["W_c"] -= 0.5
    assert "not proved inside the reclosed" in _tampered(tmp_path, proof, "lowered", lower)
    assert "has no region of the reclosed" in _tampered(
        tmp_path, proof, "missing", lambda p: p["terminal"].pop("reclosed"))


def test_all_picks_the_certifiable_controllers(work):
    """`cct --certified --all` without --controllers runs the controllers that have a certified
    CCT (here 'none' of the classical example, not avr or avr_pss); one that has none, asked
    for by name, is one line naming it."""
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", str(work / "smib.toml"), "--all",
                        "--certified", "--json"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert [x["controller"] for x in json.loads(r.stdout)["certified"]] == ["none"]
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", str(work / "smib.toml"), "--all",
                        "--certified", "--controllers", "none,avr"], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 2 and "--controllers: 'avr':" in r.stderr and "Traceback" not in r.stderr


def test_built_in_case_proof_is_checked_anywhere(tmp_path):
    """`cct smib --certified --out` on the built-in case, then `check-proof` in another folder:
    the checker finds the built-in case file by the name the proof gives (and checks its
    sha256)."""
    out = tmp_path / "p.json"
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", "smib", "--scenario", "bolted",
                        "--controller", "none", "--certified", "--out", str(out)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    proof = json.loads(out.read_text())
    assert proof["case"]["file"] == "smib.toml"
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0 and "VALID" in r.stdout, r.stdout + r.stderr
    proof["case"]["sha256"] = "0" * 64
    out.write_text(json.dumps(proof))
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 1 and "differs" in r.stdout
