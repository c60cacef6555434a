"""``symdfl cct --certified``: certified critical clearing times beside the simulated ones
(:mod:`symdfl.analysis.certified`); exit 0 when a positive duration is certified, 4 when none."""

from __future__ import annotations

import os
import sys

from ..analysis.certified import MAX_BUDGET_S, certifiable, certified_batch, certified_cct
from ..control.controllers import CONTROLLERS, KIND, resolve_gains
from ..errors import DataError
from ..outputs import check_output_file, json_text
from ..report.tables import fmt
from .helpers import progress, scheduler_address

#: Exit status when no positive duration is certified.
EXIT_NONE_CERTIFIED = 4


def _line(r: dict) -> str:
    return (f"{r['scenario']:<16s} {r['controller']:<8s} certified {fmt(r['certified_cct_s'], '{:.3f}')} s"
            f"  simulated {fmt(r['simulated_cct_s'], '{:.3f}')} s  ratio {fmt(r['ratio'], '{:.3f}')}"
            f"  fast estimate {fmt(r['fast_estimate_s'], '{:.4f} s')}  [{r['method']}"
            f"{', re-checked' if r['checked'] else ''}; {r['boxes']} boxes, {r['wall_time_s']:.1f} s]"
            f"\n    {r['reason']}")


def _progress(k: int, total: int, r: dict) -> None:
    progress(f"  [{k}/{total}] {r['scenario']} / {r['controller']}: certified "
             f"{fmt(r['certified_cct_s'], '{:.3f}')} s")


def cmd_cct_certified(args, case, controllers) -> int:
    """The ``--certified`` branch of ``symdfl cct``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    case : Case
        The loaded case.
    controllers : list of str
        With ``--all``: the controllers asked for (``--controllers``), or every applicable one,
        of which those with a certified CCT are run.
    """
    if not 0 < args.budget <= MAX_BUDGET_S:          # NaN fails too; named as typed
        raise DataError(f"--budget: a positive number of seconds up to {MAX_BUDGET_S:g}, got "
                        f"{args.budget!r}")
    if args.pieces is not None and not 1 <= args.pieces <= 4096:
        raise DataError(f"--pieces: a whole number in [1, 4096], got {args.pieces}")
    kw = {"robust": args.robust, "budget_s": args.budget, "structure": args.structure}
    if args.all:
        if args.gains or args.pieces:
            raise DataError("--gains, --pieces: with --certified, for one scenario (not --all, "
                            "which runs one row per worker)")
        if args.out:
            raise DataError("--out: with --certified --all no proof file is written (name one "
                            "scenario and controller)")
        if args.controllers:
            for c in controllers:
                why = certifiable(case, c)
                if why:
                    raise DataError(f"--controllers: {c!r}: {why}")
        else:
            controllers = [c for c in controllers if not certifiable(case, c)]
            if not controllers:
                raise DataError(f"{case.source}: no controller of this case has a certified CCT "
                                f"(the DFL laws, or 'none' for one classical machine against an "
                                f"infinite bus)")
        print(f"certified CCT of {len(case.scenarios)} scenarios x {len(controllers)} controllers",
              file=sys.stderr)
        rows = certified_batch(case, controllers, progress=_progress,
                               scheduler=scheduler_address(args), **kw)
    else:
        kw["pieces"] = args.pieces if args.pieces is not None else (os.cpu_count() or 1)
        kw["scheduler"] = scheduler_address(args)
        if args.scenario is None:
            raise DataError(f"{case.source}: --scenario: required unless --all")
        if args.controller not in CONTROLLERS:
            raise DataError(f"--controller: unknown controller {args.controller!r}")
        out = str(check_output_file(args.out, "--out")) if args.out else None
        K = None
        if args.gains:
            if KIND.get(args.controller) != "dfl":
                raise DataError(f"--gains: with a DFL controller (robust, paper), not "
                                f"{args.controller!r}")
            _, K = resolve_gains(case, args.gains)
        rows = [certified_cct(case, args.scenario, args.controller, K=K, proof_path=out, **kw)]
        if args.gains:
            rows[0]["gains"] = args.gains
        if out:
            progress(f"proof: {out} (check with: symdfl check-proof {out})")
    if args.json:
        print(json_text(rows[0] if not args.all else {"certified": rows}))
    else:
        for r in rows:
            print(_line(r))
    return 0 if any((r["certified_cct_s"] or 0) > 0 for r in rows) else EXIT_NONE_CERTIFIED
