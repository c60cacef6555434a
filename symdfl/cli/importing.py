"""The ``symdfl import`` command: a MATPOWER file into a symdfl case file, checked."""

from __future__ import annotations

import warnings
from pathlib import Path

from ..data.load import loads_case
from ..data.matpower import bus_id, matpower_to_toml, read_matpower
from ..errors import DataError
from ..grid.powerflow import solve_power_flow
from ..grid.stored_state import compare_stored
from ..outputs import check_output_file, json_text


def cmd_import(args) -> int:
    """Import SOURCE (MATPOWER ``.m``), write the case, compare its power flow with the file's
    stored voltages.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    """
    out = check_output_file(args.out, "--out")
    if args.dyr:
        raise DataError("--dyr: PSS/E dynamic data is not supported yet (issue 16); use "
                        "--typical-machines")
    if not args.typical_machines:
        raise DataError(f"{args.source}: a MATPOWER file has no dynamic data: give --dyr FILE.dyr "
                        f"or --typical-machines")
    mp = read_matpower(args.source)
    text, info = matpower_to_toml(mp, infinite_bus=args.infinite_bus, typical_machines=True,
                                  scenarios=args.scenarios)
    case = loads_case(text, f"{args.source} (as imported)")
    out.write_text(text)
    op = solve_power_flow(case, case.operating_points[0])
    stored = {bus_id(b[0]): (b[7], b[8]) for b in mp.bus}
    cmp = compare_stored(case, op, stored)
    if not cmp["within"]:
        warnings.warn(f"{args.source}: the solved power flow differs from the file's stored "
                      f"voltages by up to {cmp['vm_pu']:.3g} p.u. (bus {cmp['vm_bus']}) and "
                      f"{cmp['va_deg']:.3g} deg (bus {cmp['va_bus']}): the stored state is not "
                      f"this model's solution (e.g. solved with generator Q limits, or rounded)",
                      RuntimeWarning, stacklevel=1)
    report = {"source": args.source, "case": str(out), **info, "stored_state": cmp,
              "scenarios": len(case.scenarios), "machine_data": "assumed (typical values)"}
    if args.json:
        print(json_text(report))
    else:
        print(f"{Path(args.source).name} -> {out}: {info['buses']} buses, {info['lines']} lines, "
              f"{info['machines']} machines (typical data, assumed), infinite bus "
              f"{info['infinite_bus']}, {len(case.scenarios)} scenarios")
        print(f"power flow against the stored voltages: worst {cmp['vm_pu']:.2e} p.u. "
              f"(bus {cmp['vm_bus']}), {cmp['va_deg']:.2e} deg (bus {cmp['va_bus']})")
    return 0
