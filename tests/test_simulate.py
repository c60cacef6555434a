"""Generated-code simulation: events, limits, guard counting, cache, VM fallback, outcomes."""

import numpy as np
import pytest

from symdfl.errors import DataError
from symdfl.options import DEFAULT_OPTIONS, SimOptions
from symdfl.sim import integrators
from symdfl.sim.simulate import simulate
from symdfl.sim.steps import switched_step
from symdfl.symbolic import codegen
from symdfl.symbolic.closedloop import EXC_FIELDS, Layout, closed_loop


@pytest.fixture(scope="module")
def case1_paper(case):
    return simulate(case, "case1", "paper")


def test_events_land_exactly_on_steps(case, case1_paper):
    """Every event is a sample, with auto's Rodas4 (the paper's gains since 2026-12-21) and
    with RK4; samples are at most the adaptive output spacing, or RK4's 5 ms step, apart."""
    rk = simulate(case, "case1", "paper", method="rk4")
    for tr, gap in ((case1_paper, DEFAULT_OPTIONS.rodas_dt_out), (rk, 5e-3)):
        t = tr.t
        for te in (0.1, 0.25, 1.0, 5.0):
            assert np.min(np.abs(t - te)) == 0.0, (tr.method, te)
        assert np.all(np.diff(t) > 0) and np.diff(t).max() <= gap + 1e-15
    assert (case1_paper.method, rk.method) == ("rodas4", "rk4")


def test_limits_hold_and_are_reached(case, case1_paper):
    Ef = case1_paper.Ef
    lo = np.array([m.Ef_min for m in case.machines])
    hi = np.array([m.Ef_max for m in case.machines])
    assert np.all(Ef >= lo - 1e-12) and np.all(Ef <= hi + 1e-12)
    assert np.any(np.isclose(Ef, hi)) and np.any(np.isclose(Ef, lo))   # Fig. 6: both limits


def test_bumpless_start(case, case1_paper):
    from symdfl.grid.stages import prepare
    op = prepare(case, "case1").op
    np.testing.assert_allclose(case1_paper.Ef[0], op.Ef0, rtol=0, atol=1e-12)
    # until the fault the state does not move (pre-fault steady state)
    k = np.searchsorted(case1_paper.t, 0.1)
    np.testing.assert_allclose(case1_paper.delta[:k + 1],
                               np.broadcast_to(op.delta0, (k + 1, case.n)), rtol=0, atol=1e-12)


def test_paper_outcomes(case, case1_paper):
    """Paper, Figs. 2 and 7: stable with the controller, loses synchronism without."""
    assert case1_paper.stable
    none = simulate(case, "case1", "none", t_end=15.0)
    assert not none.stable and "loss of synchronism" in none.reason
    assert none.t[-1] < 15.0


@pytest.mark.parametrize("method", ["rk4", "dopri5", "rodas4"])
def test_a_run_that_passes_180_degrees_at_its_last_sample_is_lost(method):
    """The 39-bus L8-9@9 fault cleared after 25.4 ms with the plain AVR: the angle spread (the
    infinite bus included) passes 180 deg at t = 9.99785 s by Radau at rtol 1e-10, 1e-11 and
    1e-12 alike, inside the last RK4 step of the 10 s run. RK4 called it stable (its last state
    was in no chunk's test, 180.6 deg) and the CCT bisection took 25.4 ms as stable; every
    method must call it lost, and a stable run never exceeds the threshold."""
    from symdfl.analysis.cct import with_duration
    from symdfl.data.load import load_case
    from symdfl.grid.stages import prepare
    c = load_case("ieee39")
    sc = with_duration(next(s for s in c.scenarios if s.name == "L8-9@9"), 0.0254)
    tr = simulate(c, sc.name, "avr", prepared=prepare(c, sc), method=method)
    assert not tr.stable and "loss of synchronism" in tr.reason
    sc = with_duration(next(s for s in c.scenarios if s.name == "L8-9@9"), 0.0249)
    tr = simulate(c, sc.name, "avr", prepared=prepare(c, sc), method=method)
    spread = np.degrees(np.maximum(tr.delta.max(axis=1), tr.angle_ref) -
                        np.minimum(tr.delta.min(axis=1), tr.angle_ref))
    assert tr.stable and tr.t[-1] == 10.0 and spread.max() < 180.0        # 173.8 deg


def test_guard_counts_when_it_acts(case):
    """A raised guard threshold makes it act during the fault, and every act is counted."""
    base = simulate(case, "case3_l005", "paper")
    assert base.guard_events == 0
    # |I_q| of G1 drops below 0.5 during the fault
    tr = simulate(case, "case3_l005", "paper", options=SimOptions(iq_guard=0.5))
    assert tr.guard_events > 0


def test_second_run_compiles_nothing(case, tmp_path, monkeypatch):
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    integrators.clear_cache()
    first = integrators.integrator(case.n, "const")
    assert first.compiled_now and first.backend == "c"
    integrators.clear_cache()
    again = integrators.integrator(case.n, "const")
    assert not again.compiled_now and again.libraries == first.libraries
    # one library holds the step and its roll-outs (their shared code compiled once)
    assert len(list(tmp_path.glob("*.so"))) == 1
    assert set(first.libraries) == {first.step.library}
    integrators.clear_cache()


def test_no_compiler_falls_back_to_vm_with_warning(case, monkeypatch):
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    integrators.clear_cache()
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        tr = simulate(case, "case2", "none", t_end=0.5)
    monkeypatch.undo()
    integrators.clear_cache()
    assert tr.backend == "vm"
    ref = simulate(case, "case2", "none", t_end=0.5)
    assert ref.backend == "c"
    np.testing.assert_allclose(tr.delta, ref.delta, rtol=0, atol=1e-12)


def test_generated_code_matches_in_memory_function(case):
    from symdfl.symbolic.model import machine_params
    CHUNK = DEFAULT_OPTIONS.chunks[0]
    roll = integrators.integrator(case.n, "dfl").rolls[CHUNK]
    vm = switched_step(closed_loop(case.n, "dfl"), case.n,
                       depth=DEFAULT_OPTIONS.switch_depth_for(case.n)).mapaccum("vm", CHUNK)
    rng = np.random.default_rng(3)
    lay = Layout(case.n)
    p = lay.pack(mach=machine_params(case, np.array([1.0, 1.0])),
                 mach_law=machine_params(case, np.array([1.0, 1.0]), saturation=False),
                 G=np.zeros((3, 3)), B=-np.eye(3) + 0.4, e_inf=[1, 0], K=rng.normal(size=(2, 3)),
                 delta_ref=[1.0, 1.0], v0=[0, 0], u0=[2, 2], Ef_min=[-3, -3], Ef_max=[6, 6],
                 exc=np.zeros((2, len(EXC_FIELDS))))
    x = np.r_[1.0, 1.1, 0.1, -0.2, 1.1, 1.2]
    hv = np.full((1, CHUNK), 5e-3)
    a = np.asarray(roll.function(x, hv, p)[0])
    b = np.asarray(vm(x, hv, p)[0])
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # the ctypes entry point returns exactly what ca.external returns
    c = roll.native()(x, hv, p)[0]
    np.testing.assert_array_equal(c, a)


def test_bad_controller_and_scenario(case):
    with pytest.raises(DataError, match="controller: unknown controller .pss."):
        simulate(case, "case1", "pss")
    with pytest.raises(DataError, match="no scenario named 'nope'"):
        simulate(case, "nope", "paper")
    with pytest.raises(DataError, match=r"t_end: must be in \(0, 600\] s, got -1.0"):
        simulate(case, "case1", "paper", t_end=-1)
    with pytest.raises(DataError, match=r"integrator: unknown integrator 'rk45' \(choose from auto, rk4, rodas4, dopri5\)"):
        simulate(case, "case1", "paper", method="rk45")


def test_robust_controller_uses_design_and_step_bound(case):
    from symdfl.symbolic.model import machine_params
    from symdfl.control.robust import design_case
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.simulate import step_bound
    RK4_STAB = DEFAULT_OPTIONS.rk4_stab
    K = design_case(case, search=False).K
    tr = simulate(case, "case1", "robust", method="rk4")
    assert tr.stable
    h = np.diff(tr.t).max()
    hb = step_bound(case, K, machine_params(case, np.array([1.1, 1.0]), saturation=False))
    assert h <= hb + 1e-15 and hb < 2e-3          # the high-gain design is stiff
    # the printed gains give a different run (the K argument is not ignored)
    assert not np.allclose(tr.delta[-1], simulate(case, "case1", "paper").delta[-1], atol=1e-9)
    assert RK4_STAB <= 2.78


def test_bad_gain_matrix(case):
    with pytest.raises(DataError, match=r"K: expected a finite 2 x 3 matrix"):
        simulate(case, "case1", "paper", K=np.ones((2, 2)))


def test_one_library_for_several_functions_and_its_bad_input(tmp_path, monkeypatch):
    """compile_functions: several Functions in one library, each callable; an empty list or two
    of one name is refused with one line; derive_law refuses n < 1 as build_model does."""
    import casadi as ca
    from symdfl.errors import CodegenError, DataError
    from symdfl.symbolic.dfl import derive_law
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f, g = ca.Function("lib_f", [x], [2 * x]), ca.Function("lib_g", [x], [x + 1])
    cf, cg = codegen.compile_functions([f, g])
    assert cf.library == cg.library and len(list(tmp_path.glob("*.so"))) == 1
    assert np.asarray(cf.native()(np.array([1.0, 2.0]))[0]).ravel().tolist() == [2.0, 4.0]
    assert np.asarray(cg.native()(np.array([1.0, 2.0]))[0]).ravel().tolist() == [2.0, 3.0]
    for bad in ([], [f, f]):
        with pytest.raises(CodegenError, match="compile_functions: needs one or more Functions"):
            codegen.compile_functions(bad)
    with pytest.raises(DataError, match="n: a model needs at least one machine"):
        derive_law(0)


def test_direct_call_is_casadis_evaluation(tmp_path, monkeypatch):
    """NativeCall against CasADi's own evaluation: outputs of several shapes (a matrix, an
    empty one) returned as views of one block, each its own array (writing one leaves the
    others); inputs read-only, F-ordered 2-D, C-ordered 2-D or lists (copied as needed)."""
    import casadi as ca
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    x, M = ca.SX.sym("x", 3), ca.SX.sym("M", 2, 3)
    f = ca.Function("nc_f", [x, M], [ca.mtimes(M, x), ca.sin(M) * 2, ca.SX(0, 1), ca.sum1(x)])
    call = codegen.compile_function(f).native()
    xv, Mv = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    ref = [np.asarray(v) for v in f(xv, Mv)]
    ro = xv.copy()
    ro.flags.writeable = False
    for args in ((xv, Mv), (ro, np.asfortranarray(Mv)), (list(xv), Mv.tolist())):
        out = call(*args)
        assert [o.shape for o in out] == [r.shape for r in ref]
        for o, r in zip(out, ref):
            np.testing.assert_array_equal(o, r)
    out = call(xv, Mv)
    out[0][:] = 7.0
    np.testing.assert_array_equal(out[1], ref[1])
    np.testing.assert_array_equal(out[3], ref[3])


@pytest.mark.parametrize("method,controller", [("rodas4", "robust"), ("dopri5", "avr_pss"),
                                               ("rodas4", "none")])
def test_stages_in_one_call_change_nothing(case, method, controller):
    """The adaptive roll-out carrying all four stages of case 1 in one call gives, to the bit,
    the run of one stage per call (each stage started from the state and step the one before
    left), its samples, outputs, verdict and guard count; also for a run that loses
    synchronism (no control).  Three stages per call too: a window of stages 1-3, then one
    with stage 4 and its padding."""
    a = simulate(case, "case1", controller, method=method)
    for per_call in (1, 3):
        b = simulate(case, "case1", controller, method=method,
                     options=SimOptions(rodas_stages=per_call))
        assert a.stable == b.stable and a.reason == b.reason and a.guard_events == b.guard_events
        assert (controller == "none") == (not a.stable)
        for name in ("t", "delta", "omega", "Eq_p", "Pe", "Vt", "Ef"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name),
                                          err_msg=f"{name}, {per_call} per call")


def test_pack_stages_is_pack_per_stage():
    """Layout.pack_stages (the shared blocks packed once) gives, for each stage, exactly the
    vector Layout.pack gives with that stage's network."""
    from symdfl.symbolic.model import MACHINE_FIELDS
    n, rng = 3, np.random.default_rng(4)
    lay = Layout(n)
    vals = {name: rng.normal(size=shp) for name, shp in lay.parts if name not in ("G", "B")}
    nets = [(rng.normal(size=(n + 1, n + 1)), rng.normal(size=(n + 1, n + 1))) for _ in range(3)]
    packed = lay.pack_stages(nets, **vals)
    assert len(packed) == 3 and vals["mach"].shape == (n, len(MACHINE_FIELDS)) and \
        vals["exc"].shape == (n, len(EXC_FIELDS))
    for (G, B), p in zip(nets, packed):
        np.testing.assert_array_equal(p, lay.pack(G=G, B=B, **vals))


def test_pack_stages_refuses_a_network_of_the_wrong_shape():
    """A stage's G or B of the wrong shape: one line naming the stage and the block, not a
    reshape error from numpy (nor a flat vector taken as a matrix)."""
    lay = Layout(2)
    vals = {name: np.zeros(shp) for name, shp in lay.parts if name not in ("G", "B")}
    good = np.zeros((3, 3))
    for G, B, name in ((np.zeros((2, 2)), good, "G"), (good, np.zeros(9), "B")):
        with pytest.raises(DataError, match=rf"layout: stage 1: {name} must be 3 x 3 \(the machines "
                                            r"and the infinite bus\), got shape"):
            lay.pack_stages([(good, good), (G, B)], **vals)


def test_compile_source_errors_are_one_message(tmp_path, monkeypatch):
    """Hand-written C (the block LU's kernels) that does not compile: a CodegenError with the
    compiler's message; no compiler: a CodegenError saying so; good C: a library in the cache."""
    from symdfl.errors import CodegenError
    monkeypatch.setenv("SYMDFL_CACHE", str(tmp_path))
    lib = codegen.compile_source("okc", "int okc_f(void) { return 3; }\n")
    assert lib.is_file() and lib.parent == tmp_path
    with pytest.raises(CodegenError, match=r"compiling badc with .* failed:\n.*error"):
        codegen.compile_source("badc", "int badc_f(void) { return 3 }\n")
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    with pytest.raises(CodegenError, match="compiling okc: no C compiler found"):
        codegen.compile_source("okc", "int okc_f(void) { return 3; }\n")
