"""One parser per section of a case file (format: ``docs/case-format.md``).

Each takes the section's :class:`~symdfl.data.fields.Table` (and what earlier sections
defined) and returns frozen dataclasses; every error names the file and the field.
"""

from __future__ import annotations

import math

from ..errors import DataError
from .fields import LIMITS as L
from .fields import Table, line_x, named, per_machine, unique
from .types import (MACHINE_MODELS, Bus, Fault, InfiniteBus, Line, Machine, OperatingPointSpec,
                    Saturation, Scenario)


def parse_system(top: Table) -> tuple[str, float]:
    """``[system]``: the case name and the nominal angular frequency omega0 (rad/s).

    Parameters
    ----------
    top : Table
        The whole file.
    """
    system = top.sub("system")
    system.unknown({"name", "omega0", "description", "source"})
    return system.str("name"), system.num("omega0", positive=True, lim=L["omega0"], unit="rad/s")


def parse_buses(top: Table) -> tuple[Bus, ...]:
    """``[[bus]]``: ids unique, loads in p.u.

    Parameters
    ----------
    top : Table
        The whole file.
    """
    buses = []
    for t in top.array("bus"):
        bid = named(t, "id")
        t.unknown({"id", "load_p", "load_q", "gs", "bs", "name"})
        buses.append(Bus(bid, t.num("load_p", 0.0, lim=L["load"], unit="p.u."),
                         t.num("load_q", 0.0, lim=L["load"], unit="p.u."),
                         t.num("gs", 0.0, lim=L["shunt"], unit="p.u."),
                         t.num("bs", 0.0, lim=L["shunt"], unit="p.u.")))
    unique(top.src, "bus", [b.id for b in buses])
    return tuple(buses)


def parse_lines(top: Table, bus_ids: set[str]) -> dict[str, Line]:
    """``[[line]]``: both ends known and different, x nonzero (< 0 for a series capacitor, or
    a star equivalent's branch), r, b >= 0, tap > 0.

    Parameters
    ----------
    top : Table
        The whole file.
    bus_ids : set of str
        The known buses.
    """
    lines: dict[str, Line] = {}
    for t in top.array("line"):
        lname = named(t, "name")
        t.unknown({"name", "from", "to", "x", "r", "b", "tap", "shift_deg"})
        if lname in lines:
            raise DataError(f"{top.src}: line: duplicate name {lname!r}")
        a, b = t.str("from"), t.str("to")
        for key, bid in (("from", a), ("to", b)):
            if bid not in bus_ids:
                raise t.err(key, f"unknown bus {bid!r}")
        if a == b:
            raise t.err("to", f"a line must join two different buses, both are {a!r}")
        x = t.num("x", unit="p.u.")
        lo, hi = L["x"]
        if not lo <= abs(x) <= hi:
            raise t.err("x", f"|x| must be in [{lo:g}, {hi:g}] p.u. (x < 0 is a series capacitor), "
                             f"got {x!r}")
        lines[lname] = Line(lname, a, b, x,
                            t.num("r", 0.0, nonneg=True, lim=L["r"], unit="p.u."),
                            t.num("b", 0.0, lim=L["b"], unit="p.u."),
                            t.num("tap", 1.0, positive=True, lim=L["tap"]),
                            math.radians(t.num("shift_deg", 0.0, lim=L["shift_deg"], unit="deg")))
    return lines


def _machine(t: Table, bus_ids: set[str]) -> Machine:
    mname = named(t, "name")
    model = t.str("model", "flux_decay")
    if model not in MACHINE_MODELS:
        raise t.err("model", f"unknown machine model {model!r} (choose from "
                             f"{', '.join(MACHINE_MODELS)})")
    if model == "classical":
        extra = sorted(set(t.data) - {"name", "bus", "model", "H", "D", "xd_p"})
        if extra:
            raise t.err(extra[0], f"a classical machine has only H, D and xd_p (constant E' "
                                  f"behind x'_d, not excited); remove {', '.join(extra)}")
    t.unknown({"name", "bus", "model", "H", "D", "xd", "xd_p", "Td0_p", "kc", "xad", "Ef_min",
               "Ef_max", "saturation"})
    if "bus" not in t.data:
        raise t.err("bus", "machine has no terminal bus (field 'bus' is missing)")
    bus = t.str("bus")
    if bus not in bus_ids:
        raise t.err("bus", f"unknown bus {bus!r}")
    if model == "classical":
        return Machine.classical_machine(mname, bus, t.num("H", positive=True, lim=L["H"], unit="s"),
                                         t.num("D", nonneg=True, lim=L["D"], unit="p.u."),
                                         t.num("xd_p", positive=True, lim=L["xd"], unit="p.u."))
    sat = None
    if t.has("saturation"):
        s = t.sub("saturation")
        s.unknown({"a", "b", "n"})
        sat = Saturation(s.num("a", positive=True, lim=L["sat_a"]), s.num("b", nonneg=True, lim=L["sat_b"]),
                         s.num("n", positive=True, lim=L["sat_n"]))
    m = Machine(mname, bus, t.num("H", positive=True, lim=L["H"], unit="s"),
                t.num("D", nonneg=True, lim=L["D"], unit="p.u."),
                t.num("xd", positive=True, lim=L["xd"], unit="p.u."),
                t.num("xd_p", positive=True, lim=L["xd"], unit="p.u."),
                t.num("Td0_p", positive=True, lim=L["Td0_p"], unit="s"),
                t.num("kc", positive=True, lim=L["kc"]),
                t.num("xad", positive=True, lim=L["xd"], unit="p.u."),
                t.num("Ef_min", lim=L["Ef"], unit="p.u."),
                t.num("Ef_max", lim=L["Ef"], unit="p.u."), sat)
    if m.xd_p >= m.xd:
        raise t.err("xd_p", f"x'_d = {m.xd_p} must be smaller than x_d = {m.xd}")
    if m.Ef_min >= m.Ef_max:
        raise t.err("Ef_max", f"Ef_max = {m.Ef_max} must exceed Ef_min = {m.Ef_min}")
    return m


def parse_machines(top: Table, bus_ids: set[str]) -> tuple[Machine, ...]:
    """``[[machine]]``: flux-decay (or ``model = "classical"``) data, one machine per terminal bus.

    Parameters
    ----------
    top : Table
        The whole file.
    bus_ids : set of str
        The known buses.
    """
    machines = [_machine(t, bus_ids) for t in top.array("machine")]
    unique(top.src, "machine", [m.name for m in machines])
    for i, m in enumerate(machines):
        for other in machines[:i]:
            if other.bus == m.bus:
                raise DataError(f"{top.src}: machine[{i}] ({m.name}).bus: bus {m.bus!r} already "
                                f"holds machine {other.name!r}; one machine per terminal bus")
    return tuple(machines)


def parse_infinite_bus(top: Table, bus_ids: set[str], machines: tuple[Machine, ...]) -> InfiniteBus:
    """``[infinite_bus]``: its own bus, voltage ``V`` and angle (degrees in the file).

    Parameters
    ----------
    top : Table
        The whole file.
    bus_ids : set of str
        The known buses.
    machines : tuple of Machine
        The machines (their terminal buses are not available).
    """
    ib = top.sub("infinite_bus")
    ib.unknown({"bus", "V", "angle_deg"})
    inf_bus = ib.str("bus")
    if inf_bus not in bus_ids:
        raise ib.err("bus", f"unknown bus {inf_bus!r}")
    if inf_bus in {m.bus for m in machines}:
        raise ib.err("bus", f"bus {inf_bus!r} is a machine terminal; the infinite bus needs its own bus")
    return InfiniteBus(inf_bus, ib.num("V", positive=True, lim=L["V_inf"], unit="p.u."),
                       math.radians(ib.num("angle_deg", 0.0, lim=L["angle_deg"],
                                           unit="deg")))


def parse_operating_points(top: Table, mnames: list[str],
                           lines: dict[str, Line]) -> tuple[OperatingPointSpec, ...]:
    """``[[operating_point]]``: Pm and V_t per machine, optional line reactances.

    Parameters
    ----------
    top : Table
        The whole file.
    mnames : list of str
        The machine names.
    lines : dict
        The known lines by name.
    """
    ops = []
    for t in top.array("operating_point"):
        oname = named(t, "name")
        t.unknown({"name", "Pm", "Vt", "line_x", "description"})
        ops.append(OperatingPointSpec(oname, per_machine(t, "Pm", mnames, positive=False,
                                                         lim=L["Pm"]),
                                      per_machine(t, "Vt", mnames, positive=True, lim=L["Vt"]),
                                      line_x(t, lines)))
    unique(top.src, "operating_point", [o.name for o in ops])
    return tuple(ops)


def _fault(t: Table, lines: dict[str, Line]) -> Fault:
    f = t.sub("fault")
    f.unknown({"line", "location", "t_fault", "t_open", "t_reclose"})
    fline = f.str("line")
    if fline not in lines:
        raise f.err("line", f"fault on a line that does not exist: {fline!r} "
                            f"(known: {', '.join(lines)})")
    loc = f.num("location")
    if not 0.0 <= loc <= 1.0:
        raise f.err("location", f"fault location must be in [0, 1], got {loc}")
    if 0.0 < loc < 1.0 and (lines[fline].tap != 1.0 or lines[fline].shift != 0.0):
        raise f.err("location", f"a fault inside line {fline!r} is not defined: it is a "
                                f"transformer (tap {lines[fline].tap}, shift "
                                f"{math.degrees(lines[fline].shift):g} deg; use location 0 or 1)")
    t_fault = f.num("t_fault", nonneg=True, lim=L["t"], unit="s")
    t_open = f.num("t_open", nonneg=True, lim=L["t"], unit="s")
    t_reclose = f.num("t_reclose", nonneg=True, lim=L["t"], unit="s") if f.has("t_reclose") else None
    if not t_open > t_fault:
        raise f.err("t_open", f"events out of order: t_open = {t_open} must be after "
                              f"t_fault = {t_fault}")
    if t_reclose is not None and not t_reclose > t_open:
        raise f.err("t_reclose", f"events out of order: t_reclose = {t_reclose} must be "
                                 f"after t_open = {t_open}")
    return Fault(fline, loc, t_fault, t_open, t_reclose)


def _lines_out(t: Table, lines: dict[str, Line], fline: str) -> tuple[str, ...]:
    if not t.has("lines_out"):
        return ()
    lo = t.data["lines_out"]
    if not isinstance(lo, list) or not all(isinstance(x, str) for x in lo):
        raise t.err("lines_out", "expected an array of line names")
    for x in lo:
        if x not in lines:
            raise t.err("lines_out", f"no line named {x!r}")
        if x == fline:
            raise t.err("lines_out", f"the faulted line {x!r} cannot be out of service")
    return tuple(lo)


def parse_scenarios(top: Table, op_names: set[str], lines: dict[str, Line]) -> tuple[Scenario, ...]:
    """``[[scenario]]``: a fault sequence with events in order, from a known operating point.

    Parameters
    ----------
    top : Table
        The whole file.
    op_names : set of str
        The operating points' names.
    lines : dict
        The known lines by name.
    """
    scenarios = []
    for t in top.array("scenario", required=False):
        sname = named(t, "name")
        t.unknown({"name", "operating_point", "fault", "t_end", "line_x", "lines_out",
                   "description"})
        opn = t.str("operating_point")
        if opn not in op_names:
            raise t.err("operating_point", f"no operating point named {opn!r} "
                                           f"(known: {', '.join(sorted(op_names))})")
        fault = _fault(t, lines)
        t_end = t.num("t_end", positive=True, lim=L["t"], unit="s")
        last = fault.t_reclose if fault.t_reclose is not None else fault.t_open
        if not t_end > last:
            raise t.err("t_end", f"events out of order: t_end = {t_end} must be after the last "
                                 f"event at {last}")
        scenarios.append(Scenario(sname, opn, fault, t_end, line_x(t, lines),
                                  _lines_out(t, lines, fault.line),
                                  str(t.data.get("description", ""))))
    unique(top.src, "scenario", [s.name for s in scenarios])
    return tuple(scenarios)
