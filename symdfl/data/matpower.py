"""MATPOWER case files (``.m``) into symdfl case files (issue 16, first part).

The file is read by matpowercaseframes (MIT; the ``import`` extra).  The mapping, per
MATPOWER's field (docs/case-format.md, "Importing MATPOWER files"):

* buses keep their numbers as ids (``"39"``); ``PD``, ``QD`` become loads and ``GS``, ``BS``
  shunts, all divided by ``baseMVA``; isolated buses (type 4) are dropped and counted;
* branches in service become lines ``L<f>-<t>`` (``b``, ``c``, ... for parallel circuits) with
  ``r``, ``x``, ``b``, ``tap`` (``TAP``, 0 meaning 1) and ``shift_deg`` (``SHIFT``); branches out
  of service are dropped and counted;
* generators in service become machines on their buses (several on one bus are aggregated:
  powers and ratings add); the infinite bus is the slack bus (type 3, or ``infinite_bus``),
  whose generators it replaces, at the slack generator's voltage and the bus's stored angle;
* the operating point is the file's dispatch: P_m = PG / baseMVA, V_t = VG;
* a MATPOWER file has no dynamic data: with ``typical_machines`` every machine gets the
  typical values of :data:`TYPICAL_MACHINE` on its own rating (``MBASE``, but at least ``PMAX``
  at a 0.85 power factor), converted to the system base, and the case file says they are
  assumed;
* scenarios (``scenarios="lines"``): a three-phase fault 1 % in from each end of every line
  (at the bus itself for a transformer), cleared after 0.1 s by opening it, 10 s simulated;
  a line whose opening would island buses is left out.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from .units import TYPICAL_MACHINE, UNKNOWN_MODELS, aggregate, machine_block, unit_data

@dataclass(frozen=True)
class MatpowerCase:
    """The tables of a MATPOWER case, as float arrays in MATPOWER's column order (a PSS/E file
    is read into the same tables, :mod:`.psse`): ``gen_ids`` the (bus, ID) of each generator
    row when the source names them, ``notes`` what its reader converted, ``frequency`` the
    system frequency (Hz) when the source gives it, ``gen_zx`` each generator's source
    reactance (p.u. on its MBASE; PSS/E only: a classical machine's x'_d)."""

    name: str
    base_mva: float
    bus: np.ndarray
    gen: np.ndarray
    branch: np.ndarray
    source: str
    gen_ids: tuple = ()
    notes: dict = field(default_factory=dict)
    frequency: float | None = None
    gen_zx: tuple = ()


def read_matpower(path: str | Path) -> MatpowerCase:
    """Read a MATPOWER ``.m`` file.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    MatpowerCase

    Raises
    ------
    DataError
        The file is missing or is not a MATPOWER case (the message says which table).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such MATPOWER file")
    try:
        from matpowercaseframes import CaseFrames   # optional: the 'import' extra
    except ImportError:
        raise DataError("import: reading MATPOWER files needs matpowercaseframes "
                        "(pip install 'symdfl[import]')") from None
    try:
        with warnings.catch_warnings():        # its pandas deprecation notices are not ours
            warnings.simplefilter("ignore")
            cf = CaseFrames(str(p))
        tables = {k: np.asarray(getattr(cf, k).to_numpy(), dtype=float) for k in ("bus", "gen", "branch")}
        base = float(cf.baseMVA)
    except Exception as exc:                   # noqa: BLE001 - any parse failure is bad input
        raise DataError(f"{p}: not a readable MATPOWER case ({type(exc).__name__}: "
                        f"{str(exc)[:200]})") from None
    for k, cols in (("bus", 13), ("gen", 10), ("branch", 11)):
        a = tables[k]
        if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] < cols:
            raise DataError(f"{p}: mpc.{k}: expected at least {cols} columns and one row, got "
                            f"shape {a.shape}")
        if not np.all(np.isfinite(a[:, :cols])):
            raise DataError(f"{p}: mpc.{k}: a value is not a finite number")
    if not base > 0:
        raise DataError(f"{p}: mpc.baseMVA: must be > 0, got {base}")
    return MatpowerCase(p.stem, base, tables["bus"], tables["gen"], tables["branch"], str(p))


def bus_id(x: float) -> str:
    """A MATPOWER bus number as symdfl's bus id (``39.0`` -> ``"39"``).

    Parameters
    ----------
    x : float
        The number.
    """
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def _dynamic_data(mp: MatpowerCase, rows: list, bus: str, dynamics, unknown_models: str):
    """(machine fields, note, X'q/X'd) of the generators on ``bus`` from their dyr records,
    aggregated into one machine (:mod:`.units`)."""
    recs, source = dynamics[0], dynamics[1]
    models = dynamics[2] if len(dynamics) > 2 else {}
    units = []
    for k, g in rows:
        key = mp.gen_ids[k] if k < len(mp.gen_ids) else (bus, "1")
        mbase = float(g[6]) if g[6] > 0 else mp.base_mva
        zx = float(mp.gen_zx[k]) if k < len(mp.gen_zx) else 0.0
        d, note, ratio = unit_data(recs.get(key), key, mbase, mp.base_mva, zx, source,
                                   models.get(key, ()), unknown_models)
        units.append((d, note, ratio, mbase))
    return aggregate(units, bus, source)


def _machines(mp: MatpowerCase, buses: set[str], inf_bus: str, dynamics=None,
              unknown_models: str = "error"):
    """(machine TOML blocks, Pm, Vt, names, counts) of the in-service generators, aggregated
    per bus; ``dynamics`` = (records by (bus, ID), file[, other models by (bus, ID)]) maps
    each from its dyr record."""
    by_bus: dict[str, list] = {}
    dropped = 0
    for k, g in enumerate(mp.gen):
        bus = bus_id(g[0])
        if g[7] <= 0 or bus not in buses:
            dropped += 1
            continue
        by_bus.setdefault(bus, []).append((k, g))
    blocks, Pm, Vt, names, ratios = [], {}, {}, [], {}
    for bus, rows in by_bus.items():
        if bus == inf_bus:
            continue
        name = f"G{bus}"
        gs = [g for _, g in rows]
        if dynamics is not None:
            d, note, ratios[name] = _dynamic_data(mp, rows, bus, dynamics, unknown_models)
        else:
            # the unit's rating: MBASE, but at least PMAX at a 0.85 power factor (files often
            # leave MBASE at the system base for units far larger)
            mbase = float(sum(max(g[6] if g[6] > 0 else mp.base_mva, g[8] / 0.85) for g in gs))
            k = float(mp.base_mva / mbase)             # machine base -> system base (impedance)
            t = TYPICAL_MACHINE
            d = {"H": t["H"] / k, "D": t["D"], "xd": t["xd"] * k, "xd_p": t["xd_p"] * k,
                 "Td0_p": t["Td0_p"], "kc": t["kc"], "xad": (t["xd"] - t["xl"]) * k,
                 "Ef_min": t["Ef_min"], "Ef_max": t["Ef_max"]}
            note = f"assumed: typical values (symdfl.data.matpower.TYPICAL_MACHINE) on {mbase:g} MVA"
        blocks.append(machine_block(name, bus, d, note))
        Pm[name] = float(sum(g[1] for g in gs) / mp.base_mva)
        Vt[name] = float(gs[0][5])
        names.append(name)
    info = {"generators_dropped": dropped,
            "generators_aggregated": sum(len(v) - 1 for v in by_bus.values())}
    if dynamics is not None:
        info["Xq_p_over_Xd_p"] = ratios
        info["classical"] = sorted(nm for nm, b in zip(names, blocks) if 'model = "classical"' in b)
        used = {mp.gen_ids[k] for rows in by_bus.values() for k, _ in rows if k < len(mp.gen_ids)}
        info["dyr_generators_unused"] = sorted(f"{b}/{i}" for b, i in dynamics[0] if (b, i) not in used)
    return blocks, Pm, Vt, names, info


def _lines(mp: MatpowerCase, buses: set[str]):
    """(line TOML blocks, [(name, from, to, is_transformer)], dropped count)."""
    blocks, lines, seen, dropped = [], [], {}, 0
    for br in mp.branch:
        f, t = bus_id(br[0]), bus_id(br[1])
        if br[10] <= 0 or f not in buses or t not in buses:
            dropped += 1
            continue
        base = f"L{f}-{t}"
        k = seen.get(base, 0)
        seen[base] = k + 1
        name = base if k == 0 else f"{base}{'bcdefghijklmnopqrstuvwxyz'[k - 1]}"
        tap = float(br[8]) if br[8] != 0 else 1.0
        shift = float(br[9])
        rows = ["[[line]]", f'name = "{name}"', f'from = "{f}"', f'to = "{t}"',
                f"x = {float(br[3])!r}"]
        rows += [f"r = {float(br[2])!r}"] if br[2] else []
        rows += [f"b = {float(br[4])!r}"] if br[4] else []
        rows += [f"tap = {tap!r}"] if tap != 1.0 else []
        rows += [f"shift_deg = {shift!r}"] if shift else []
        blocks.append("\n".join(rows))
        lines.append((name, f, t, tap != 1.0 or shift != 0.0))
    return blocks, lines, dropped


def _islands(bus_ids: list[str], lines, root: str, skip: str | None) -> bool:
    adj: dict[str, set[str]] = {b: set() for b in bus_ids}
    for name, f, t, _ in lines:
        if name != skip:
            adj[f].add(t)
            adj[t].add(f)
    seen, stack = {root}, [root]
    while stack:
        for nb in adj[stack.pop()]:
            if nb not in seen:
                seen.add(nb)
                stack.append(nb)
    return len(seen) < len(bus_ids)


def _scenarios(lines, bus_ids: list[str], root: str) -> tuple[list[str], int]:
    blocks, islanding = [], 0
    for name, f, t, transformer in lines:
        if _islands(bus_ids, lines, root, name):
            islanding += 1
            continue
        for end, loc in ((f, 0.0 if transformer else 0.01), (t, 1.0 if transformer else 0.99)):
            blocks.append("\n".join([
                "[[scenario]]", f'name = "{name}@{end}"', 'operating_point = "base"',
                f'description = "three-phase fault {"at" if transformer else "1 % from"} bus {end} '
                f'on {name}, cleared by opening it after 0.1 s"',
                f'fault = {{ line = "{name}", location = {loc!r}, t_fault = 0.1, t_open = 0.2 }}',
                "t_end = 10.0"]))
    return blocks, islanding


def matpower_to_toml(mp: MatpowerCase, *, infinite_bus: str | None = None,
                     typical_machines: bool = False, scenarios: str = "lines",
                     dynamics=None, unknown_models: str = "error") -> tuple[str, dict]:
    """A symdfl case file (TOML text) from a MATPOWER case (module docstring).

    Parameters
    ----------
    mp : MatpowerCase
        The MATPOWER tables.
    infinite_bus : str, optional
        The bus that becomes the infinite bus (default the slack bus).
    typical_machines : bool
        Give every machine the typical data of :data:`TYPICAL_MACHINE` (required: MATPOWER
        files have no dynamic data).
    scenarios : {"lines", "none"}
        Generate a fault at each end of every line whose opening does not island the grid.
    dynamics : (dict, str), optional
        The generator records of a dyr file by (bus, ID) and the file's name
        (:func:`symdfl.data.dyr.read_dyr`), and optionally the other models recorded by
        (bus, ID): each machine's data comes from its records (:mod:`.units`).
    unknown_models : {"error", "classical"}
        What a generator whose records are all of models symdfl does not read becomes.

    Returns
    -------
    (str, dict)
        The TOML text and what the import did: ``buses``, ``lines``, ``machines`` and what was
        dropped (``buses_dropped`` isolated, ``lines_dropped`` and ``generators_dropped`` out of
        service), ``generators_aggregated``, ``infinite_bus``, ``lines_islanding`` (lines whose
        opening would island buses: no scenario).
    """
    if not typical_machines and dynamics is None:
        raise DataError(f"{mp.source}: no dynamic data: import it with a dyr file or with "
                        f"typical machines")
    if scenarios not in ("lines", "none"):
        raise DataError(f"scenarios: 'lines' or 'none', got {scenarios!r}")
    if unknown_models not in UNKNOWN_MODELS:
        raise DataError(f"unknown_models: one of {', '.join(UNKNOWN_MODELS)}, got {unknown_models!r}")
    live = [b for b in mp.bus if b[1] != 4]
    bus_ids = [bus_id(b[0]) for b in live]
    buses = set(bus_ids)
    slack = [bus_id(b[0]) for b in live if b[1] == 3]
    inf = infinite_bus or (slack[0] if slack else None)
    if inf is None or inf not in buses:
        raise DataError(f"{mp.source}: infinite bus: {inf!r} is not a bus in service "
                        f"(slack buses: {', '.join(slack) or 'none'})")
    row = {bus_id(b[0]): b for b in live}
    inf_gens = [g for g in mp.gen if bus_id(g[0]) == inf and g[7] > 0]
    V_inf = float(inf_gens[0][5]) if inf_gens else float(row[inf][7])
    machines, Pm, Vt, names, info = _machines(mp, buses, inf, dynamics, unknown_models)
    line_blocks, lines, dropped_lines = _lines(mp, buses)
    fmt = "MATPOWER format" if mp.frequency is None else "PSS/E raw"
    origin = ("assumed (typical values)" if dynamics is None else
              f"from {Path(dynamics[1]).name}, excitation assumed")
    omega0 = 314.159 if mp.frequency is None else 2 * math.pi * mp.frequency
    out = [f"# Imported by symdfl from {Path(mp.source).name} ({fmt}); machine data {origin}, "
           f"see docs/case-format.md.",
           "[system]", f"name = {json.dumps(mp.name)}", f"omega0 = {omega0!r}",
           f"source = {json.dumps(Path(mp.source).name)}", ""]
    for b in live:
        rows = ["[[bus]]", f'id = "{bus_id(b[0])}"']
        for key, v in (("load_p", b[2]), ("load_q", b[3]), ("gs", b[4]), ("bs", b[5])):
            if v:
                rows.append(f"{key} = {float(v) / mp.base_mva!r}")
        out.append("\n".join(rows))
    out += line_blocks + machines
    out.append("\n".join(["[infinite_bus]", f'bus = "{inf}"', f"V = {V_inf!r}",
                           f"angle_deg = {float(row[inf][8])!r}"]))
    out.append("\n".join(["[[operating_point]]", 'name = "base"',
                           "Pm = { " + ", ".join(f"{m} = {Pm[m]!r}" for m in names) + " }",
                           "Vt = { " + ", ".join(f"{m} = {Vt[m]!r}" for m in names) + " }"]))
    islanding = 0
    if scenarios == "lines":
        sc, islanding = _scenarios(lines, bus_ids, inf)
        out += sc
    info.update({"buses": len(live), "buses_dropped": len(mp.bus) - len(live),
                 "lines": len(lines), "lines_dropped": dropped_lines, "machines": len(names),
                 "infinite_bus": inf, "lines_islanding": islanding})
    return "\n\n".join(out) + "\n", info
