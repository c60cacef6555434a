"""The commands of the command line: each reads its arguments, calls the library and prints.

No computation lives here.  Exit status: 0 success, 1 audit failed or a certificate
rejected, 2 bad input, 3 design without solution, 4 not certified, 5 solver failure.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..analysis.audit import run_audit
from ..analysis.hypotheses import AUDIT_MAX_N, audit_assumptions
from ..analysis.modes import modes
from ..certification.certify import certify, synthesize
from ..certification.verify import check_files
from ..data.load import load_case
from ..control.controllers import resolve_gains
from ..control.robust import design_case, with_design_v
from ..errors import DataError
from ..grid.powerflow import solve_power_flow
from ..outputs import check_output_dir, check_output_file, json_text
from ..report.audit_report import summary_lines, write_report
from ..report.mainjob import run
from ..report.plots import plot_trajectory
from ..report.tables import write_csv
from ..sim.simulate import simulate
from .helpers import name_list, scheduler_address
from .text import certify_lines, design_lines, synthesize_lines


def cmd_powerflow(args) -> int:
    """Operating points of every [[operating_point]] (text or ``--json``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    case = load_case(args.case)
    ops = [solve_power_flow(case, spec) for spec in case.operating_points]
    if args.json:
        print(json_text({"case": case.name, "operating_points": [
            {"name": op.name, "machines": [
                {"name": m.name, "delta0_deg": float(np.degrees(op.delta0[i])),
                 "Eq_p0": float(op.Eq_p0[i]), "Ef0": float(op.Ef0[i]), "Pe0": float(op.Pe0[i]),
                 "Qe0": float(op.Qe0[i]), "Vt": float(op.Vt[i])}
                for i, m in enumerate(case.machines)]} for op in ops],
            "buses": [{"name": b.id, "vm_pu": float(abs(ops[0].V[k])),
                       "va_deg": float(np.degrees(np.angle(ops[0].V[k])))}
                      for k, b in enumerate(case.buses)]}))
        return 0
    ref = ("from the infinite bus" if case.infinite_bus.angle == 0 else
           f"in the network frame, the infinite bus at {np.degrees(case.infinite_bus.angle):g}")
    print(f"Operating points of {case.name} (delta in degrees {ref}; p.u.)")
    print(f"{'point':<10s} {'machine':<8s} {'delta0':>9s} {'Eq_p0':>8s} {'Ef0':>8s} "
          f"{'Pe0':>8s} {'Qe0':>8s} {'Vt':>7s}")
    for op in ops:
        for i, m in enumerate(case.machines):
            print(f"{op.name:<10s} {m.name:<8s} {np.degrees(op.delta0[i]):9.3f} {op.Eq_p0[i]:8.4f} "
                  f"{op.Ef0[i]:8.4f} {op.Pe0[i]:8.4f} {op.Qe0[i]:8.4f} {op.Vt[i]:7.4f}")
    return 0


def cmd_audit(args) -> int:
    """The derivation audit; exit 1 when it fails.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.points is not None and args.points < 1:
        raise DataError(f"--points: must be at least 1, got {args.points}")
    if args.out:
        check_output_dir(args.out, "--out")
    case = load_case(args.case)
    result = run_audit(case, points=args.points, seed=args.seed)
    paths = write_report(result, Path(args.out)) if args.out else None
    if args.json:
        print(json_text(result.to_json()))
    else:
        print("\n".join(summary_lines(result)))
        if paths:
            print(f"report: {paths[0]}  data: {paths[1]}")
    return 0 if result.passed else 1


def cmd_design(args) -> int:
    """The robust design; exit 3 when a machine has no solution.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    case = load_case(args.case)
    if args.v is not None:
        if not args.v > 0:
            raise DataError(f"--v: must be > 0, got {args.v}")
        case = with_design_v(case, args.v)
    res = design_case(case, reading=args.reading)
    if args.json:
        out = res.to_json()
        if case.paper_gains:
            for m, k in zip(out["machines"], case.paper_gains, strict=True):
                m["paper_K"] = list(k)
        print(json_text(out))
    else:
        print("\n".join(design_lines(case, res)))
    return 0 if res.solved else 3


def cmd_certify(args) -> int:
    """LMI certification with the hypotheses' audit; exit 4 when not certified.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.out:
        check_output_file(args.out, "--out")
    case = load_case(args.case)
    res = certify(case, args.gains, full_P=args.full_P, out=Path(args.out) if args.out else None,
                  lmi_form=args.lmi_form)
    skip = args.no_audit or (case.n > AUDIT_MAX_N and not args.audit)
    if skip and not args.no_audit:
        print(f"symdfl: the hypotheses' audit is skipped: {case.n} machines > {AUDIT_MAX_N} (it "
              f"simulates every scenario of the stiff robust loop; --audit runs it anyway)",
              file=sys.stderr)
    res.assumptions = None if skip else audit_assumptions(case, res.K)
    if args.json:
        print(json_text(res.to_json()))
    else:
        print("\n".join(certify_lines(case, res)))
    return 0 if res.feasible else 4


def cmd_synthesize(args) -> int:
    """Certified decentralized gains from the synthesis LMI; exit 4 when none.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.kappa is not None and not args.kappa > 0:
        raise DataError(f"--kappa: must be > 0, got {args.kappa}")
    if not args.alpha > 0:
        raise DataError(f"--alpha: must be > 0, got {args.alpha}")
    if args.out:
        check_output_file(args.out, "--out")
    case = load_case(args.case)
    r = synthesize(case, kappa=args.kappa, alpha=args.alpha)
    if args.out and r["feasible"]:
        Path(args.out).write_text(json_text({"K": r["K"], "alpha": r["alpha"], "kappa": r["kappa"]}))
    if args.json:
        print(json_text(r))
        return 0 if r["feasible"] else 4
    print("\n".join(synthesize_lines(case, r, args.out)))
    return 0 if r["feasible"] else 4


def cmd_modes(args) -> int:
    """Small-signal modes of a closed loop.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    case = load_case(args.case)
    ms = modes(case, args.controller, operating_point=args.operating_point)
    point = args.operating_point or case.operating_points[0].name
    if args.json:
        print(json_text({"controller": args.controller, "operating_point": point, "modes": ms}))
        return 0
    print(f"Closed-loop modes of {case.name}, controller {args.controller}, operating point "
          f"{point} (pre-fault network)")
    print(f"{'real (1/s)':>12s} {'imag (rad/s)':>13s} {'damping':>8s} {'freq (Hz)':>10s}")
    for m in ms:
        if m["im"] < 0:
            continue
        d = "-" if m["damping"] is None else f"{m['damping']:.3f}"
        print(f"{m['re']:12.4f} {m['im']:13.4f} {d:>8s} {m['freq_hz']:10.4f}")
    return 0


def cmd_check_proof(args) -> int:
    """Re-verify LMI certificates and certified-CCT proofs with the independent checkers.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    return check_files(args.files, as_json=args.json)


def _simulate_text(case, s: dict) -> list[str]:
    out = [f"{case.name} / {s['scenario']} / controller {s['controller']}: "
           f"{'stable' if s['stable'] else 'NOT stable'} ({s['reason']}), t_end {s['t_end']:.3f} s, "
           f"{s['guard_events']} guard events, {s['steps']} {s['integrator']} steps, "
           f"{s['wall_time_s'] * 1e3:.1f} ms ({s['backend']})"]
    for m in case.machine_names:
        st = s["settling_time_s"][m]
        out.append(f"  {m}: max |delta - delta0| {s['max_delta_dev_deg'][m]:.2f} deg, settling "
                   f"{'-' if st is None else f'{st:.2f} s'}, E_f at limit {s['Ef_at_limit_s'][m]:.2f} s")
    return out


def cmd_simulate(args) -> int:
    """One scenario with one controller: summary, CSV, plot.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    for path, flag in ((args.out, "--out"), (args.plot, "--plot")):
        if path:
            check_output_file(path, flag)
    case = load_case(args.case)
    if args.scenario is None:
        names = [s.name for s in case.scenarios]
        more = f", ... ({len(names)} in all)" if len(names) > 12 else ""
        raise DataError(f"{case.source}: --scenario: required (known: "
                        f"{', '.join(names[:12])}{more})")
    K = None
    if args.gains:
        if args.controller in ("none", "avr", "avr_pss"):
            raise DataError(f"--gains: not with --controller {args.controller} (it has no gains)")
        _, K = resolve_gains(case, args.gains)
    tr = simulate(case, args.scenario, args.controller, t_end=args.t_end, K=K,
                  method=args.integrator)
    if args.gains:
        tr = replace(tr, controller=f"DFL law + gains {args.gains}")
    if args.out:
        write_csv(tr, Path(args.out))
    if args.plot:
        plot_trajectory(tr, Path(args.plot))
    s = tr.summary(case)
    print(json_text(s) if args.json else "\n".join(_simulate_text(case, s)))
    return 0


def cmd_run(args) -> int:
    """The main job: the whole pipeline and ``report.md``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    check_output_dir(args.out, "--out")
    case = load_case(args.case)
    if args.scenarios:
        case = replace(case, scenarios=tuple(case.scenario(x) for x in name_list(args.scenarios)))
    if args.points is not None and args.points < 1:
        raise DataError(f"--points: must be >= 1, got {args.points}")
    path = run(case, Path(args.out), audit_points=args.points, scheduler=scheduler_address(args))
    print(f"report: {path}")
    return 0
