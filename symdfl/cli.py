"""Command-line front end: ``symdfl powerflow|audit|design|certify|synthesize|modes|check-proof|cct|study|simulate|run``.

No logic lives here: each command parses arguments, calls the library and
prints.  Exit status: 0 success, 1 audit failed or a certificate rejected, 2 bad
input (one line naming the file and field), 3 design has a machine without solution,
4 not certified at the stated bounds, 5 solver failure.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .errors import DataError, NetworkError, PowerFlowError, RiccatiError, SolverError, SymdflError


def _case(arg: str | None):
    from .case import load_case
    return load_case(arg)


def cmd_powerflow(args) -> int:
    from .powerflow import solve_power_flow
    case = _case(args.case)
    ops = [solve_power_flow(case, spec) for spec in case.operating_points]
    if args.json:
        print(json.dumps({"case": case.name, "operating_points": [
            {"name": op.name, "machines": [
                {"name": m.name, "delta0_deg": float(np.degrees(op.delta0[i])),
                 "Eq_p0": float(op.Eq_p0[i]), "Ef0": float(op.Ef0[i]), "Pe0": float(op.Pe0[i]),
                 "Qe0": float(op.Qe0[i]), "Vt": float(op.Vt[i])}
                for i, m in enumerate(case.machines)]} for op in ops]}, indent=1))
        return 0
    print(f"Operating points of {case.name} (delta in degrees from the infinite bus; p.u.)")
    print(f"{'point':<10s} {'machine':<8s} {'delta0':>9s} {'Eq_p0':>8s} {'Ef0':>8s} "
          f"{'Pe0':>8s} {'Qe0':>8s} {'Vt':>7s}")
    for op in ops:
        for i, m in enumerate(case.machines):
            print(f"{op.name:<10s} {m.name:<8s} {np.degrees(op.delta0[i]):9.3f} {op.Eq_p0[i]:8.4f} "
                  f"{op.Ef0[i]:8.4f} {op.Pe0[i]:8.4f} {op.Qe0[i]:8.4f} {op.Vt[i]:7.4f}")
    return 0


def cmd_audit(args) -> int:
    from .audit import run_audit, summary_lines, write_report
    if args.points < 1:
        raise DataError(f"--points: must be at least 1, got {args.points}")
    case = _case(args.case)
    result = run_audit(case, points=args.points, seed=args.seed)
    paths = write_report(result, Path(args.out)) if args.out else None
    if args.json:
        print(json.dumps(result.to_json(), indent=1))
    else:
        print("\n".join(summary_lines(result)))
        if paths:
            print(f"report: {paths[0]}  data: {paths[1]}")
    return 0 if result.passed else 1


def _pair(a: str, b: str) -> str:
    """Channel subscript as the paper prints it (",12") for names G1..G9, else "[a,b]"."""
    if all(len(x) == 2 and x[0] == "G" and x[1].isdigit() for x in (a, b)):
        return f",{a[1]}{b[1]}"
    return f"[{a},{b}]"


def cmd_design(args) -> int:
    from .robust import design_case
    case = _case(args.case)
    if args.v is not None:
        if not args.v > 0:
            raise DataError(f"--v: must be > 0, got {args.v}")
        from .robust import with_design_v
        case = with_design_v(case, args.v)
    res = design_case(case, reading=args.reading)
    printed = case.paper_gains
    if args.json:
        out = res.to_json()
        if printed:
            for m, k in zip(out["machines"], printed, strict=True):
                m["paper_K"] = list(k)
        print(json.dumps(out, indent=1))
        return 0 if res.solved else 3
    print(f"Robust design of {case.name}, reading {res.reading!r}")
    for i, m in enumerate(res.machines):
        b = m.bounds
        print(f"\n{m.name}: v = {m.v:g}, lambda = {m.lam:g}, Q = diag({', '.join(f'{q:g}' for q in m.Q.diagonal())})")
        print(f"  bounds: |mu| <= {b.mu:.4f} [{b.formulas['mu']}]")
        print("          " + ", ".join(f"|gamma1{_pair(m.name, j)}| <= {g:.4f}" for j, g in b.gamma1.items())
              + f" [{b.formulas['gamma1']}]")
        print("          " + ", ".join(f"|gamma2{_pair(m.name, j)}| <= {g:.4f}" for j, g in b.gamma2.items())
              + f" [{b.formulas['gamma2']}]")
        need = res.channels["loss_factor_needed"][i]
        rho = case.design.machines[i].loss_factor
        print(f"  loss factor: {rho:g} (the intact network needs |Y_ij|/|B_ij| <= {need:.4f}"
              + ("" if rho >= need else ": NOT COVERED, the bounds are too small") + ")")
        print(f"  quadratic term: v^-2 B_3^2 = {m.BB33:.4g}, B-bar_33 = {m.Bbar33:.4g}")
        if not m.solvable:
            print(f"  NO SOLUTION: {m.reason}")
            continue
        print(f"  stabilizing solution: yes (Riccati residual {m.residual:.1e}); P eigenvalues "
              + ", ".join(f"{e:.4g}" for e in np.linalg.eigvalsh(m.P)))
        print(f"  K = [{', '.join(f'{k:.2f}' for k in m.K)}]"
              + (f"   printed: [{', '.join(f'{k:.2f}' for k in printed[i])}]" if printed else ""))
        print("  closed loop A - B K: " + ", ".join(f"{z.real:.3f}{z.imag:+.3f}j" for z in m.closed_loop_eig))
    return 0 if res.solved else 3


def cmd_certify(args) -> int:
    from .certify import certify
    case = _case(args.case)
    res = certify(case, args.gains, full_P=args.full_P, out=Path(args.out) if args.out else None)
    certified = res.feasible
    if args.json:
        d = res.to_json()
        print(json.dumps(d, indent=1))
        return 0 if certified else 4
    print(f"LMI certification of {case.name}, gains {res.gains} (solver Clarabel via cvxpy)")
    print("  K = " + "; ".join("[" + ", ".join(f"{k:.2f}" for k in row) + "]" for row in res.K))
    for m in res.machines:
        line = f"  {m['name']}: per-machine strict Riccati inequality (25) feasible: {m['inequality_feasible']}"
        if "riccati_P_satisfies" in m:
            line += f"; satisfied by the Riccati P: {m['riccati_P_satisfies']}"
        print(line)
    print(f"  whole system, block-diagonal P: {'CERTIFIED' if certified else 'NOT certified'} at the "
          f"stated bounds (alpha = 1), margin {res.margin:.3g}; alpha* = {res.alpha_star:.4g}")
    fp = res.full_P
    print(f"  full P (not decentralized): {'certified' if fp['feasible'] else 'not certified'}, "
          f"margin {fp['margin']:.3g}" + (f", alpha* = {fp['alpha_star']:.4g}" if fp["alpha_star"] else ""))
    print("  hypotheses of the certificate, against the model's true signals:")
    for a in res.assumptions:
        print(f"    {'holds   ' if a['holds'] else 'VIOLATED'} {a['name']}: worst ratio "
              f"{a['worst']:.3g} ({a['where']})")
    if res.certificate:
        print(f"  certificate: {res.certificate} (check with: symdfl check-proof {res.certificate})")
    return 0 if certified else 4


def cmd_synthesize(args) -> int:
    from .certify import synthesize
    case = _case(args.case)
    r = synthesize(case, kappa=args.kappa, alpha=args.alpha)
    if args.out and r["feasible"]:
        Path(args.out).write_text(json.dumps({"K": r["K"], "alpha": r["alpha"], "kappa": r["kappa"]}, indent=1))
    if args.json:
        print(json.dumps(r, indent=1))
        return 0 if r["feasible"] else 4
    if not r["feasible"]:
        print(f"synthesis: {r['reason']}")
        return 4
    print(f"Decentralized gains from the synthesis LMI for {case.name}:")
    for name, k, nk in zip(case.machine_names, r["K"], r["gain_norms"], strict=True):
        print(f"  {name}: K = [{', '.join(f'{x:.2f}' for x in k)}], ||K|| = {nk:.1f}")
    print(f"  certified (primal LMI) at alpha = {r['alpha']:.4g}, margin {r['primal_margin']:.3g}; "
          f"alpha* = {r['alpha_star']:.4g}; gain bound kappa = {r['kappa']:.4g}")
    rd = r.get("riccati_design", {})
    if "K" in rd:
        print(f"  Riccati design for comparison: ||K|| = {', '.join(f'{x:.0f}' for x in rd['gain_norms'])}, "
              f"alpha* = {rd['alpha_star']:.4g}")
    if args.out:
        print(f"  gains written to {args.out} (use: symdfl certify --gains {args.out}, "
              f"symdfl simulate --gains {args.out})")
    return 0


def cmd_cct(args) -> int:
    from .cct import batch, critical_clearing_time
    from .simulate import CONTROLLERS
    case = _case(args.case)
    if args.all:
        ctls = _controller_list(case, args.controllers)
        print(f"CCT of {len(case.scenarios)} scenarios x {len(ctls)} controllers", file=sys.stderr)
        rows = batch(case, args.case, ctls, Path(args.out) if args.out else None)
    else:
        if args.scenario is None:
            raise DataError(f"{case.source}: --scenario: required unless --all")
        if args.controller not in CONTROLLERS:
            raise DataError(f"--controller: unknown controller {args.controller!r}")
        rows = [critical_clearing_time(case, args.scenario, args.controller)]
    if args.json:
        print(json.dumps({"cct": rows}, indent=1))
    else:
        for r in rows:
            cct = "beyond range / none" if r["cct_s"] is None else f"{r['cct_s']:.3f} s"
            print(f"{r['scenario']:<20s} {r['controller']:<8s} CCT {cct:<20s} ({r['note']})")
        if args.all and args.out:
            print(f"tables: {Path(args.out) / 'cct.csv'}, {Path(args.out) / 'cct.md'}")
    return 0


def _names(arg: str) -> list[str]:
    """A comma-separated option value as a list of names."""
    return [x.strip() for x in arg.split(",") if x.strip()]


def _controller_list(case, arg: str | None) -> list[str]:
    """--controllers: a comma-separated subset (checked), default every applicable one."""
    from .compare import applicable_controllers
    from .simulate import CONTROLLERS
    if not arg:
        return applicable_controllers(case)
    ctls = _names(arg)
    for c in ctls:
        if c not in CONTROLLERS:
            raise DataError(f"--controllers: unknown controller {c!r} (choose from {', '.join(CONTROLLERS)})")
    return ctls


def cmd_compare(args) -> int:
    from .compare import compare, fmt, verdict
    case = _case(args.case)
    ctls = _controller_list(case, args.controllers)
    names = _names(args.scenarios) if args.scenarios else None
    out = Path(args.out) if args.out else None
    print(f"comparison of {len(names or case.scenarios)} scenarios x {len(ctls)} controllers"
          + ("" if args.no_cct else " (with CCT bisection)"), file=sys.stderr)
    rows = compare(case, args.case, ctls, out, scenarios=names, with_cct=not args.no_cct)
    if args.json:
        print(json.dumps({"rows": rows}, indent=1))
        return 0
    print(f"{'scenario':<16s} {'controller':<9s} {'stable':<7s} {'CCT (s)':>8s} {'swing':>7s} "
          f"{'settle':>7s} {'Ef lim':>7s} {'Vt rec':>8s}")
    for r in rows:
        print(f"{r['scenario']:<16s} {r['controller']:<9s} {'yes' if r['stable'] else 'NO':<7s} "
              f"{fmt(r['cct_s']):>8s} {fmt(r['peak_swing_deg'], '{:.1f}'):>7s} "
              f"{fmt(r['settling_time_s'], '{:.2f}'):>7s} {fmt(r['Ef_time_at_limit_s'], '{:.2f}'):>7s} "
              f"{fmt(r['Vt_recovery_s'], '{:.2f}', 'not back'):>8s}")
    print()
    print("\n".join(verdict(rows, ctls)))
    if out:
        print(f"\ntables and plots: {out / 'compare.md'}, {out / 'compare.csv'}, {out / 'figures'}")
    return 0


def cmd_modes(args) -> int:
    from .modes import modes
    case = _case(args.case)
    ms = modes(case, args.controller, operating_point=args.operating_point)
    if args.json:
        print(json.dumps({"controller": args.controller,
                          "operating_point": args.operating_point or case.operating_points[0].name,
                          "modes": ms}, indent=1))
        return 0
    print(f"Closed-loop modes of {case.name}, controller {args.controller}, operating point "
          f"{args.operating_point or case.operating_points[0].name} (pre-fault network)")
    print(f"{'real (1/s)':>12s} {'imag (rad/s)':>13s} {'damping':>8s} {'freq (Hz)':>10s}")
    for m in ms:
        if m["im"] < 0:
            continue
        d = "-" if m["damping"] is None else f"{m['damping']:.3f}"
        print(f"{m['re']:12.4f} {m['im']:13.4f} {d:>8s} {m['freq_hz']:10.4f}")
    return 0


def cmd_study(args) -> int:
    from .study import study, write
    if args.samples < 1:
        raise DataError(f"--samples: must be at least 1, got {args.samples}")
    case = _case(args.case)
    res = study(case, args.case, samples=args.samples, seed=args.seed)
    paths = write(res, Path(args.out)) if args.out else []
    if args.json:
        print(json.dumps(res["summary"], indent=1))
        return 0
    s = res["summary"]
    print(f"Robustness study of {case.name}: {s['samples']} samples (seed {s['seed']}), "
          f"{s['simulated']} simulated, {s['skipped']} skipped")
    for c, v in s["controllers"].items():
        pk = v["peak_swing_deg_percentiles"]
        print(f"  {c:<8s} stable {v['stable_fraction']:.3f}" + ("" if pk is None else
              f"; peak swing median {pk[50]:.1f} deg (90 %: {pk[90]:.1f})"))
    for p in paths:
        print(f"  wrote {p}")
    return 0


def cmd_check_proof(args) -> int:
    from .proofcheck import main as check_main
    return check_main(args.files)


def cmd_simulate(args) -> int:
    from .report import plot_trajectory, write_csv
    from .simulate import simulate
    case = _case(args.case)
    if args.scenario is None:
        raise DataError(f"{case.source}: --scenario: required (known: "
                        f"{', '.join(s.name for s in case.scenarios)})")
    K = None
    if args.gains:
        from .certify import resolve_gains
        if args.controller in ("none", "avr", "avr_pss"):
            raise DataError(f"--gains: not with --controller {args.controller} (it has no gains)")
        _, K = resolve_gains(case, args.gains)
    tr = simulate(case, args.scenario, args.controller, t_end=args.t_end, K=K,
                  method=args.integrator)
    if args.gains:
        tr.controller = f"DFL law + gains {args.gains}"
    if args.out:
        write_csv(tr, Path(args.out))
    if args.plot:
        plot_trajectory(tr, Path(args.plot))
    s = tr.summary(case)
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        print(f"{case.name} / {s['scenario']} / controller {s['controller']}: "
              f"{'stable' if s['stable'] else 'NOT stable'} ({s['reason']}), t_end {s['t_end']:.3f} s, "
              f"{s['guard_events']} guard events, {s['steps']} {s['integrator']} steps, "
              f"{s['wall_time_s'] * 1e3:.1f} ms ({s['backend']})")
        for m in case.machine_names:
            st = s["settling_time_s"][m]
            print(f"  {m}: max |delta - delta0| {s['max_delta_dev_deg'][m]:.2f} deg, settling "
                  f"{'-' if st is None else f'{st:.2f} s'}, E_f at limit {s['Ef_at_limit_s'][m]:.2f} s")
    return 0


def cmd_run(args) -> int:
    from dataclasses import replace

    from .mainjob import run
    case = _case(args.case)
    if args.scenarios:
        case = replace(case, scenarios=tuple(case.scenario(x) for x in _names(args.scenarios)))
    if args.points < 1:
        raise DataError(f"--points: must be >= 1, got {args.points}")
    path = run(case, Path(args.out), audit_points=args.points)
    print(f"report: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="symdfl",
        description="Derive, audit, design and simulate the robust decentralized DFL excitation "
                    "controller of Wang, Guo & Hill (Automatica 1997).")
    sub = p.add_subparsers(dest="command", required=True)
    from .case import BUILTIN_CASES
    case_help = (f"case: a built-in name ({', '.join(BUILTIN_CASES)}; wang1997 is the default) "
                 f"or a TOML file")

    s = sub.add_parser("powerflow", help="operating points of every [[operating_point]]")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_powerflow)

    s = sub.add_parser("audit", help="check the symbolic DFL derivation against the paper")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--json", action="store_true", help="print the full result as JSON")
    s.add_argument("--out", metavar="DIR", help="write audit.md and audit.json into DIR")
    s.add_argument("--points", type=int, default=10_000, help="sampled points per identity")
    s.add_argument("--seed", type=int, default=1997, help="sampling seed")
    s.set_defaults(func=cmd_audit)

    from .robust import READINGS
    from .simulate import CONTROLLERS
    s = sub.add_parser("design", help="robust decentralized design: bounds, Riccati, gains")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--reading", choices=list(READINGS), default="spec",
                   help="reading of (21)-(23): " + "; ".join(f"{k}: {r.description}" for k, r in READINGS.items()))
    s.add_argument("--v", type=float, help="use this v_i for every machine (e.g. the paper's 0.2)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_design)

    s = sub.add_parser("certify", help="LMI certification of V = sum x_i' P_i x_i (cvxpy + Clarabel)")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--gains", default="designed",
                   help="designed (symdfl design), paper (the printed gains), paper-alt (the other OCR "
                        "reading of k_Pe2) or a JSON file {\"K\": [[...]]}")
    s.add_argument("--full-P", action="store_true", dest="full_P",
                   help="also bisect alpha* with a full (not block-diagonal) P")
    s.add_argument("--out", metavar="FILE.json", help="write a certificate (at alpha = 1 if "
                   "certified, else at the largest certified alpha)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_certify)

    s = sub.add_parser("synthesize", help="decentralized gains from the synthesis LMI")
    s.add_argument("case", nargs="?", help=case_help)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--kappa", type=float, help="bound on ||K_i||: find the largest certified alpha")
    g.add_argument("--alpha", type=float, default=1.0,
                   help="bound factor to certify with the smallest gains (default 1)")
    s.add_argument("--out", metavar="GAINS.json", help="write the gains as {\"K\": ...}")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_synthesize)

    s = sub.add_parser("cct", help="critical clearing time by bisection (to 1 ms)")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--scenario", help="scenario name")
    s.add_argument("--controller", default="paper", help="one of: " + ", ".join(CONTROLLERS))
    s.add_argument("--all", action="store_true", help="every scenario with every controller, on all cores")
    s.add_argument("--controllers", help="with --all: comma-separated subset")
    s.add_argument("--out", metavar="DIR", help="with --all: write cct.csv and cct.md")
    s.add_argument("--json", action="store_true", help="print {\"cct\": [...]}")
    s.set_defaults(func=cmd_cct)

    s = sub.add_parser("compare", help="every scenario x controller: stability, CCT, swing, "
                                       "settling, E_f use, V_t recovery; table and plots")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--controllers", help="comma-separated subset (default: every applicable one)")
    s.add_argument("--scenarios", help="comma-separated subset (default: all)")
    s.add_argument("--no-cct", dest="no_cct", action="store_true", help="skip the CCT bisections")
    s.add_argument("--out", metavar="DIR", help="write compare.md/.csv/.json and figures/")
    s.add_argument("--json", action="store_true", help="print {\"rows\": [...]}")
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser("modes", help="small-signal eigenvalues, damping, frequencies")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--controller", default="paper", choices=CONTROLLERS)
    s.add_argument("--operating-point", dest="operating_point", help="default: the first")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_modes)

    s = sub.add_parser("study", help="robustness study over random conditions, every controller")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--samples", type=int, default=200)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", metavar="DIR", help="write study.json, study.md, study.png")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.set_defaults(func=cmd_study)

    s = sub.add_parser("check-proof", help="re-verify certificates in exact arithmetic (no solver)")
    s.add_argument("files", nargs="+", metavar="FILE.json")
    s.set_defaults(func=cmd_check_proof)

    from .simulate import CONTROLLERS, METHODS
    s = sub.add_parser("simulate", help="simulate a fault scenario with generated C code")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--scenario", help="scenario name (see the case file)")
    s.add_argument("--controller", choices=CONTROLLERS, default="paper",
                   help="robust: DFL law + designed gains; paper: DFL law + printed gains; "
                        "none: constant E_f")
    s.add_argument("--t-end", type=float, dest="t_end", help="override the scenario's end time (s)")
    s.add_argument("--gains", metavar="GAINS.json", help="use these gains {\"K\": ...} with the DFL law")
    s.add_argument("--out", metavar="FILE.csv", help="write the trajectory as CSV")
    s.add_argument("--plot", metavar="FILE.png", help="write a plot")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.add_argument("--integrator", choices=METHODS, default="auto",
                   help="rk4: fixed-step RK4, limiter switches located; rodas4: stiff, adaptive "
                        "Rodas4; auto (default): rodas4 where RK4's step would be below 1 ms")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("run", help="the main job: the whole pipeline and a report")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--out", metavar="DIR", default="symdfl-report", help="report directory")
    s.add_argument("--points", type=int, default=10_000, help="audit points per identity")
    s.add_argument("--scenarios", help="comma-separated subset of the scenarios (default: all; the "
                                       "39-bus case's 66 took 10.6 min)")
    s.set_defaults(func=cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except DataError as exc:
        print(f"symdfl: error: {exc}", file=sys.stderr)
        return 2
    except (PowerFlowError, NetworkError, SolverError) as exc:
        print(f"symdfl: solver failed: {exc}", file=sys.stderr)
        return 5
    except RiccatiError as exc:
        print(f"symdfl: design failed: {exc}", file=sys.stderr)
        return 3
    except SymdflError as exc:
        print(f"symdfl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
