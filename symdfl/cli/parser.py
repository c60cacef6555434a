"""The argument parser of the command line, one function per command."""

from __future__ import annotations

import argparse

from ..analysis.certified import DEFAULT_BUDGET_S
from ..analysis.hypotheses import AUDIT_MAX_N
from ..data.load import BUILTIN_CASES
from ..control.controllers import CONTROLLERS
from ..control.robust import READINGS
from ..sim.simulate import METHODS
from .importing import cmd_import
from .batches import cmd_cct, cmd_compare, cmd_study
from .commands import (cmd_audit, cmd_check_proof, cmd_certify, cmd_design, cmd_modes,
                       cmd_powerflow, cmd_run, cmd_simulate, cmd_synthesize)


def _add_powerflow(sub, case_help: str) -> None:
    s = sub.add_parser("powerflow", help="operating points of every [[operating_point]]")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_powerflow)


def _add_audit(sub, case_help: str) -> None:
    s = sub.add_parser("audit", help="check the symbolic DFL derivation against the paper")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--json", action="store_true", help="print the full result as JSON")
    s.add_argument("--out", metavar="DIR", help="write audit.md and audit.json into DIR")
    s.add_argument("--points", type=int, help="sampled points per identity (default 10,000 up "
                                               "to 12 machines, then falling like 1/n^2)")
    s.add_argument("--seed", type=int, default=1997, help="sampling seed")
    s.set_defaults(func=cmd_audit)


def _add_design(sub, case_help: str) -> None:
    s = sub.add_parser("design", help="robust decentralized design: bounds, Riccati, gains")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--reading", choices=list(READINGS), default="spec",
                   help="reading of (21)-(23): " + "; ".join(f"{k}: {r.description}" for k, r in READINGS.items()))
    s.add_argument("--v", type=float, help="use this v_i for every machine (e.g. the paper's 0.2)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_design)


def _add_certify(sub, case_help: str) -> None:
    s = sub.add_parser("certify", help="LMI certification of V = sum x_i' P_i x_i (cvxpy + Clarabel)")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--gains", default="designed",
                   help="designed (symdfl design), paper (the printed gains), paper-alt (the other OCR "
                        "reading of k_Pe2) or a JSON file {\"K\": [[...]]}")
    s.add_argument("--full-P", action="store_true", dest="full_P",
                   help="also bisect alpha* with a full (not block-diagonal) P")
    s.add_argument("--lmi-form", default="auto", dest="lmi_form",
                   choices=("auto", "per-channel", "lumped", "compositional"),
                   help="the LMI solved: per-channel (up to 10 machines by default), lumped (one "
                        "flux and one speed input per machine; 11-39), or compositional (one LMI "
                        "per machine and an M-matrix coupling test; 40 and more); default auto")
    audit = s.add_mutually_exclusive_group()
    audit.add_argument("--no-audit", action="store_true", dest="no_audit",
                       help="skip the audit of the certificate's hypotheses against simulated "
                            "signals (it simulates every scenario; JSON 'assumptions' is then "
                            f"null); skipped by default above {AUDIT_MAX_N} machines")
    audit.add_argument("--audit", action="store_true",
                       help=f"run the audit also above {AUDIT_MAX_N} machines")
    s.add_argument("--out", metavar="FILE.json", help="write a certificate (at alpha = 1 if "
                   "certified, else at the largest certified alpha)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_certify)


def _add_synthesize(sub, case_help: str) -> None:
    s = sub.add_parser("synthesize", help="decentralized gains from the synthesis LMI")
    s.add_argument("case", nargs="?", help=case_help)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--kappa", type=float, help="bound on ||K_i||: find the largest certified alpha")
    g.add_argument("--alpha", type=float, default=1.0,
                   help="bound factor to certify with the smallest gains (default 1)")
    s.add_argument("--out", metavar="GAINS.json", help="write the gains as {\"K\": ...}")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_synthesize)


def _add_cct(sub, case_help: str) -> None:
    s = sub.add_parser("cct", help="critical clearing time by bisection (to 1 ms)")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--scenario", help="scenario name")
    s.add_argument("--controller", default="paper", help="one of: " + ", ".join(CONTROLLERS))
    s.add_argument("--all", action="store_true", help="every scenario with every controller, on all cores")
    s.add_argument("--controllers", help="with --all: comma-separated subset")
    s.add_argument("--out", metavar="DIR|PROOF.json",
                   help="with --all: write cct.csv and cct.md; with --certified: the proof file")
    s.add_argument("--json", action="store_true", help="print {\"cct\": [...]}")
    s.add_argument("--certified", action="store_true",
                   help="the certified CCT (every duration in [0, T] proved survived) beside the "
                        "simulated one; exit 4 when no positive duration is certified")
    s.add_argument("--robust", action="store_true",
                   help="with --certified: for every plant with T'd0 within the case's "
                        "Td0_uncertainty")
    s.add_argument("--gains", metavar="{designed,paper,paper-alt,FILE}",
                   help="with --certified: the DFL law with these gains (e.g. from synthesize --out)")
    s.add_argument("--pieces", type=int, metavar="N",
                   help="with --certified (one scenario): DFL pieces of durations proved at once, "
                        "one per worker (default one per core; on the cluster with --scheduler)")
    s.add_argument("--structure", choices=("full", "block-diagonal"), default="full",
                   help="with --certified: the DFL terminal region's P (default full)")
    s.add_argument("--budget", type=float, default=DEFAULT_BUDGET_S, metavar="SECONDS",
                   help=f"with --certified: wall-time budget of the DFL tube (default "
                        f"{DEFAULT_BUDGET_S:g} s; checked between batches of pieces, so the last "
                        f"batch may run past it; with --out the independent re-check comes "
                        f"after, about as long again)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster (default $DASK_SCHEDULER_ADDRESS, else local processes)")
    s.set_defaults(func=cmd_cct)


def _add_compare(sub, case_help: str) -> None:
    s = sub.add_parser("compare", help="every scenario x controller: stability, CCT, swing, "
                                       "settling, E_f use, V_t recovery; table and plots")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--controllers", help="comma-separated subset (default: every applicable one)")
    s.add_argument("--scenarios", help="comma-separated subset (default: all)")
    s.add_argument("--no-cct", dest="no_cct", action="store_true", help="skip the CCT bisections")
    s.add_argument("--out", metavar="DIR", help="write compare.md/.csv/.json and figures/")
    s.add_argument("--json", action="store_true", help="print {\"rows\": [...]}")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster (default $DASK_SCHEDULER_ADDRESS, else local processes)")
    s.set_defaults(func=cmd_compare)


def _add_modes(sub, case_help: str) -> None:
    s = sub.add_parser("modes", help="small-signal eigenvalues, damping, frequencies")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--controller", default="paper", choices=CONTROLLERS)
    s.add_argument("--operating-point", dest="operating_point", help="default: the first")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_modes)


def _add_study(sub, case_help: str) -> None:
    s = sub.add_parser("study", help="robustness study over random conditions, every controller")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--samples", type=int, default=200)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", metavar="DIR", help="write study.json, study.md, study.png")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster (default $DASK_SCHEDULER_ADDRESS, else local processes)")
    s.set_defaults(func=cmd_study)


def _add_check_proof(sub, case_help: str) -> None:
    s = sub.add_parser("check-proof", help="re-verify LMI certificates (exact arithmetic) and certified-CCT proofs (ball arithmetic)")
    s.add_argument("files", nargs="+", metavar="FILE.json")
    s.add_argument("--json", action="store_true",
                   help='print a JSON list: {"file", "kind", "valid", "verdict", "proved"} per file')
    s.set_defaults(func=cmd_check_proof)


def _add_simulate(sub, case_help: str) -> None:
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
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster (default $DASK_SCHEDULER_ADDRESS, else local processes)")
    s.add_argument("--integrator", choices=METHODS, default="auto",
                   help="rk4: fixed-step RK4, limiter switches located; rodas4: stiff, adaptive "
                        "Rodas4; dopri5: explicit adaptive Dormand-Prince 5(4), for loops that "
                        "are not stiff; auto (default): up to 12 machines rodas4 with the DFL "
                        "laws and LQR, dopri5 with the AVR (and PSS), rk4 with constant E_f "
                        "(as measured); "
                        "above, rodas4 where RK4's step would be below 1 ms")
    s.set_defaults(func=cmd_simulate)


def _add_run(sub, case_help: str) -> None:
    s = sub.add_parser("run", help="the main job: the whole pipeline and a report")
    s.add_argument("case", nargs="?", help=case_help)
    s.add_argument("--out", metavar="DIR", default="symdfl-report", help="report directory")
    s.add_argument("--points", type=int, help="audit points per identity (default 10,000 up "
                                               "to 12 machines, then falling like 1/n^2)")
    s.add_argument("--scenarios", help="comma-separated subset of the scenarios (default: all; the "
                                       "39-bus case's 66 took 3.2 min on 2 cores)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the comparison on a Dask cluster (default $DASK_SCHEDULER_ADDRESS)")
    s.set_defaults(func=cmd_run)



def _add_import(sub, case_help: str) -> None:
    s = sub.add_parser("import", help="a MATPOWER .m or PSS/E .raw file into a symdfl case file "
                                      "(checked against the file's stored voltages)")
    s.add_argument("source", help="a MATPOWER case file (.m) or a PSS/E raw file (.raw, v32-v35)")
    s.add_argument("--dyr", metavar="FILE.dyr", help="PSS/E dynamic data: GENROU and GENSAL "
                                                     "records become flux-decay machines, GENCLS "
                                                     "classical ones (with a MATPOWER file: "
                                                     "matched by bus, ID '1')")
    s.add_argument("--unknown-models", dest="unknown_models", choices=("error", "classical"),
                   default="error", help="a generator whose dyr records are all of other models: "
                                         "an error listing them (default), or a classical machine "
                                         "(x'_d = ZX, typical H, D = 0; marked as assumed)")
    s.add_argument("--infinite-bus", dest="infinite_bus", help="default: the slack bus")
    s.add_argument("--typical-machines", dest="typical_machines", action="store_true",
                   help="typical machine data by unit rating (Kundur 1994; marked as assumed)")
    s.add_argument("--scenarios", choices=("lines", "none"), default="lines",
                   help="a fault at each end of every line that does not island the grid")
    s.add_argument("--design", action="store_true",
                   help="append a [design] section by symdfl's rule (as the 39-bus case's), so "
                        "the DFL controllers can run")
    s.add_argument("--out", metavar="CASE.toml", required=True, help="the case file to write")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_import)


def build_parser() -> argparse.ArgumentParser:
    """The ``symdfl`` parser with every command.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = argparse.ArgumentParser(
        prog="symdfl",
        description="Derive, audit, design and simulate the robust decentralized DFL excitation "
                    "controller of Wang, Guo & Hill (Automatica 1997).")
    sub = p.add_subparsers(dest="command", required=True)
    case_help = (f"case: a built-in name ({', '.join(BUILTIN_CASES)}; wang1997 is the default) "
                 f"or a TOML file")
    for add in (_add_powerflow, _add_audit, _add_design, _add_certify, _add_synthesize, _add_cct, _add_compare, _add_modes, _add_study, _add_check_proof, _add_simulate, _add_import, _add_run):
        add(sub, case_help)
    return p
