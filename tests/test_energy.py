"""The known answer of issue 15: a classical machine against an infinite bus, no damping, a
bolted fault (Pe = 0 while it lasts).  The equal-area criterion gives the CCT in closed form
(docs: ../shared/CERTIFIED-CCT.md section 5); the certified CCT must lie within 2 % below it."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pytest.importorskip("flint")

from symdfl.certification.energy import smib_certified_cct  # noqa: E402
from symdfl.errors import DataError  # noqa: E402

W0 = 2 * math.pi * 50
#: (H, Pm, Pmax_pre, Pmax_post): the same network before and after, a weaker one after, a
#: heavily loaded machine, a light one.
CASES = [(3.5, 0.8, 1.8, 1.8), (5.0, 0.9, 2.2, 1.6), (2.5, 1.0, 1.25, 1.2), (6.0, 0.3, 2.0, 2.0)]


def equal_area_cct(H, Pm, Pmax_pre, Pmax_post):
    d0 = math.asin(Pm / Pmax_pre)
    du = math.pi - math.asin(Pm / Pmax_post)
    d_cr = math.acos((Pm / Pmax_post) * (du - d0) + math.cos(du))
    return math.sqrt(4 * H * (d_cr - d0) / (W0 * Pm))


def survives(H, Pm, Pmax_pre, Pmax_post, d):
    M = 2 * H / W0
    d0 = math.asin(Pm / Pmax_pre)
    du = math.pi - math.asin(Pm / Pmax_post)
    on = solve_ivp(lambda t, x: [x[1], Pm / M], (0, d), [d0, 0], rtol=1e-12, atol=1e-12)
    post = solve_ivp(lambda t, x: [x[1], (Pm - Pmax_post * math.sin(x[0])) / M], (0, 3),
                     on.y[:, -1], rtol=1e-11, atol=1e-12, max_step=1e-3)
    return post.y[0].max() < du


@pytest.mark.parametrize("H, Pm, Pmax_pre, Pmax_post", CASES)
def test_certified_cct_is_within_two_percent_below_the_equal_area_one(H, Pm, Pmax_pre, Pmax_post):
    ref = equal_area_cct(H, Pm, Pmax_pre, Pmax_post)
    r = smib_certified_cct(H, Pm, Pmax_pre, Pmax_post, omega0=W0, h=1e-4, t_max=2 * ref)
    assert 0.98 * ref <= r["certified_cct_s"] <= ref
    assert "leaves the invariant region" in r["reason"]
    assert survives(H, Pm, Pmax_pre, Pmax_post, r["certified_cct_s"])
    assert not survives(H, Pm, Pmax_pre, Pmax_post, 1.02 * ref)        # the closed form is right


def test_coarser_steps_certify_less_never_more():
    ref = equal_area_cct(*CASES[0])
    fine = smib_certified_cct(*CASES[0], omega0=W0, h=1e-4, t_max=1)["certified_cct_s"]
    coarse = smib_certified_cct(*CASES[0], omega0=W0, h=5e-3, t_max=1)["certified_cct_s"]
    assert coarse <= fine <= ref and coarse < ref - 2e-3


def test_a_fault_that_keeps_some_transfer_is_certified_below_the_simulated_cct():
    """Pmax_fault > 0 (no closed form): the certified CCT is below the simulated one (bisection
    of Radau runs to 1 ms) and within 2 % of it."""
    H, Pm, Pmax_pre, Pmax_post, Pf = 4.0, 0.9, 2.0, 1.7, 0.5
    M, d0, du = 2 * H / W0, math.asin(Pm / Pmax_pre), math.pi - math.asin(Pm / Pmax_post)

    def ok(d):
        on = solve_ivp(lambda t, x: [x[1], (Pm - Pf * math.sin(x[0])) / M], (0, d), [d0, 0],
                       rtol=1e-12, atol=1e-12)
        post = solve_ivp(lambda t, x: [x[1], (Pm - Pmax_post * math.sin(x[0])) / M], (0, 3),
                         on.y[:, -1], rtol=1e-11, atol=1e-12, max_step=1e-3)
        return post.y[0].max() < du
    lo, hi = 0.01, 1.0
    while hi - lo > 1e-3:
        lo, hi = ((lo + hi) / 2, hi) if ok((lo + hi) / 2) else (lo, (lo + hi) / 2)
    r = smib_certified_cct(H, Pm, Pmax_pre, Pmax_post, Pmax_fault=Pf, omega0=W0, t_max=1.0)
    assert 0.98 * lo <= r["certified_cct_s"] <= hi


def test_bad_data_is_named():
    with pytest.raises(DataError, match="H: a positive number"):
        smib_certified_cct(-1.0, 0.8, 1.8, 1.8)
    with pytest.raises(DataError, match="Pm: below Pmax_pre and Pmax_post"):
        smib_certified_cct(3.5, 2.0, 1.8, 1.8)
    with pytest.raises(DataError, match="Pmax_fault"):
        smib_certified_cct(3.5, 0.8, 1.8, 1.8, Pmax_fault=float("nan"))
    assert np.isfinite(smib_certified_cct(3.5, 0.8, 1.8, 1.8, t_max=0.05)["certified_cct_s"])
    for kw in ({"t_max": 1e300}, {"h": 1e-300}, {"h": float("nan")}, {"t_max": float("inf")}):
        with pytest.raises(DataError, match=r"h|t_max"):
            smib_certified_cct(3.5, 0.8, 1.8, 1.8, **kw)
