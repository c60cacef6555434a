"""Fuzz tests (hypothesis, derandomized so CI is repeatable; SYMDFL_FUZZ_EXAMPLES=N for a
longer run on demand, SYMDFL_FUZZ_RANDOM=1 for fresh random examples).

* Case files: the values and the structure of the built-in wang1997 case are mutated (nan,
  infinities, 1e+-300, zero, wrong types, deleted fields and entries) and ``powerflow`` and
  ``design`` are run through the command line's ``main``: the exit status is one of the
  documented ones, stderr carries at most one line that is not a warning and never a traceback,
  and any JSON printed parses without NaN or Infinity.
* Certificates: the structure of a valid certificate is mutated (its digest recomputed, so the
  checker has to look inside) and the checker must say VALID or REJECTED, never raise.
"""

import contextlib
import copy
import functools
import io
import json
import math
import os
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from symdfl.certification.proofcheck import Rejected, check, payload_digest
from symdfl.cli import main

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "symdfl" / "data" / "cases" / "wang1997.toml"
BASE = tomllib.loads(CASE.read_text())
EXAMPLES = int(os.environ.get("SYMDFL_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                derandomize="SYMDFL_FUZZ_RANDOM" not in os.environ,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
#: The exit statuses of the command line (symdfl/cli/__init__.py).
EXIT = {0, 1, 2, 3, 4, 5}


# ---------------------------------------------------------------------------- a TOML writer

def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(d: dict) -> str:
    """Top-level tables and arrays of tables as sections; everything below them inline."""
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.append(f"[{json.dumps(k)}]")
            out += [f"{json.dumps(a)} = {_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                out.append(f"[[{json.dumps(k)}]]")
                out += [f"{json.dumps(a)} = {_value(b)}" for a, b in x.items()]
        else:
            out.append(f"{json.dumps(k)} = {_value(v)}")
    return "\n".join(out) + "\n"


def test_the_toml_writer_round_trips():
    assert tomllib.loads(to_toml(BASE)) == BASE


# ---------------------------------------------------------------------------- mutations

def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


VALUES = st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 0, 0.0,
                          1e-300, -1.0, 10 ** 30, "x", "", True, [], {}, [1, 2], {"a": 1}])


def _mutate(doc, path, how, value):
    d = copy.deepcopy(doc)
    if not path:
        return d
    parent = d
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if how == "delete":
        del parent[last]
    elif how == "duplicate" and isinstance(parent, list):
        parent.insert(last, copy.deepcopy(parent[last]))
    else:
        parent[last] = value
    return d


@st.composite
def mutated_cases(draw):
    doc = BASE
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths[1:]))
        doc = _mutate(doc, path, draw(st.sampled_from(["value", "value", "delete", "duplicate"])),
                      draw(VALUES))
    return doc


def run_cli(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(args)
        except SystemExit as exc:            # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def _no_nan(text):
    def bad(c):
        raise AssertionError(f"JSON has {c}")
    return json.loads(text, parse_constant=bad)


@FUZZ
@given(doc=mutated_cases())
def test_mutated_case_files_give_one_clear_line(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("fuzz") / "case.toml"
    try:
        path.write_text(to_toml(doc))
    except TypeError:                        # a structure TOML cannot hold
        return
    for command in ("powerflow", "design"):
        rc, out, err = run_cli([command, str(path), "--json"])
        assert rc in EXIT, (rc, err)
        lines = [ln for ln in err.strip().splitlines() if ln]
        assert "Traceback" not in err
        assert all(ln.startswith("symdfl: ") for ln in lines), err
        assert len([ln for ln in lines if not ln.startswith("symdfl: warning:")]) <= 1, err
        if rc == 0 or (command == "design" and rc == 3):
            _no_nan(out)
        if rc == 2 and lines:
            assert str(path) in lines[-1] or "--" in lines[-1], lines[-1]


@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_as_a_case_file(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "case.toml"
    path.write_bytes(data)
    rc, out, err = run_cli(["powerflow", str(path), "--json"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


# ---------------------------------------------------------------------------- certificates

def _beside(tmp_path_factory, doc: dict, case: Path) -> Path:
    """``doc`` written as JSON in a fresh folder, next to a copy of ``case``."""
    d = tmp_path_factory.mktemp("proof")
    (d / case.name).write_bytes(case.read_bytes())
    p = d / "p.json"
    p.write_text(json.dumps(doc))
    return p


CERT = json.loads((ROOT / "proofs" / "wang1997_designed.json").read_text())
JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) |
                    st.sampled_from(["1/0", "x", "", "1e999", "-1/3", "9" * 50]),
                    lambda inner: st.lists(inner, max_size=4) |
                    st.dictionaries(st.text(max_size=5), inner, max_size=4), max_leaves=8)


@functools.cache
def _lumped_cert() -> dict:
    """A lumped certificate of the built-in case (the compositional test's)."""
    import tempfile
    from symdfl.certification.certify import certify
    from symdfl.data.load import load_case
    d = Path(tempfile.mkdtemp())
    (d / CASE.name).write_bytes(CASE.read_bytes())
    certify(load_case(d / CASE.name), "designed", out=d / "c.json", case_file=d / CASE.name,
            lmi_form="compositional")
    return json.loads((d / "c.json").read_text())


@st.composite
def mutated_certificates(draw):
    """(lumped?, a valid per-channel or lumped certificate with 1-3 mutations)."""
    lumped = draw(st.booleans())
    doc = _lumped_cert() if lumped else CERT
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p and p[0] != "digest"]
        path = draw(st.sampled_from(paths))
        doc = _mutate(doc, path, draw(st.sampled_from(["value", "delete", "duplicate"])),
                      draw(JSON))
    return lumped, doc


@FUZZ
@given(case=mutated_certificates())
def test_mutated_certificates_are_valid_or_rejected(tmp_path_factory, case):
    """Both stand-alone checkers (per-channel, lumped) say VALID or Rejected, never raise."""
    from symdfl.certification import lumpedcheck
    lumped, doc = case
    if isinstance(doc.get("case"), dict) and "file" in doc["case"]:
        doc["case"]["file"] = CASE.name
    doc["digest"] = payload_digest(doc)
    p = _beside(tmp_path_factory, doc, CASE)
    try:
        verdict = (lumpedcheck.check if lumped else check)(p)
    except Rejected as exc:              # the checkers share certparse's Rejected
        assert str(exc)
        return
    assert "VALID" in verdict            # a mutation that changed nothing checked (e.g. a claim)


# ------------------------------------------------------------------ certified-CCT proofs

@functools.cache
def _cct_proof() -> dict:
    """A short proof of the classical example (0.02 s of durations, 200 steps)."""
    from symdfl.certification.smib import smib_proof
    from symdfl.data.load import load_case
    return smib_proof(load_case(ROOT / "symdfl" / "data" / "cases" / "smib.toml"), "bolted", t_max=0.02)


@st.composite
def mutated_cct_proofs(draw):
    doc = _cct_proof()
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        doc = _mutate(doc, path, draw(st.sampled_from(["value", "delete", "duplicate"])),
                      draw(JSON | st.floats()))
    return doc


@FUZZ
@given(doc=mutated_cct_proofs())
def test_mutated_cct_proofs_are_valid_or_rejected(tmp_path_factory, doc):
    """The checker says VALID or CctRejected, never raises anything else; and whatever it
    accepts never certifies more than the equal-area CCT of the example (0.15666 s)."""
    from symdfl.certification.cctcheck import CctRejected, check_cct_proof
    if isinstance(doc.get("case"), dict) and "file" in doc["case"]:
        doc["case"]["file"] = "smib.toml"
    p = _beside(tmp_path_factory, doc, ROOT / "symdfl" / "data" / "cases" / "smib.toml")
    try:
        proved = check_cct_proof(p)
    except CctRejected as exc:
        assert str(exc)
        return
    assert proved["durations_s"] < 0.15666
