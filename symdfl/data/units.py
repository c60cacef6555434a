"""Generator units to symdfl machines: each unit's dynamic data, and several units on one bus
aggregated into one machine (issue 16).

A unit's data comes from its dyr record (:mod:`.dyr`: GENROU/GENSAL → flux-decay, GENCLS →
classical) or, for a unit whose records are all of other models, from ``unknown_models``:
``"error"`` (the default: the message lists the models) or ``"classical"`` (x'_d = ZX, D = 0,
the typical H of :data:`TYPICAL_MACHINE` on its rating, marked as assumed).

Units on one bus are in parallel behind the same terminal voltage, so they become one machine
on the system base: H and D add up, x_d, x'_d and x_ad combine in parallel (1/x = Σ 1/x_k),
and T'd0 is the MBASE-weighted mean; that is exact for identical units (same per-unit data on
their own bases) and an approximation otherwise, which the note says with the spread. Units of
different kinds (a classical and a flux-decay one) on one bus are refused. The saturation of
the largest unit is kept (noted when the units differ).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError
from .dyr import ASSUMED_EXCITATION, classical_machine, flux_decay_machine

#: Typical data of a steam-turbine unit on its own rating: the midpoints of the ranges in
#: P. Kundur, Power System Stability and Control (1994), Table 3.2 (H: 2.5-6 s) and Table 4.3
#: (x_d 1.0-2.3, x'_d 0.15-0.4, T'd0 3.0-10.0 s, x_l 0.1-0.2).  D, k_c and the E_f limits are
#: symdfl's assumptions, not from the table.
TYPICAL_MACHINE = {"H": 4.25, "D": 0.0, "xd": 1.65, "xd_p": 0.275, "Td0_p": 6.5, "xl": 0.15,
                   "kc": 1.0, "Ef_min": -4.0, "Ef_max": 8.0}
#: What ``unknown_models`` may be.
UNKNOWN_MODELS = ("error", "classical")


def machine_block(name: str, bus: str, d: dict, note: str) -> str:
    """The ``[[machine]]`` TOML block of one machine (``d["model"] == "classical"``: H, D, x'_d).

    Parameters
    ----------
    name, bus : str
        The machine and its bus.
    d : dict
        Its fields.
    note : str
        A comment line (where the data came from).
    """
    rows = ["[[machine]]", f'name = "{name}"', f'bus = "{bus}"']
    if d.get("model") == "classical":
        rows += ['model = "classical"'] + [f"{k} = {float(d[k])!r}" for k in ("H", "D", "xd_p")]
        return "\n".join(rows + [f"# {note}"])
    rows += [f"{k} = {float(d[k])!r}" for k in ("H", "D", "xd", "xd_p", "Td0_p", "kc", "xad",
                                                 "Ef_min", "Ef_max")]
    if d.get("saturation"):
        s = d["saturation"]
        rows.append(f"saturation = {{ a = {s['a']!r}, b = {s['b']!r}, n = {s['n']!r} }}")
    return "\n".join(rows + [f"# {note}"])


def unit_data(rec, key, mbase: float, sbase: float, zx: float, source: str, models: tuple,
              unknown_models: str) -> tuple[dict, str, float]:
    """(fields, note, X'q/X'd) of one generator unit from its dyr record (module docstring).

    Parameters
    ----------
    rec : DyrRecord or None
        Its generator record (None: it has none).
    key : (str, str)
        Its (bus, ID).
    mbase, sbase : float
        Its MVA base and the system's.
    zx : float
        Its source reactance ZX (p.u. on MBASE; 0 when the source has none).
    source : str
        The dyr file.
    models : tuple of str
        The other models recorded for this unit (exciters, governors, unknown generators).
    unknown_models : {"error", "classical"}
        What a unit without a generator record becomes.
    """
    bus, gid = key
    name = Path(source).name
    if rec is None:
        if not models or unknown_models != "classical":
            listed = f"; its records: {', '.join(models)}" if models else ""
            hint = (" (generator models symdfl does not read: --unknown-models classical "
                    "imports such units as classical machines)" if models else "")
            raise DataError(f"{source}: no generator record (GENROU, GENSAL, GENCLS) for "
                            f"generator {gid!r} at bus {bus}{listed}{hint}")
        d = classical_machine_assumed(zx, mbase, sbase, f"{source}: generator {gid!r} at bus {bus}")
        return d, (f"assumed: classical (its records {', '.join(models)} are not read), "
                   f"typical H on {mbase:g} MVA, x'_d = ZX, D = 0"), 1.0
    if rec.model == "GENCLS":
        d = dict(classical_machine(rec, mbase, sbase, zx, source), model="classical")
        return d, f"GENCLS of {name} line {rec.line} on {mbase:g} MVA, x'_d = ZX", 1.0
    d, ratio = flux_decay_machine(rec, mbase, sbase, source)
    d.update(ASSUMED_EXCITATION)
    return d, (f"{rec.model} of {name} line {rec.line} on {mbase:g} MVA; X'q/X'd = "
               f"{ratio:.3g}; kc and the E_f limits assumed"), ratio


def classical_machine_assumed(zx: float, mbase: float, sbase: float, where: str) -> dict:
    """A classical machine with x'_d = ZX, D = 0 and the typical H (:data:`TYPICAL_MACHINE`).

    Parameters
    ----------
    zx : float
        The source reactance (p.u. on MBASE).
    mbase, sbase : float
        The unit's and the system's MVA base.
    where : str
        The unit, for messages.
    """
    if not zx > 0:
        raise DataError(f"{where}: a classical machine's x'_d is the raw file's source "
                        f"reactance ZX, which is {zx} (needs > 0; a MATPOWER file has none)")
    k = sbase / mbase
    return {"model": "classical", "H": TYPICAL_MACHINE["H"] / k, "D": 0.0, "xd_p": zx * k}


def aggregate(units: list[tuple[dict, str, float, float]], bus: str, source: str):
    """(fields, note, X'q/X'd) of one machine for the units (fields, note, ratio, MBASE) on one
    bus (module docstring).

    Parameters
    ----------
    units : list of (dict, str, float, float)
        Each unit's fields, note, X'q/X'd and MBASE.
    bus : str
        The bus.
    source : str
        The file, for messages.
    """
    if len(units) == 1:
        return units[0][:3]
    kinds = {u[0].get("model", "flux_decay") for u in units}
    if len(kinds) > 1:
        raise DataError(f"{source}: bus {bus} has classical and flux-decay units in service: "
                        f"symdfl has one machine per bus and cannot aggregate them")
    ds = [u[0] for u in units]
    w = [u[3] for u in units]
    par = {k: 1 / sum(1 / d[k] for d in ds) for k in ("xd", "xd_p", "xad") if k in ds[0]}
    out = dict(ds[0], H=sum(d["H"] for d in ds), D=sum(d["D"] for d in ds), **par)
    note = f"{len(units)} units aggregated (H, D summed, reactances in parallel"
    if "Td0_p" in ds[0]:
        T = [d["Td0_p"] for d in ds]
        out["Td0_p"] = sum(t * wk for t, wk in zip(T, w)) / sum(w)
        note += f", T'd0 MBASE-weighted: {min(T):g}-{max(T):g} s"
        big = ds[max(range(len(ds)), key=lambda k: w[k])]
        out["saturation"] = big.get("saturation")
        if any(d.get("saturation") != big.get("saturation") for d in ds):
            note += ", saturation of the largest unit"
    exact = all(abs(d["H"] / wk - ds[0]["H"] / w[0]) <= 1e-9 * ds[0]["H"] / w[0] and
                abs(d["xd_p"] * wk - ds[0]["xd_p"] * w[0]) <= 1e-9 * ds[0]["xd_p"] * w[0] and
                d.get("Td0_p") == ds[0].get("Td0_p") for d, wk in zip(ds, w))
    note += "; exact: identical units)" if exact else "; approximate: the units differ)"
    ratio = max((u[2] for u in units), key=lambda r: abs(r - 1))
    return out, "; ".join(u[1] for u in units) + "; " + note, ratio
