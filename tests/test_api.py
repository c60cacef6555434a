"""The public API at the top level: every name exists, the pipeline runs from it, and every
error it raises on purpose is a SymdflError."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import symdfl

ROOT = Path(__file__).resolve().parents[1]


def test_every_exported_name_exists():
    for name in symdfl.__all__:
        assert hasattr(symdfl, name), name
    for name in ("load_case", "solve_power_flow", "derive", "audit", "design", "certify",
                 "check_certificate", "simulate", "critical_clearing_time", "compare"):
        assert callable(getattr(symdfl, name)) and getattr(symdfl, name).__doc__


def test_the_pipeline_from_the_top_level(tmp_path):
    case = symdfl.load_case("wang1997")
    op = symdfl.solve_power_flow(case, case.operating_points[0])
    assert isinstance(op, symdfl.OperatingPoint) and abs(np.degrees(op.delta0[0]) - 60.873) < 1e-3
    assert isinstance(symdfl.derive(case.n), symdfl.DFLDerivation)
    des = symdfl.design(case)
    assert isinstance(des, symdfl.DesignResult) and des.solved
    cert = symdfl.certify(case, "designed", out=tmp_path / "c.json")
    assert isinstance(cert, symdfl.CertifyResult) and cert.feasible
    assert "VALID" in symdfl.check_certificate(tmp_path / "c.json")
    tr = symdfl.simulate(case, "case2", "robust")
    assert isinstance(tr, symdfl.Trajectory) and tr.stable
    cct = symdfl.critical_clearing_time(case, "case1", "none")
    assert cct["cct_s"] is not None and 0 < cct["cct_s"] < 0.25
    cmp = symdfl.compare(case, ["none", "paper"], scenarios=["case2"], with_cct=False, workers=1)
    assert isinstance(cmp, symdfl.Comparison) and len(cmp.rows) == 2


def test_errors_come_from_one_hierarchy(tmp_path):
    case = symdfl.load_case("wang1997")
    for call in (lambda: symdfl.load_case(tmp_path / "none.toml"),
                 lambda: symdfl.simulate(case, "nope", "paper"),
                 lambda: symdfl.simulate(case, "case1", "pss"),
                 lambda: symdfl.design(symdfl.load_case("wscc9"), reading="nope"),
                 lambda: symdfl.certify(case, "nope.json")):
        with pytest.raises(symdfl.SymdflError):
            call()
    shutil.copy(ROOT / "symdfl" / "data" / "cases" / "wang1997.toml", tmp_path / "wang1997.toml")
    d = json.loads((ROOT / "proofs" / "wang1997_designed.json").read_text())
    d["case"]["file"] = "wang1997.toml"
    d["P"][0][0] = "1/0"
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(symdfl.CertificateError, match="REJECTED"):
        symdfl.check_certificate(tmp_path / "bad.json")


def test_options_are_validated_and_part_of_the_cache_key():
    with pytest.raises(symdfl.DataError, match="options: h_max: must be finite and > 0"):
        symdfl.SimOptions(h_max=float("nan"))
    for field in ("rodas_max_n", "rk4_auto_max_steps", "dopri_tol", "sparse_min_n"):
        for bad in (float("nan"), float("inf"), 0, -1):
            with pytest.raises(symdfl.DataError, match=f"options: {field}: must be finite and > 0"):
                symdfl.SimOptions(**{field: bad})
    # a count is a whole number (a float reached range() or CasADi's sym deep inside the
    # build), and a baked count is bounded (the generated code grows with it)
    for field, bad in (("rodas_roll", 2.5), ("rodas_stages", 2.5), ("chunks", (40.5,)),
                       ("switch_iter", 1.5), ("rodas_max_attempts", 1e6)):
        with pytest.raises(symdfl.DataError, match=f"options: {field}: must be a whole number"):
            symdfl.SimOptions(**{field: bad})
    with pytest.raises(symdfl.DataError, match="options: rodas_stages: must be finite and > 0"):
        symdfl.SimOptions(rodas_stages=True)
    for field, bad in (("rodas_roll", 10 ** 9), ("rodas_stages", 17), ("chunks", (400, 4001))):
        with pytest.raises(symdfl.DataError, match=f"options: {field}: at most"):
            symdfl.SimOptions(**{field: bad})
    assert symdfl.SimOptions(rodas_stages=16, h_max=1).rodas_stages == 16    # int where float
    a, b = symdfl.SimOptions(), symdfl.SimOptions(iq_guard=0.5)
    assert a.codegen_key() != b.codegen_key()
    assert symdfl.SimOptions(h_max=1e-3).codegen_key() == a.codegen_key()   # not baked
