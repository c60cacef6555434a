"""Loading a case: built-in name or TOML file, parsed section by section and validated once.

A bad case raises :class:`~symdfl.errors.DataError` with one line ``FILE: FIELD: what is
wrong``.  Nothing is corrected and no physical constant has a default.
"""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import DataError
from .design_sections import parse_design, parse_exciter, parse_paper, parse_paper_gains
from .fields import Table
from .sections import (parse_buses, parse_infinite_bus, parse_lines, parse_machines,
                       parse_operating_points, parse_scenarios, parse_system)
from .types import Case

#: The cases shipped with the package (``symdfl/data/cases/NAME.toml``).
BUILTIN_CASES = ("wang1997", "ieee39", "wscc9", "kundur", "smib")

#: Top-level sections of a case file.
SECTIONS = {"system", "bus", "line", "machine", "infinite_bus", "operating_point", "scenario",
            "design", "paper_gains", "paper_gains_alt", "paper", "source"}


def parse_case(data: dict[str, Any], src: str, sha: str) -> Case:
    """A validated :class:`Case` from parsed TOML.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    src : str
        The name errors give for the file (its path, or ``<built-in NAME>``).
    sha : str
        The sha256 of the file's bytes (kept in the case; certificates name it).

    Raises
    ------
    DataError
        Any section fails validation (the message names the file and the field).
    """
    top = Table(src, "", data)
    top.unknown(SECTIONS)
    name, omega0 = parse_system(top)
    buses = parse_buses(top)
    bus_ids = {b.id for b in buses}
    lines = parse_lines(top, bus_ids)
    machines = parse_machines(top, bus_ids)
    mnames = [m.name for m in machines]
    infinite = parse_infinite_bus(top, bus_ids, machines)
    ops = parse_operating_points(top, mnames, lines)
    scenarios = parse_scenarios(top, {o.name for o in ops}, lines)
    paper_gains, paper_gains_alt = parse_paper_gains(top, mnames)
    classical = frozenset(m.name for m in machines if m.classical)
    design = parse_design(top, mnames, classical) if top.has("design") else None
    paper = parse_paper(top, mnames, {o.name for o in ops}, {s.name for s in scenarios})
    case = Case(name, omega0, buses, tuple(lines.values()), machines, infinite, ops, scenarios,
                src, sha, paper_gains, paper_gains_alt, design, parse_exciter(top, mnames),
                paper, data)
    check_connected(case)
    return case


def unreachable_buses(case: Case, lines) -> list[str]:
    """Buses that do not reach the infinite bus through ``lines``.

    Parameters
    ----------
    case : Case
        The case.
    lines : iterable of Line
        The lines in service.

    Returns
    -------
    list of str
    """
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


def check_connected(case: Case) -> None:
    """Every bus must reach the infinite bus through lines (no island), in the intact
    network and in every scenario once its faulted line has opened.

    Parameters
    ----------
    case : Case
        The case.
    """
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

    Parameters
    ----------
    case : str or Path, optional
        A built-in name (:data:`BUILTIN_CASES`) or a TOML file; default ``wang1997``.

    Returns
    -------
    Case
    """
    if case is None:
        case = "wang1997"
    if isinstance(case, str) and case in BUILTIN_CASES:
        ref = resources.files("symdfl.data.cases").joinpath(f"{case}.toml")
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
    return parse_case(data, src, hashlib.sha256(text).hexdigest())


def loads_case(text: str, source: str = "<string>") -> Case:
    """Parse a case from TOML text (tests and tools that write cases).

    Parameters
    ----------
    text : str
        The TOML text.
    source : str
        The name errors give for it.

    Returns
    -------
    Case
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{source}: not a valid TOML file: {exc}") from None
    return parse_case(data, source, hashlib.sha256(text.encode()).hexdigest())


def builtin_case_path(name: str) -> Path:
    """The file of a built-in case (``name`` in :data:`BUILTIN_CASES`).

    Parameters
    ----------
    name : str
        The built-in case's name.
    """
    if name not in BUILTIN_CASES:
        raise DataError(f"{name}: not a built-in case (built-in cases: {', '.join(BUILTIN_CASES)})")
    return Path(str(resources.files("symdfl.data.cases").joinpath(f"{name}.toml")))


def case_file(case) -> Path | None:
    """The file a case was read from: its path, the built-in case's file, or None for a case
    parsed from text.

    Parameters
    ----------
    case : Case
        The case.
    """
    src = case.source
    if src.startswith("<built-in ") and src.endswith(">") and src[10:-1] in BUILTIN_CASES:
        return builtin_case_path(src[10:-1])
    p = Path(src)
    return p if p.is_file() else None
