"""The DFL certified-CCT proof file and its independent checker (issue 15).

The proofs here are of the built-in case 1 with the line reclosed 10 ms after the clearing
instead of 0.75 s (the same plant, network stages and law; a short tube, so that producing and
re-checking a proof takes seconds), and one piece of fault durations [1 µs, 101 µs].
"""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("flint")

import symdfl  # noqa: E402
from tests.conftest import certification_imports, tampered  # noqa: E402
from symdfl.analysis.certified import certified_cct  # noqa: E402
from symdfl.certification.cctplant import CctRejected  # noqa: E402
from symdfl.certification.dflcheck import check_dfl_proof, verdict_text  # noqa: E402
from symdfl.data.load import builtin_case_path  # noqa: E402

CASE1 = 'fault = { line = "L12a", location = 0.2, t_fault = 0.1, t_open = 0.25, t_reclose = 1.0 }'


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("dfl")
    text = builtin_case_path("wang1997").read_text()
    assert CASE1 in text
    (d / "short.toml").write_text(text.replace(CASE1, CASE1.replace("t_reclose = 1.0",
                                                                    "t_reclose = 0.26")))
    return d


@pytest.fixture(scope="module")
def proved(work):
    case = symdfl.load_case(work / "short.toml")
    res = certified_cct(case, "case1", "paper", budget_s=0.1, pieces=1,
                        proof_path=work / "p.json")
    return res, json.loads((work / "p.json").read_text())


def _tampered(work, proof, name, edit):
    return tampered(work, proof, name, edit, check_dfl_proof, CctRejected)


def test_the_proof_is_rechecked_and_sound(proved, work):
    """The producer's proof passes the independent checker; what the checker verified (the
    durations, the steps, the gains) is what the verdict states, and it is sound against the
    simulation: the durations proved end below the shortest one the bisection finds unstable."""
    res, proof = proved
    assert res["checked"] and res["method"] == "tube"
    got = check_dfl_proof(work / "p.json")
    lo, hi = got["durations_s"]
    assert float(lo) == 1e-6 and float(hi) >= 1.01e-4
    assert got["certified_cct_s"] == res["certified_cct_s"] == proof["claim"]["certified_cct_s"]
    assert got["steps"] > 100 and got["pieces"] == 1
    from symdfl.control.controllers import controller_gains
    assert got["K"] == controller_gains(symdfl.load_case(), "paper").tolist()
    assert float(hi) < res["simulated_unstable_s"]
    text = verdict_text(got)
    assert "K = [-40.19, -13.24, 84.58; -31.07, -12.71, 77.89] (the case's printed gains)" in text
    assert "[1e-06, 0.000101]" in text
    assert got["controller"] == "paper"
    assert "reclosed 0.01 s after the clearing" in text


def test_mutations_are_rejected_with_the_part_named(proved, work):
    _, proof = proved

    def shrink(p):                        # an enclosure shrunk by 1 %
        for b in p["pieces"][0]["checkpoints"][0]["r"]:
            b[1] *= 0.99
    assert "pieces[0].checkpoints[0]: the enclosure of the fault segment is not inside" in \
        _tampered(work, proof, "shrunk", shrink)

    def move(p):                          # one checkpoint's set moved
        p["pieces"][0]["checkpoints"][1]["m"][0] += 1e-6
    assert "pieces[0].checkpoints[1]: the enclosure of the arc segment" in \
        _tampered(work, proof, "moved", move)

    def edit_P(p):
        P = p["terminal"]["P"]
        P[0][1] *= 1.01
        P[1][0] = P[0][1]
    assert "terminal region" in _tampered(work, proof, "P", edit_P)

    def raise_c(p):
        p["terminal"]["c"] *= 4
    assert "terminal region" in _tampered(work, proof, "c", raise_c)

    def claim(p):
        p["claim"]["certified_cct_s"] += 0.001
    assert "claim: certified_cct_s" in _tampered(work, proof, "claim", claim)

    def cut(p):                           # the checkpoint inside the region removed
        p["pieces"][0]["checkpoints"].pop()
    assert "pieces[0]" in _tampered(work, proof, "cut", cut)

    def widen(p):                         # the last set widened out of the region
        for b in p["pieces"][0]["checkpoints"][-1]["r"]:
            b[1] = b[1] * 100 + 1e-3
    assert "the last set is not inside the terminal region" in _tampered(work, proof, "wide", widen)

    def rename(p):
        p["pieces"][0]["checkpoints"][2]["stage"] = "reclosed"
    assert "checkpoints[2]: expected the open segment" in _tampered(work, proof, "stage", rename)

    def x0(p):
        p["operating_point"]["x0"][0] += 1e-6
    assert "operating point" in _tampered(work, proof, "x0", x0)

    def gains(p):                         # another plant: its region is not certified
        p["K"][0][2] *= 1.5
    assert _tampered(work, proof, "K", gains)

    def gap(p):                           # a second piece after a gap of durations
        second = json.loads(json.dumps(p["pieces"][0]))
        second["d"] = p["pieces"][0]["d"] + 2 * p["pieces"][0]["w"]
        p["pieces"].append(second)
    assert "pieces[1]: starts at" in _tampered(work, proof, "gap", gap)

    def late(p):                          # durations from 0.2 s: no CCT
        p["pieces"][0]["d"] = 0.2
    assert "pieces[0]: starts at 0.2 s" in _tampered(work, proof, "late", late)


def test_an_edited_case_file_is_rejected(proved, work, tmp_path):
    _, proof = proved
    (tmp_path / "short.toml").write_text((work / "short.toml").read_text() + "\n# edited\n")
    (tmp_path / "p.json").write_text(json.dumps(proof))
    with pytest.raises(CctRejected, match="sha256 .* differs"):
        check_dfl_proof(tmp_path / "p.json")


@pytest.mark.parametrize("edit, msg", [
    (lambda p: p.update(format="symdfl-cct-dfl-v0"), "not a symdfl-cct-dfl-v1 proof"),
    (lambda p: p.update(precision_bits=53), "precision_bits"),
    (lambda p: p.pop("pieces"), "field 'pieces' missing"),
    (lambda p: p.update(pieces=[]), "pieces: none"),
    (lambda p: p.update(K=[[1.0, 2.0, 3.0]]), "K: 2 rows"),
    (lambda p: p["terminal"].update(P=[[1.0]]), "terminal.P"),
    (lambda p: p["terminal"].update(stage="open"), "final network 'reclosed'"),
    (lambda p: p.update(Td0_uncertainty=0.1), "nominal plant"),
    (lambda p: p["method"].update(h=0), "method.h: a positive number"),
    (lambda p: p["method"].update(h="1e-4"), "method.h: a finite number"),
    (lambda p: p["method"].update(h=1e-300), "method.h: 1e-300 outside"),   # would never end
    (lambda p: p["method"].update(check_every=1e-300), "method.check_every: 1e-300 outside"),
    (lambda p: p["method"].update(h_switch=1.0), "method.h_switch: 1.0 outside"),
    (lambda p: p["method"].update(r0=1e300), "method.r0: 1e\\+300 outside"),
    (lambda p: p["pieces"][0].update(d=1e300), "d in \\(0, 600\\] s"),
    (lambda p: p["pieces"][0].update(w=float("inf")), "a finite number"),
    (lambda p: p["pieces"][0]["checkpoints"][0]["r"][0].__setitem__(1, -1.0), "negative radius"),
    (lambda p: p["pieces"][0]["checkpoints"][0]["m"].pop(), "checkpoints\\[0\\].m: a list of 6"),
    (lambda p: p["pieces"][0]["checkpoints"][0]["A"][0].__setitem__(0, float("nan")),
     "a finite number"),
    (lambda p: p["pieces"][0].update(checkpoints=[]), "a non-empty list"),
    (lambda p: p.update(scenario="nope"), "case: .*nope"),
])
def test_malformed_proofs_are_named(proved, work, edit, msg):
    _, proof = proved
    p = json.loads(json.dumps(proof))
    edit(p)
    path = work / "bad.json"
    path.write_text(json.dumps(p))
    with pytest.raises(CctRejected, match=msg):
        check_dfl_proof(path)


def test_not_json_and_cli(proved, work):
    bad = work / "garbage.json"
    bad.write_text("{not json")
    with pytest.raises(CctRejected, match="not readable as JSON"):
        check_dfl_proof(bad)
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", "--json",
                        str(work / "p.json"), str(bad)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    ok, rejected = json.loads(r.stdout)
    assert ok["valid"] and ok["proved"]["certified_cct_s"] == proved[0]["certified_cct_s"]
    assert ok["proved"]["steps"] > 100
    assert not rejected["valid"] and "REJECTED" in rejected["verdict"]


def test_the_checkers_plant_is_the_pipelines():
    """Two implementations of the closed loop agree: the checker's (typed from (1)-(10) and
    (15), exact networks, its own power flow) and the pipeline's (CasADi derivation), at the
    operating point and at random states of every stage of case 1, limiter active or not."""
    from flint import arb
    from symdfl.certification import dflplant
    from symdfl.certification.ballsx import BallFunction
    from symdfl.certification.clearing import stage_flows
    from symdfl.control.controllers import controller_gains
    from symdfl.grid.stages import prepare
    import casadi as ca
    case = symdfl.load_case()
    K = controller_gains(case, "paper")
    par = dflplant.parameters(case, "case1", K.tolist())
    prep = prepare(case, "case1")
    op = par["op"]
    np.testing.assert_allclose([float(v.mid()) for v in op["delta0"]], prep.op.delta0, atol=1e-12)
    np.testing.assert_allclose([float(v.mid()) for v in op["Eq_p0"]], prep.op.Eq_p0, atol=1e-12)
    x, q, xdot, _ = dflplant.closed_loop(case.n)
    f = BallFunction(ca.Function("f", [x, q], [xdot]))
    flows, stages, x0 = stage_flows(case, "case1", "paper", K)
    rng = np.random.default_rng(3)
    for flow, st in zip(flows, stages):
        for trial in range(4):
            xs = x0 + (rng.normal(size=x0.size) * [0.3, 0.3, 2, 2, 0.1, 0.1] if trial else 0)
            mine = [float(v.mid()) for v in f([arb(v) for v in xs], par[st.name])[0]]
            theirs = [float(v.mid()) for v in flow.f([arb(v) for v in xs])[0]]
            np.testing.assert_allclose(mine, theirs, atol=1e-11, err_msg=st.name)


def _ball_replayed(F, x, q):
    """The checker's instruction list replayed one operation at a time (its tables): the
    reference for BallFunction's generated replay."""
    import casadi as ca
    from flint import arb
    w, out, dec = [arb(0)] * F.n_work, [arb(0)] * F.n_out, True
    for op, o, a in F.code:
        if op == ca.OP_CONST:
            w[o] = a
        elif op == ca.OP_INPUT:
            w[o] = (x, q)[a[0]][a[1]]
        elif op == ca.OP_OUTPUT:
            out[o] = w[a]
        elif op == ca.OP_ASSIGN:
            w[o] = w[a]
        elif len(a) == 3:
            u, v = w[a[1]], w[a[2]]
            w[o] = a[0](u, v)
            dec &= not (op in (ca.OP_LT, ca.OP_LE) and w[o].rad() > 0 or
                        op in (ca.OP_FMIN, ca.OP_FMAX) and not (u <= v or v <= u))
        else:
            w[o] = a[0](w[a[1]])
    return out, dec


def test_generated_ball_replay_equals_the_instruction_loop():
    """The checker's BallFunction runs its instruction list as one generated Python function:
    the same balls (midpoints and radii, exactly) and the same verdict on the comparisons as
    the operations replayed one by one, for its f, J and G = d(J f)/dx of case 1 on every
    stage, on a point, a small box and a box that straddles the limiter."""
    from flint import arb
    from symdfl.certification import dflplant
    from symdfl.certification.dfltube import _functions
    from symdfl.control.controllers import controller_gains
    case = symdfl.load_case()
    par = dflplant.parameters(case, "case1", controller_gains(case, "paper").tolist())
    x0 = [float(v.mid()) for v in par["op"]["delta0"]] + [0.0, 0.0] + \
        [float(v.mid()) for v in par["op"]["Eq_p0"]]
    verdicts = set()
    for F in _functions(case.n)[:3]:
        for stage in ("prefault", "fault"):
            for rad in (0.0, 1e-6, 0.05):
                X = [arb(v, rad) for v in x0]
                got, ref = F(X, par[stage]), _ball_replayed(F, X, par[stage])
                assert got[1] == ref[1]
                verdicts.add(got[1])
                assert [(v.mid(), v.rad()) for v in got[0]] == [(v.mid(), v.rad()) for v in ref[0]]
    assert verdicts == {True, False}


def test_checker_shares_only_the_case_parser():
    """The DFL checker's modules import the standard library, numpy, python-flint, CasADi (its
    differentiation engine, over its own formulas), the case parser, the error classes and each
    other: nothing of the producer."""
    own = ("dflcheck.py", "dflplant.py", "dfltube.py", "dflregion.py", "ballsx.py", "cctplant.py",
           "proofread.py")
    mods = certification_imports(*own)
    allowed = {"__future__", "hashlib", "json", "math", "dataclasses", "fractions", "pathlib",
               "functools", "flint", "numpy", "casadi", "..data.load", "..errors",
               "..concurrency"} | {                 # CasADi's global build lock only
        "." + n.removesuffix(".py") for n in own}
    assert mods <= allowed, mods - allowed


def test_threads_check_the_same(proved, work):
    """Two threads checking the same proof at once (CasADi builds under its lock): the same
    verdict as one alone."""
    from concurrent.futures import ThreadPoolExecutor
    alone = check_dfl_proof(work / "p.json")
    with ThreadPoolExecutor(2) as ex:
        both = list(ex.map(lambda _: check_dfl_proof(work / "p.json"), range(2)))
    assert both[0] == both[1] == alone


def test_out_is_refused_where_the_checker_cannot_check():
    """`--out` with a case the DFL checker does not cover (loads) is refused before any work,
    naming why; so is `--robust` (the checker covers the nominal plant)."""
    case = symdfl.load_case("ieee39")
    with pytest.raises(symdfl.DataError, match="--out: .*loads at"):
        certified_cct(case, case.scenarios[0].name, "robust", proof_path="x.json")
    with pytest.raises(symdfl.DataError, match="--out: the DFL proof files .* nominal"):
        certified_cct(symdfl.load_case(), "case1", "paper", robust=True, proof_path="x.json")


def test_out_is_refused_for_a_case_not_read_from_a_file(work):
    from symdfl.data.load import loads_case
    case = loads_case((work / "short.toml").read_text(), source="<text>")
    with pytest.raises(symdfl.DataError, match="--out: .*not read from a file"):
        certified_cct(case, "case1", "paper", proof_path=work / "y.json")
