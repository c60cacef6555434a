"""A fault run: compiled C vs CasADi's VM vs scipy's solve_ivp.

Run: python benchmarks/bench_simulation.py              (built-in case 1, 5 s, paper gains)
     python benchmarks/bench_simulation.py --case ieee39 --scenario L16-17@16 --controller robust --no-vm
     (add --integrator rk4 or rodas4 to force one; the default is simulate()'s auto choice;
     --no-ivp for the compiled run alone, e.g. to compare two checkouts with PYTHONPATH)
All three integrate the same closed loop (plant with saturation, DFL law, printed gains,
limits).  Accuracy is measured against scipy Radau at rtol = atol = 1e-12 (the reference);
solve_ivp is timed at the loosest rtol (Radau and RK45 tried; 1e-6 down to 1e-12, three per
decade) whose delta error is no larger than the compiled run's, i.e. at equal or better
accuracy.  Ratios are against the compiled
run, measured in the same process.  Best of REPS_C = 20 repetitions for the compiled runs, of up
to 3 for solve_ivp (one if over 1 s).
"""

import time

import numpy as np

#: Repetitions of the compiled run (best of): this VM has phases of 1.5x slower runs lasting
#: tens of milliseconds, which a best of 5 over 10 ms runs can fall into entirely.
REPS_C = 20
#: solve_ivp's tolerances, loosest first, three per decade: the first whose error is no larger
#: than the compiled run's is the "equal accuracy" one (a finer ladder is fairer to solve_ivp).
RTOLS = tuple(m * 10.0 ** -e for e in range(6, 13) for m in (1.0, 0.5, 0.2))[:-2]


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="wang1997")
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--controller", default="paper")
    ap.add_argument("--no-vm", dest="vm", action="store_false", help="skip CasADi's VM (slow at large n)")
    ap.add_argument("--integrator", default="auto", choices=("auto", "rk4", "rodas4", "dopri5"))
    ap.add_argument("--no-ivp", dest="ivp", action="store_false",
                    help="skip solve_ivp's ladder (the compiled run and its error only)")
    args = ap.parse_args()
    from symdfl.data.load import load_case
    from symdfl.sim.reference import reference_run
    from symdfl.control.controllers import controller_gains
    from symdfl.sim.simulate import simulate
    from symdfl.grid.stages import prepare

    case = load_case(args.case)
    scen, ctl = args.scenario, args.controller
    prep = prepare(case, scen)
    K = controller_gains(case, ctl)

    def best(fn, reps=5):
        ts = []
        for _ in range(reps):
            t = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t)
        return min(ts), out

    meth = args.integrator
    simulate(case, scen, ctl, prepared=prep, method=meth)      # compile (or load) first
    t_c, tr = best(lambda: simulate(case, scen, ctl, prepared=prep, method=meth), reps=REPS_C)
    t_c_inner = min(simulate(case, scen, ctl, prepared=prep, method=meth).wall_time_s
                    for _ in range(REPS_C))
    t0 = time.perf_counter()
    ref = reference_run(case, prep, ctl, K, tr.v0, tr.t, rtol=1e-12, atol=1e-12)
    t_ref = time.perf_counter() - t0
    err_c = np.abs(ref[:, :case.n] - tr.delta).max()
    if args.vm:
        simulate(case, scen, ctl, prepared=prep, backend="vm", method=meth)
        t_vm, tr_vm = best(lambda: simulate(case, scen, ctl, prepared=prep, backend="vm",
                                            method=meth), reps=2)
        err_vm = np.abs(ref[:, :case.n] - tr_vm.delta).max()

    rows = []
    for method in ("Radau", "RK45") if args.ivp else ():
        for rtol in RTOLS:
            dt = float("inf")
            for _ in range(3):            # best of up to 3 (solve_ivp's timing is noisy)
                t0 = time.perf_counter()
                X = reference_run(case, prep, ctl, K, tr.v0, tr.t, rtol=rtol, atol=rtol,
                                  method=method)
                dt = min(dt, time.perf_counter() - t0)
                if dt > 1.0:
                    break
            err = np.abs(ref[:, :case.n] - X[:, :case.n]).max()
            rows.append((method, rtol, dt, err))
            if err <= err_c:
                break
    print(f"{case.name} ({case.n} machines), {scen}, {tr.t[-1]:g} s, controller {ctl} "
          f"({'stable' if tr.stable else tr.reason}), {len(tr.t) - 1} {tr.method} steps of "
          f"{np.diff(tr.t).min() * 1e3:.4f} to {np.diff(tr.t).max() * 1e3:.3f} ms; reference "
          f"Radau rtol 1e-12 took {t_ref:.1f} s")
    print(f"{'integrator':38s} {'wall (ms)':>10s} {'delta err (rad)':>16s} {'ratio':>8s}")
    print(f"{'compiled C (simulate(), whole call)':38s} {t_c * 1e3:10.2f} {err_c:16.2e} {1.0:8.1f}")
    print(f"{'compiled C (integration loop only)':38s} {t_c_inner * 1e3:10.2f} {err_c:16.2e} "
          f"{t_c_inner / t_c:8.2f}")
    if args.vm:
        print(f"{'CasADi virtual machine':38s} {t_vm * 1e3:10.2f} {err_vm:16.2e} {t_vm / t_c:8.1f}")
    for method, rtol, dt, err in rows:
        mark = "  <- equal accuracy" if err <= err_c else ""
        print(f"{f'solve_ivp {method} rtol {rtol:g}':38s} {dt * 1e3:10.2f} {err:16.2e} "
              f"{dt / t_c:8.1f}{mark}")


if __name__ == "__main__":
    main()
