"""The ``symdfl import`` command: a MATPOWER or PSS/E file into a symdfl case file, checked."""

from __future__ import annotations

import warnings
from pathlib import Path

from ..data.load import loads_case
from ..control.design_rule import generated_design
from ..control.loop import check_law_defined
from ..data.dyr import read_dyr
from ..data.matpower import bus_id, matpower_to_toml, read_matpower
from ..data.psse import read_raw
from ..errors import DataError
from ..grid.powerflow import solve_power_flow
from ..grid.stored_state import compare_stored
from ..outputs import check_output_file, json_text


def cmd_import(args) -> int:
    """Import SOURCE (MATPOWER ``.m`` or PSS/E ``.raw``), write the case, compare its power
    flow with the file's stored voltages.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    out = check_output_file(args.out, "--out")
    if args.dyr and args.typical_machines:
        raise DataError("--dyr, --typical-machines: give one source of machine data, not both")
    if not args.dyr and not args.typical_machines:
        raise DataError(f"{args.source}: no dynamic data: give --dyr FILE.dyr or "
                        f"--typical-machines")
    psse = Path(args.source).suffix.lower() == ".raw"
    mp = read_raw(args.source) if psse else read_matpower(args.source)
    dyn, others = None, {}
    if args.dyr:
        recs, others, unit_models = read_dyr(args.dyr)
        dyn = (recs, args.dyr, unit_models)
    elif args.unknown_models != "error":
        raise DataError("--unknown-models: applies to a dyr file's records (give --dyr)")
    text, info = matpower_to_toml(mp, infinite_bus=args.infinite_bus,
                                  typical_machines=args.typical_machines,
                                  scenarios=args.scenarios, dynamics=dyn,
                                  unknown_models=args.unknown_models)
    design = None
    if args.design:
        section, design = generated_design(text, f"{args.source} (as imported)")
        text += "\n" + section
    case = loads_case(text, f"{args.source} (as imported)")
    out.write_text(text)
    op = solve_power_flow(case, case.operating_points[0])
    if design is not None:
        _design_warnings(args.source, design, case, op)
    stored = {bus_id(b[0]): (b[7], b[8]) for b in mp.bus}
    cmp = compare_stored(case, op, stored)
    if not cmp["within"]:
        warnings.warn(f"{args.source}: the solved power flow differs from the file's stored "
                      f"voltages by up to {cmp['vm_pu']:.3g} p.u. (bus {cmp['vm_bus']}) and "
                      f"{cmp['va_deg']:.3g} deg (bus {cmp['va_bus']}): the stored state is not "
                      f"this model's solution (e.g. solved with generator Q limits, or rounded)",
                      RuntimeWarning, stacklevel=1)
    report = {"source": args.source, "case": str(out), **info, "stored_state": cmp,
              "scenarios": len(case.scenarios),
              "machine_data": "assumed (typical values)" if dyn is None else
              f"{args.dyr} (GENROU/GENSAL, GENCLS classical; excitation assumed)"}
    if psse:
        report["converted"] = mp.notes
    if design is not None:
        report["design"] = design
    if dyn is not None:
        report["dyr_records_left_out"] = others
    if args.json:
        print(json_text(report))
    else:
        data = "typical data, assumed" if dyn is None else f"data from {Path(args.dyr).name}"
        print(f"{Path(args.source).name} -> {out}: {info['buses']} buses, {info['lines']} lines, "
              f"{info['machines']} machines ({data}), infinite bus "
              f"{info['infinite_bus']}, {len(case.scenarios)} scenarios")
        if dyn is not None and info["classical"]:
            print(f"classical machines (constant E', not excited): {len(info['classical'])}: "
                  f"{', '.join(info['classical'][:12])}{' ...' if len(info['classical']) > 12 else ''}")
        if dyn is not None:
            worst = max(info["Xq_p_over_Xd_p"].items(), key=lambda kv: abs(kv[1] - 1), default=None)
            if worst:
                print(f"model error: X'q/X'd up to {worst[1]:.3g} ({worst[0]}; the flux-decay "
                      f"model takes 1); dyr records left out: "
                      f"{', '.join(f'{k} x{v}' for k, v in others.items()) or 'none'}")
        print(f"power flow against the stored voltages: worst {cmp['vm_pu']:.2e} p.u. "
              f"(bus {cmp['vm_bus']}), {cmp['va_deg']:.2e} deg (bus {cmp['va_bus']})")
    return 0


def _design_warnings(source: str, design: dict, case, op) -> None:
    """--design's warnings: machines without a stabilizing Riccati solution (the robust
    controller cannot run), machines where the DFL law is singular (condensers)."""
    if design["unsolvable"]:
        bad = list(design["unsolvable"])
        warnings.warn(f"{source}: --design: {len(bad)} machine(s) have no stabilizing "
                      f"Riccati solution for any v in (0, 1]: {', '.join(bad[:12])}"
                      f"{' ...' if len(bad) > 12 else ''}; the robust controller cannot run "
                      f"(symdfl design says why)", RuntimeWarning, stacklevel=2)
    try:
        check_law_defined(case, op)
    except DataError as exc:              # condensers: the DFL controllers cannot run
        warnings.warn(f"{source}: --design: {str(exc).removeprefix('controller: ')}",
                      RuntimeWarning, stacklevel=2)
