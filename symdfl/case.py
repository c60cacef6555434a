"""Case data: frozen dataclasses, the TOML loader and its validation.

A case file (format in ``docs/case-format.md``) describes buses, lines,
machines, the infinite bus, operating points and fault scenarios.  Loading
validates everything once and raises :class:`~symdfl.errors.DataError` with a
one-line message ``FILE: FIELD: what is wrong``.  Nothing is corrected and no
physical constant has a default.

Angles are radians inside; the only degree field is ``infinite_bus.angle_deg``.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import DataError

BUILTIN_CASES = ("wang1997", "ieee39", "wscc9")


@dataclass(frozen=True, slots=True)
class Bus:
    """A network bus; ``load_p``/``load_q`` (p.u.) become constant impedances."""

    id: str
    load_p: float = 0.0
    load_q: float = 0.0


@dataclass(frozen=True, slots=True)
class Line:
    """A line or transformer, pi model: series ``r + j x``, total shunt ``b`` (p.u.);
    ``tap``: off-nominal ratio of an ideal transformer at the ``from`` end (1: none)."""

    name: str
    from_bus: str
    to_bus: str
    x: float
    r: float = 0.0
    b: float = 0.0
    tap: float = 1.0


@dataclass(frozen=True, slots=True)
class Saturation:
    """Saturation of SPEC.md section 4: k_s = 1 + (b/a) E'_q^(n-1)."""

    a: float
    b: float
    n: float


@dataclass(frozen=True, slots=True)
class Machine:
    """Flux-decay machine data (p.u. on the system base, seconds)."""

    name: str
    bus: str
    H: float
    D: float
    xd: float
    xd_p: float
    Td0_p: float
    kc: float
    xad: float
    Ef_min: float
    Ef_max: float
    saturation: Saturation | None = None


@dataclass(frozen=True, slots=True)
class InfiniteBus:
    """The infinite bus: a node of fixed voltage ``V`` at angle ``angle`` (rad)."""

    bus: str
    V: float
    angle: float


@dataclass(frozen=True, slots=True)
class OperatingPointSpec:
    """Mechanical power and terminal voltage per machine (machine order)."""

    name: str
    Pm: tuple[float, ...]
    Vt: tuple[float, ...]
    line_x: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class Fault:
    """A three-phase fault on ``line`` at fraction ``location`` from its from-bus."""

    line: str
    location: float
    t_fault: float
    t_open: float
    t_reclose: float | None


@dataclass(frozen=True, slots=True)
class Scenario:
    """A fault sequence run from an operating point.

    ``line_x`` and ``lines_out`` change the network of every stage of this
    scenario (on top of the operating point's ``line_x``); the operating point
    is re-solved on that network.
    """

    name: str
    operating_point: str
    fault: Fault
    t_end: float
    line_x: tuple[tuple[str, float], ...] = ()
    lines_out: tuple[str, ...] = ()
    description: str = ""


@dataclass(frozen=True, slots=True)
class MachineDesign:
    """Designer's choices for one machine (Section 4): ``Q_i`` diagonal, ``|Pe_i|max``,
    ``v_i`` and ``lambda_i`` (for all of machine i's channels), and the loss factor
    ``rho_i >= 1`` that bounds |Y_ij| <= rho_i |B_ij| on a lossy network (1: lossless)."""

    name: str
    Q: tuple[float, float, float]
    Pe_max: float
    v: float
    lam: float
    loss_factor: float = 1.0


@dataclass(frozen=True, slots=True)
class DesignSpec:
    """The ``[design]`` section: uncertainty data and every machine's choices."""

    Td0_uncertainty: float
    Ef_ceiling_factor: float
    machines: tuple[MachineDesign, ...]
    paper_v: float | None = None


@dataclass(frozen=True, slots=True)
class ExciterSpec:
    """Conventional excitation of the ``avr`` / ``avr_pss`` baselines (``[design.avr]``,
    ``[design.pss]``; every field has a documented default, docs/case-format.md).

    AVR: a static exciter (IEEE ST1A with T_A = 0, T_B = T_C, no rate feedback):
    ``E_f = K_A (V_ref - v_m + v_s)`` within [Ef_min, Ef_max], ``T_R dv_m/dt = V_t - v_m``.
    PSS: ``v_s = K_S [sT_W/(1+sT_W)] [(1+sT_1)/(1+sT_2)]^2 (omega/omega0)``; T_1 and K_S
    per machine by the tuning rule of ``symdfl.exciter`` unless given here."""

    K_A: float = 200.0
    T_R: float = 0.02
    T_W: float = 10.0
    T2: float = 0.05
    zeta: float = 0.15
    K_S: tuple[tuple[str, float], ...] = ()
    T1: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, slots=True)
class Case:
    """A whole validated case.  ``raw`` keeps the parsed TOML for later stages."""

    name: str
    omega0: float
    buses: tuple[Bus, ...]
    lines: tuple[Line, ...]
    machines: tuple[Machine, ...]
    infinite_bus: InfiniteBus
    operating_points: tuple[OperatingPointSpec, ...]
    scenarios: tuple[Scenario, ...]
    source: str
    sha256: str
    paper_gains: tuple[tuple[float, float, float], ...] | None = None
    paper_gains_alt: tuple[tuple[float, float, float], ...] | None = None
    design: DesignSpec | None = None
    exciter: ExciterSpec = ExciterSpec()
    raw: dict[str, Any] = field(repr=False, compare=False, hash=False, default_factory=dict)

    @property
    def n(self) -> int:
        """Number of machines (the infinite bus not counted)."""
        return len(self.machines)

    @property
    def machine_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.machines)

    def operating_point(self, name: str) -> OperatingPointSpec:
        for op in self.operating_points:
            if op.name == name:
                return op
        known = ", ".join(op.name for op in self.operating_points)
        raise DataError(f"{self.source}: no operating point named {name!r} (known: {known})")

    def scenario(self, name: str) -> Scenario:
        for sc in self.scenarios:
            if sc.name == name:
                return sc
        known = ", ".join(sc.name for sc in self.scenarios)
        raise DataError(f"{self.source}: no scenario named {name!r} (known: {known})")

    def line(self, name: str) -> Line:
        for ln in self.lines:
            if ln.name == name:
                return ln
        raise DataError(f"{self.source}: no line named {name!r}")


# ----------------------------------------------------------------------------
# Reading with field paths


class _Table:
    """A TOML table read with its path, so every error names the field."""

    def __init__(self, src: str, path: str, data: Any):
        if not isinstance(data, dict):
            raise DataError(f"{src}: {path}: expected a table, got {type(data).__name__}")
        self.src, self.path, self.data = src, path, data

    def err(self, key: str | None, msg: str) -> DataError:
        where = self.path if key is None else (f"{self.path}.{key}" if self.path else key)
        return DataError(f"{self.src}: {where}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.data

    def str(self, key: str, default: str | None = None) -> str:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "required field is missing")
        v = self.data[key]
        if not isinstance(v, str) or not v:
            raise self.err(key, f"expected a non-empty string, got {v!r}")
        return v

    def num(self, key: str, default: float | None = None, *, positive: bool = False,
            nonneg: bool = False) -> float:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "required field is missing")
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(key, f"expected a finite number, got {v!r}")
        v = float(v)
        if positive and v <= 0:
            raise self.err(key, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.err(key, f"must be >= 0, got {v!r}")
        return v

    def sub(self, key: str) -> _Table:
        if key not in self.data:
            raise self.err(key, "required table is missing")
        return _Table(self.src, f"{self.path}.{key}" if self.path else key, self.data[key])

    def array(self, key: str, *, required: bool = True) -> list[_Table]:
        if key not in self.data:
            if required:
                raise self.err(key, f"at least one [[{key}]] entry is required")
            return []
        v = self.data[key]
        if not isinstance(v, list):
            raise self.err(key, "expected an array of tables ([[...]])")
        return [_Table(self.src, f"{key}[{i}]", item) for i, item in enumerate(v)]

    def unknown(self, allowed: set[str]) -> None:
        extra = sorted(set(self.data) - allowed)
        if extra:
            raise self.err(None, f"unknown field(s) {', '.join(extra)} "
                                 f"(allowed: {', '.join(sorted(allowed))})")


def _named(t: _Table, key: str) -> str:
    name = t.str(key)
    t.path = f"{t.path} ({name})"
    return name


def _unique(src: str, kind: str, names: list[str]) -> None:
    seen: set[str] = set()
    for nm in names:
        if nm in seen:
            raise DataError(f"{src}: {kind}: duplicate name {nm!r}")
        seen.add(nm)


def _per_machine(t: _Table, key: str, machines: list[str], *, positive: bool) -> tuple[float, ...]:
    sub = t.sub(key)
    sub.unknown(set(machines))
    return tuple(sub.num(m, positive=positive) for m in machines)


def _line_x(t: _Table, lines: dict[str, Line]) -> tuple[tuple[str, float], ...]:
    if not t.has("line_x"):
        return ()
    sub = t.sub("line_x")
    out = []
    for name in sub.data:
        if name not in lines:
            raise sub.err(name, f"no line named {name!r} (known: {', '.join(lines)})")
        out.append((name, sub.num(name, positive=True)))
    return tuple(out)


def _parse(data: dict[str, Any], src: str, sha: str) -> Case:
    top = _Table(src, "", data)
    top.unknown({"system", "bus", "line", "machine", "infinite_bus", "operating_point",
                 "scenario", "design", "paper_gains", "paper_gains_alt", "source"})
    system = top.sub("system")
    system.unknown({"name", "omega0", "description", "source"})
    name = system.str("name")
    omega0 = system.num("omega0", positive=True)

    buses = []
    for t in top.array("bus"):
        bid = _named(t, "id")
        t.unknown({"id", "load_p", "load_q", "name"})
        buses.append(Bus(bid, t.num("load_p", 0.0), t.num("load_q", 0.0)))
    _unique(src, "bus", [b.id for b in buses])
    bus_ids = {b.id for b in buses}

    lines: dict[str, Line] = {}
    for t in top.array("line"):
        lname = _named(t, "name")
        t.unknown({"name", "from", "to", "x", "r", "b", "tap"})
        if lname in lines:
            raise DataError(f"{src}: line: duplicate name {lname!r}")
        a, b = t.str("from"), t.str("to")
        for key, bid in (("from", a), ("to", b)):
            if bid not in bus_ids:
                raise t.err(key, f"unknown bus {bid!r}")
        if a == b:
            raise t.err("to", f"a line must join two different buses, both are {a!r}")
        lines[lname] = Line(lname, a, b, t.num("x", positive=True), t.num("r", 0.0, nonneg=True),
                            t.num("b", 0.0, nonneg=True), t.num("tap", 1.0, positive=True))

    machines = []
    for t in top.array("machine"):
        mname = _named(t, "name")
        t.unknown({"name", "bus", "H", "D", "xd", "xd_p", "Td0_p", "kc", "xad", "Ef_min",
                   "Ef_max", "saturation"})
        if "bus" not in t.data:
            raise t.err("bus", "machine has no terminal bus (field 'bus' is missing)")
        bus = t.str("bus")
        if bus not in bus_ids:
            raise t.err("bus", f"unknown bus {bus!r}")
        sat = None
        if t.has("saturation"):
            s = t.sub("saturation")
            s.unknown({"a", "b", "n"})
            sat = Saturation(s.num("a", positive=True), s.num("b", nonneg=True),
                             s.num("n", positive=True))
        m = Machine(mname, bus, t.num("H", positive=True), t.num("D", nonneg=True),
                    t.num("xd", positive=True), t.num("xd_p", positive=True),
                    t.num("Td0_p", positive=True), t.num("kc", positive=True),
                    t.num("xad", positive=True), t.num("Ef_min"), t.num("Ef_max"), sat)
        if m.xd_p >= m.xd:
            raise t.err("xd_p", f"x'_d = {m.xd_p} must be smaller than x_d = {m.xd}")
        if m.Ef_min >= m.Ef_max:
            raise t.err("Ef_max", f"Ef_max = {m.Ef_max} must exceed Ef_min = {m.Ef_min}")
        machines.append(m)
    _unique(src, "machine", [m.name for m in machines])
    mnames = [m.name for m in machines]
    for i, m in enumerate(machines):
        for other in machines[:i]:
            if other.bus == m.bus:
                raise DataError(f"{src}: machine[{i}] ({m.name}).bus: bus {m.bus!r} already "
                                f"holds machine {other.name!r}; one machine per terminal bus")

    ib = top.sub("infinite_bus")
    ib.unknown({"bus", "V", "angle_deg"})
    inf_bus = ib.str("bus")
    if inf_bus not in bus_ids:
        raise ib.err("bus", f"unknown bus {inf_bus!r}")
    if inf_bus in {m.bus for m in machines}:
        raise ib.err("bus", f"bus {inf_bus!r} is a machine terminal; the infinite bus needs its own bus")
    infinite = InfiniteBus(inf_bus, ib.num("V", positive=True), math.radians(ib.num("angle_deg", 0.0)))

    ops = []
    for t in top.array("operating_point"):
        oname = _named(t, "name")
        t.unknown({"name", "Pm", "Vt", "line_x", "description"})
        ops.append(OperatingPointSpec(oname, _per_machine(t, "Pm", mnames, positive=False),
                                      _per_machine(t, "Vt", mnames, positive=True),
                                      _line_x(t, lines)))
    _unique(src, "operating_point", [o.name for o in ops])
    op_names = {o.name for o in ops}

    scenarios = []
    for t in top.array("scenario", required=False):
        sname = _named(t, "name")
        t.unknown({"name", "operating_point", "fault", "t_end", "line_x", "lines_out",
                   "description"})
        opn = t.str("operating_point")
        if opn not in op_names:
            raise t.err("operating_point", f"no operating point named {opn!r} "
                                           f"(known: {', '.join(sorted(op_names))})")
        f = t.sub("fault")
        f.unknown({"line", "location", "t_fault", "t_open", "t_reclose"})
        fline = f.str("line")
        if fline not in lines:
            raise f.err("line", f"fault on a line that does not exist: {fline!r} "
                                f"(known: {', '.join(lines)})")
        loc = f.num("location")
        if not 0.0 <= loc <= 1.0:
            raise f.err("location", f"fault location must be in [0, 1], got {loc}")
        if 0.0 < loc < 1.0 and lines[fline].tap != 1.0:
            raise f.err("location", f"a fault inside line {fline!r} is not defined: it has an "
                                    f"off-nominal tap {lines[fline].tap} (use location 0 or 1)")
        t_fault = f.num("t_fault", nonneg=True)
        t_open = f.num("t_open")
        t_reclose = f.num("t_reclose") if f.has("t_reclose") else None
        t_end = t.num("t_end", positive=True)
        if not t_open > t_fault:
            raise f.err("t_open", f"events out of order: t_open = {t_open} must be after "
                                  f"t_fault = {t_fault}")
        if t_reclose is not None and not t_reclose > t_open:
            raise f.err("t_reclose", f"events out of order: t_reclose = {t_reclose} must be "
                                     f"after t_open = {t_open}")
        last = t_reclose if t_reclose is not None else t_open
        if not t_end > last:
            raise t.err("t_end", f"events out of order: t_end = {t_end} must be after the last "
                                 f"event at {last}")
        lines_out: tuple[str, ...] = ()
        if t.has("lines_out"):
            lo = t.data["lines_out"]
            if not isinstance(lo, list) or not all(isinstance(x, str) for x in lo):
                raise t.err("lines_out", "expected an array of line names")
            for x in lo:
                if x not in lines:
                    raise t.err("lines_out", f"no line named {x!r}")
                if x == fline:
                    raise t.err("lines_out", f"the faulted line {x!r} cannot be out of service")
            lines_out = tuple(lo)
        scenarios.append(Scenario(sname, opn, Fault(fline, loc, t_fault, t_open, t_reclose),
                                  t_end, _line_x(t, lines), lines_out,
                                  str(t.data.get("description", ""))))
    _unique(src, "scenario", [s.name for s in scenarios])

    paper_gains = _gain_rows(top, "paper_gains", mnames, partial=False) if top.has("paper_gains") else None
    paper_gains_alt = None
    if top.has("paper_gains_alt"):
        if paper_gains is None:
            raise top.err("paper_gains_alt", "needs [paper_gains] (it overrides some of its rows)")
        over = _gain_rows(top, "paper_gains_alt", mnames, partial=True)
        paper_gains_alt = tuple(over.get(mn, row) for mn, row in zip(mnames, paper_gains, strict=True))
    design = _design(top, mnames) if top.has("design") else None
    exciter = _exciter(top, mnames)
    case = Case(name, omega0, tuple(buses), tuple(lines.values()), tuple(machines), infinite,
                tuple(ops), tuple(scenarios), src, sha, paper_gains, paper_gains_alt, design,
                exciter, data)
    _check_connected(case)
    return case


def _exciter(top: _Table, mnames: list[str]) -> ExciterSpec:
    """``[design.avr]`` and ``[design.pss]`` (both optional, defaults of ExciterSpec)."""
    base = ExciterSpec()
    if not top.has("design"):
        return base
    d = top.sub("design")
    kw: dict[str, Any] = {}
    if d.has("avr"):
        a = d.sub("avr")
        a.unknown({"K_A", "T_R"})
        kw["K_A"] = a.num("K_A", base.K_A, positive=True)
        kw["T_R"] = a.num("T_R", base.T_R, positive=True)
    if d.has("pss"):
        p = d.sub("pss")
        p.unknown({"T_W", "T2", "zeta", "K_S", "T1"})
        kw["T_W"] = p.num("T_W", base.T_W, positive=True)
        kw["T2"] = p.num("T2", base.T2, positive=True)
        kw["zeta"] = p.num("zeta", base.zeta, positive=True)
        for key in ("K_S", "T1"):
            if p.has(key):
                t = p.sub(key)
                t.unknown(set(mnames))
                kw[key] = tuple((mn, t.num(mn, positive=True)) for mn in mnames if t.has(mn))
    return ExciterSpec(**kw)


def _gain_rows(top: _Table, key: str, mnames: list[str], *, partial: bool):
    """[k_delta, k_omega, k_Pe] per machine: every machine, or (``partial``) a dict of some."""
    pg = top.sub(key)
    pg.unknown(set(mnames))
    rows = {}
    for mn in mnames:
        if mn not in pg.data:
            if partial:
                continue
            raise pg.err(mn, "required field is missing (a gain row for every machine)")
        row = pg.data[mn]
        if (not isinstance(row, list) or len(row) != 3
                or not all(isinstance(k, (int, float)) and not isinstance(k, bool) for k in row)):
            raise pg.err(mn, f"expected [k_delta, k_omega, k_Pe] (3 numbers), got {row!r}")
        rows[mn] = tuple(float(k) for k in row)
    return rows if partial else tuple(rows[mn] for mn in mnames)


def _design(top: _Table, mnames: list[str]) -> DesignSpec:
    d = top.sub("design")
    d.unknown({"v", "lambda", "Td0_uncertainty", "Ef_ceiling_factor", "machine", "paper_v",
               "avr", "pss"})
    v = d.num("v", positive=True)
    lam = d.num("lambda", positive=True)
    if not lam < 1:
        raise d.err("lambda", f"must be < 1 (lambda E^T E < I with E = 1), got {lam}")
    unc = d.num("Td0_uncertainty", nonneg=True)
    if not unc < 1:
        raise d.err("Td0_uncertainty", f"must be < 1 (a fraction of T'd0), got {unc}")
    ceil = d.num("Ef_ceiling_factor")
    if not ceil > 1:
        raise d.err("Ef_ceiling_factor", f"must be > 1 (E_f may reach this multiple of E_q), got {ceil}")
    mt = d.sub("machine")
    mt.unknown(set(mnames))
    rows = []
    for mn in mnames:
        if mn not in mt.data:
            raise mt.err(mn, "required table is missing ([design.machine.NAME] for every machine)")
        t = mt.sub(mn)
        t.unknown({"Q", "Pe_max", "v", "lambda", "loss_factor"})
        Q = t.data.get("Q")
        if (not isinstance(Q, list) or len(Q) != 3
                or not all(isinstance(q, (int, float)) and not isinstance(q, bool) and q > 0 for q in Q)):
            raise t.err("Q", f"expected the diagonal of Q_i as 3 positive numbers, got {Q!r}")
        lam_i = t.num("lambda", lam, positive=True)
        if not lam_i < 1:
            raise t.err("lambda", f"must be < 1, got {lam_i}")
        rho = t.num("loss_factor", 1.0)
        if not rho >= 1:
            raise t.err("loss_factor", f"must be >= 1 (|Y_ij| / |B_ij| is never below 1), got {rho}")
        rows.append(MachineDesign(mn, tuple(float(q) for q in Q), t.num("Pe_max", positive=True),
                                  t.num("v", v, positive=True), lam_i, rho))
    paper_v = d.num("paper_v", positive=True) if d.has("paper_v") else None
    return DesignSpec(unc, ceil, tuple(rows), paper_v)


def unreachable_buses(case: Case, lines) -> list[str]:
    """Buses that do not reach the infinite bus through ``lines``."""
    adj: dict[str, set[str]] = {b.id: set() for b in case.buses}
    for ln in lines:
        adj[ln.from_bus].add(ln.to_bus)
        adj[ln.to_bus].add(ln.from_bus)
    seen = {case.infinite_bus.bus}
    stack = [case.infinite_bus.bus]
    while stack:
        for nb in adj[stack.pop()]:
            if nb not in seen:
                seen.add(nb)
                stack.append(nb)
    return [b.id for b in case.buses if b.id not in seen]


def _check_connected(case: Case) -> None:
    """Every bus must reach the infinite bus through lines (no island), in the intact
    network and in every scenario once its faulted line has opened."""
    island = unreachable_buses(case, case.lines)
    if island:
        raise DataError(f"{case.source}: bus: buses {', '.join(island)} form an island without "
                        f"the infinite bus {case.infinite_bus.bus!r}")
    for sc in case.scenarios:
        out = set(sc.lines_out) | {sc.fault.line}
        island = unreachable_buses(case, [ln for ln in case.lines if ln.name not in out])
        if island:
            mach = [m.name for m in case.machines if m.bus in island]
            raise DataError(f"{case.source}: scenario ({sc.name}).fault.line: opening line "
                            f"{sc.fault.line!r} islands buses {', '.join(island)}"
                            + (f" (machines {', '.join(mach)})" if mach else "")
                            + " from the infinite bus")


def load_case(case: str | Path | None = None) -> Case:
    """Load a case by built-in name (``wang1997``, the default) or TOML path.

    Raises
    ------
    DataError
        The file is missing, is not valid TOML, or fails validation.
    """
    if case is None:
        case = "wang1997"
    if isinstance(case, str) and case in BUILTIN_CASES:
        ref = resources.files("symdfl.cases").joinpath(f"{case}.toml")
        text = ref.read_bytes()
        src = f"<built-in {case}>"
    else:
        path = Path(case)
        if not path.is_file():
            raise DataError(f"{path}: no such case file (built-in cases: {', '.join(BUILTIN_CASES)})")
        text = path.read_bytes()
        src = str(path)
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{src}: not a valid TOML file: {exc}") from None
    return _parse(data, src, hashlib.sha256(text).hexdigest())


def loads_case(text: str, source: str = "<string>") -> Case:
    """Parse a case from TOML text (tests and tools that write cases)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{source}: not a valid TOML file: {exc}") from None
    return _parse(data, source, hashlib.sha256(text.encode()).hexdigest())
