"""The batch commands: ``cct`` (one scenario, or ``--all``), ``compare`` and ``study``; each
runs on local processes or, with ``--scheduler ADDRESS`` (or ``$DASK_SCHEDULER_ADDRESS``), on
a Dask cluster, and says where it ran."""

from __future__ import annotations

import sys
from pathlib import Path

from ..analysis.cct import batch, critical_clearing_time
from ..analysis.certified import DEFAULT_BUDGET_S
from ..analysis.compare import compare
from ..analysis.study import study
from ..control.controllers import CONTROLLERS
from ..data.load import load_case
from ..errors import DataError
from ..outputs import check_output_dir, json_text
from ..report.cct_report import write_cct_table
from ..report.compare_report import progress_line, verdict, write_outputs
from ..report.study_report import write_study
from ..report.tables import fmt
from .certified import cmd_cct_certified
from .helpers import controller_list, name_list, progress, ran_on_line, scheduler_address


def _where(args) -> str:
    addr = scheduler_address(args)
    return "local processes" if addr is None else f"Dask scheduler {addr}"


def _ran_on(rows: list[dict]) -> dict:
    backends = sorted({r["backend"] for r in rows})
    return {"backend": ",".join(backends), "workers": sorted({r["worker"] for r in rows})}


def _cct_progress(k: int, total: int, r: dict) -> None:
    cct = "-" if r["cct_s"] is None else f"{r['cct_s']:.3f} s"
    progress(f"  [{k}/{total}] {r['scenario']} / {r['controller']}: {cct}")


def cmd_cct(args) -> int:
    """Critical clearing times: one scenario, or ``--all`` on every core.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.certified:
        case = load_case(args.case)
        ctls = controller_list(case, args.controllers) if args.all else []
        return cmd_cct_certified(args, case, ctls)
    if (args.robust or args.budget != DEFAULT_BUDGET_S or args.gains or args.structure != "full"
            or args.pieces is not None):
        raise DataError("--robust, --budget, --gains, --structure, --pieces: only with --certified")
    if args.out:
        check_output_dir(args.out, "--out")
    case = load_case(args.case)
    if args.all:
        ctls = controller_list(case, args.controllers)
        print(f"CCT of {len(case.scenarios)} scenarios x {len(ctls)} controllers", file=sys.stderr)
        rows = batch(case, ctls, progress=_cct_progress, scheduler=scheduler_address(args))
        progress(ran_on_line(rows[0]["backend"], _where(args), [r["worker"] for r in rows]))
        if args.out:
            write_cct_table(rows, Path(args.out))
    else:
        if args.scenario is None:
            raise DataError(f"{case.source}: --scenario: required unless --all")
        if args.controller not in CONTROLLERS:
            raise DataError(f"--controller: unknown controller {args.controller!r}")
        rows = [critical_clearing_time(case, args.scenario, args.controller)]
    if args.json:
        print(json_text({"cct": rows, **({"ran_on": _ran_on(rows)} if args.all else {})}))
    else:
        for r in rows:
            cct = "beyond range / none" if r["cct_s"] is None else f"{r['cct_s']:.3f} s"
            print(f"{r['scenario']:<20s} {r['controller']:<8s} CCT {cct:<20s} ({r['note']})")
        if args.all and args.out:
            print(f"tables: {Path(args.out) / 'cct.csv'}, {Path(args.out) / 'cct.md'}")
    return 0


def _compare_progress(k: int, total: int, res) -> None:
    progress(progress_line(k, total, res))


def _compare_table(rows: list[dict]) -> list[str]:
    out = [f"{'scenario':<16s} {'controller':<9s} {'stable':<7s} {'CCT (s)':>8s} {'swing':>7s} "
           f"{'settle':>7s} {'Ef lim':>7s} {'Vt rec':>8s}"]
    for r in rows:
        out.append(f"{r['scenario']:<16s} {r['controller']:<9s} {'yes' if r['stable'] else 'NO':<7s} "
                   f"{fmt(r['cct_s']):>8s} {fmt(r['peak_swing_deg'], '{:.1f}'):>7s} "
                   f"{fmt(r['settling_time_s'], '{:.2f}'):>7s} {fmt(r['Ef_time_at_limit_s'], '{:.2f}'):>7s} "
                   f"{fmt(r['Vt_recovery_s'], '{:.2f}', 'not back'):>8s}")
    return out


def cmd_compare(args) -> int:
    """Every scenario x controller, with tables and plots under ``--out``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.out:
        check_output_dir(args.out, "--out")
    case = load_case(args.case)
    ctls = controller_list(case, args.controllers)
    names = name_list(args.scenarios) if args.scenarios else None
    for nm in names or []:
        case.scenario(nm)
    out = Path(args.out) if args.out else None
    print(f"comparison of {len(names or case.scenarios)} scenarios x {len(ctls)} controllers"
          + ("" if args.no_cct else " (with CCT bisection)"), file=sys.stderr)
    cmp = compare(case, ctls, scenarios=names, with_cct=not args.no_cct, progress=_compare_progress,
                  scheduler=scheduler_address(args))
    progress(ran_on_line(cmp.rows[0]["backend"], _where(args), [r["worker"] for r in cmp.rows]))
    if out is not None:
        write_outputs(case, cmp, out)
    if args.json:
        print(json_text({"rows": cmp.rows, "ran_on": _ran_on(cmp.rows)}))
        return 0
    print("\n".join(_compare_table(cmp.rows)))
    print()
    print("\n".join(verdict(cmp.rows, ctls)))
    if out:
        print(f"\ntables and plots: {out / 'compare.md'}, {out / 'compare.csv'}, {out / 'figures'}")
    return 0


def cmd_study(args) -> int:
    """The robustness study.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    if args.samples < 1:
        raise DataError(f"--samples: must be at least 1, got {args.samples}")
    if args.out:
        check_output_dir(args.out, "--out")
    case = load_case(args.case)
    res = study(case, samples=args.samples, seed=args.seed,
                progress=lambda k, n: progress(f"  study: {k}/{n} samples"),
                scheduler=scheduler_address(args))
    progress(f"ran on: {res['summary']['where']} ({res['summary']['backend']})")
    paths = write_study(res, Path(args.out)) if args.out else []
    s = res["summary"]
    if args.json:
        print(json_text(s))
        return 0
    print(f"Robustness study of {case.name}: {s['samples']} samples (seed {s['seed']}), "
          f"{s['simulated']} simulated, {s['skipped']} skipped")
    for c, v in s["controllers"].items():
        pk = v["peak_swing_deg_percentiles"]
        print(f"  {c:<8s} stable {v['stable_fraction']:.3f}" + ("" if pk is None else
              f"; peak swing median {pk[50]:.1f} deg (90 %: {pk[90]:.1f})"))
    for p in paths:
        print(f"  wrote {p}")
    return 0


