"""Lossy reduced networks in the design: loss factor, bounds, channel audit, exact checker."""

import numpy as np
import pytest

from symdfl.data.load import load_case, loads_case
from symdfl.errors import DataError
from symdfl.control.bounds import bounds, case_bounds, required_loss_factor
from symdfl.control.robust import design_case


def test_loss_factor_scales_both_interconnection_bounds():
    kw = dict(Td0_uncertainty=0.1, Ef_ceiling_factor=5.0)
    Td0, Pe = np.array([6.0, 5.0, 7.0]), np.array([1.0, 2.0, 1.5])
    plain = bounds(["a", "b", "c"], Td0, Pe, **kw)
    rho = np.array([1.1, 1.0, 1.3])
    lossy = bounds(["a", "b", "c"], Td0, Pe, loss_factor=rho, **kw)
    for i, (p, q) in enumerate(zip(plain, lossy, strict=True)):
        assert q.mu == p.mu
        for j in p.gamma1:
            assert q.gamma1[j] == pytest.approx(rho[i] * p.gamma1[j], rel=1e-15)
        for j in p.gamma2:
            assert q.gamma2[j] == pytest.approx(rho[i] * p.gamma2[j], rel=1e-15)


def test_required_loss_factor():
    B = np.array([[-5.0, 2.0, 1.0], [2.0, -4.0, 1.5], [1.0, 1.5, -3.0]])
    assert np.all(required_loss_factor(np.zeros_like(B), B, 2) == 1.0)
    G = np.array([[0.5, -0.3, 0.4], [-0.3, 0.2, 0.0], [0.4, 0.0, 0.1]])
    want = [max(np.hypot(G[0, 1], B[0, 1]) / 2.0, np.hypot(G[0, 2], B[0, 2]) / 1.0),
            max(np.hypot(G[1, 0], B[1, 0]) / 2.0, 1.0)]
    np.testing.assert_allclose(required_loss_factor(G, B, 2), want, rtol=1e-14)


def test_shipped_lossy_cases_cover_their_intact_networks():
    for name in ("wscc9", "ieee39"):
        case = load_case(name)
        need = design_case(case, search=False).channels["loss_factor_needed"]
        rho = [m.loss_factor for m in case.design.machines]
        assert all(r >= q for r, q in zip(rho, need, strict=True)), name
        assert max(need) > 1.0                       # they are lossy


def test_lossy_flux_channel_is_bounded_on_wscc9():
    """With g_1ij = sin(delta_ij + phi_ij) the derived flux channel stays within ~its bound
    along the fault runs (with the lossless g_1 = sin(delta_ij) the ratio was 1.1e4)."""
    from symdfl.analysis.hypotheses import audit_assumptions
    case = load_case("wscc9")
    rows = {r["name"]: r for r in audit_assumptions(case, design_case(case, search=False).K)}
    r1 = next(v for k, v in rows.items() if k.startswith("Remark 3.4: |gamma_1ij|"))
    assert np.isfinite(r1["worst"]) and r1["worst"] < 2.0


def test_checker_uses_the_declared_loss_factor():
    """The exact checker's bounds are the case file's, loss factor included."""
    from fractions import Fraction

    from symdfl.certification.proofcheck import rebuild
    case = load_case("wscc9")
    K = [[Fraction(0)] * 3 for _ in range(case.n)]
    _, G, _, labels = rebuild(case.raw, K, Fraction(1))
    bl = case_bounds(case)
    col = labels.index("flux G2<-G3")
    assert float(G[2][col]) == pytest.approx(bl[0].gamma1["G3"], rel=1e-15)


def test_loss_factor_below_one_is_rejected():
    text = (__import__("importlib.resources").resources.files("symdfl.data.cases") / "wscc9.toml").read_text()
    bad = text.replace("loss_factor = 1.02          #", "loss_factor = 0.9          #", 1)
    with pytest.raises(DataError, match=r"design\.machine\.G2\.loss_factor: must be >= 1"):
        loads_case(bad)
