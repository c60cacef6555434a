"""PSS/E dynamic data (``.dyr``) and its mapping onto symdfl's flux-decay machine (issue 16).

A record is ``IBUS 'MODEL' ID p1 p2 ... /`` over one or more lines.  The generator models
are mapped, every other record (exciters, governors, stabilizers) is counted and left out
(symdfl's excitation is the controller under study):

* **GENROU** (T'do, T''do, T'qo, T''qo, H, D, Xd, Xq, X'd, X'q, X''d, Xl, S(1.0), S(1.2)) and
  **GENSAL** (T'do, T''do, T''qo, H, D, Xd, Xq, X'd, X''d, Xl, S(1.0), S(1.2)) become
  flux-decay machines on the system base: H and D times MBASE/SBASE, reactances times
  SBASE/MBASE, x_ad = x_d − x_l, T'd0 = T'do.  The subtransient and q-axis data are dropped:
  the flux-decay model sees the machine behind x'_d in both axes, so X'q/X'd (X'q = Xq for
  GENSAL) is reported per machine as its model error (1: none).
* Saturation: symdfl's (k_s − 1) = (b/a) E'_q^(n−1) through PSS/E's two points,
  b/a = S(1.0) and n = 1 + ln(S(1.2)/S(1.0)) / ln 1.2; none when S(1.0) = 0.
* **GENCLS** (H, D) becomes a classical machine (constant E′ behind x'_d, not excited):
  H and D times MBASE/SBASE, x'_d = ZX (the raw file's source reactance) times SBASE/MBASE.
* A generator whose only records are of other models (GENTPJ, REGCA1, ...) is an error that
  lists them; with ``--unknown-models classical`` it becomes a classical machine with x'_d = ZX,
  D = 0 and the typical H of a unit of its rating (assumed, and said so).
* k_c = 1 and E_f in [−4, 8] p.u. are symdfl's assumptions (the exciter records are not
  mapped); the case file says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import DataError

#: Parameter names of the generator models that are read.
GENERATOR_MODELS = {
    "GENROU": ("Td0_p", "Td0_pp", "Tq0_p", "Tq0_pp", "H", "D", "Xd", "Xq", "Xd_p", "Xq_p",
               "Xd_pp", "Xl", "S10", "S12"),
    "GENSAL": ("Td0_p", "Td0_pp", "Tq0_pp", "H", "D", "Xd", "Xq", "Xd_p", "Xd_pp", "Xl",
               "S10", "S12"),
    "GENCLS": ("H", "D"),
}
#: The excitation assumptions (not in the dyr mapping).
ASSUMED_EXCITATION = {"kc": 1.0, "Ef_min": -4.0, "Ef_max": 8.0}


@dataclass(frozen=True)
class DyrRecord:
    """One record: the bus, the model name, the machine ID, the parameters, its first line."""

    bus: str
    model: str
    id: str
    params: tuple
    line: int


def _split(text: str) -> list[tuple[int, list[str]]]:
    """Records as (first line, fields), split at ``/`` outside quotes."""
    out, cur, start, quote, field = [], [], None, None, []
    for lineno, ln in enumerate(text.splitlines(), 1):
        if ln.lstrip().startswith("//") or ln.lstrip().startswith("@!"):
            continue
        for ch in ln + "\n":
            if quote:
                if ch == quote:
                    quote = None
                else:
                    field.append(ch)
                continue
            if ch in "'\"":
                quote = ch
                field.append("\0")
                start = start or lineno
            elif ch == "/":
                if field:
                    cur.append("".join(field))
                    field = []
                if cur:
                    out.append((start, [f.replace("\0", "").strip() for f in cur]))
                cur, start = [], None
            elif ch.isspace() or ch == ",":
                if field:
                    cur.append("".join(field))
                    field = []
            else:
                field.append(ch)
                start = start or lineno
    if cur or field:
        raise DataError(f"record from line {start}: not ended by '/'")
    return out


def read_dyr(path: str | Path) -> tuple[dict, dict, dict]:
    """The generator records of a ``.dyr`` file, by (bus, ID), how many records of each
    other model it holds (records whose first field is not a bus number, extensions of other
    tools, are counted there too), and the other models' names by (bus, ID).

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    (dict of (str, str) -> DyrRecord, dict of str -> int, dict of (str, str) -> tuple of str)

    Raises
    ------
    DataError
        Missing file, a record without '/', a bad number, a generator listed twice, or a
        generator model with too few parameters (the message names the line).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such PSS/E dyr file")
    try:
        recs = _split(p.read_text(errors="replace"))
    except DataError as exc:
        raise DataError(f"{p}: {exc}") from None
    gens, others, units = {}, {}, {}
    for lineno, f in recs:
        if len(f) < 2:
            raise DataError(f"{p}, line {lineno}: a record needs at least a bus and a model")
        bus, model = f[0], f[1].upper()
        try:
            bus = str(int(float(bus)))
        except (ValueError, OverflowError):      # not a PSS/E record (a tool's extension)
            key = f"{f[0]} {model} (not a bus record)"
            others[key] = others.get(key, 0) + 1
            continue
        gid = f[2].strip() if len(f) > 2 else "1"
        if model not in GENERATOR_MODELS:
            others[model] = others.get(model, 0) + 1
            units[(bus, gid)] = units.get((bus, gid), ()) + (model,)
            continue
        names = GENERATOR_MODELS[model]
        try:
            vals = tuple(float(v) for v in f[3:3 + len(names)])
        except ValueError as exc:
            raise DataError(f"{p}, line {lineno}: {model} at bus {bus}: {exc}") from None
        if len(f) - 3 != len(names) or not all(math.isfinite(v) for v in vals):
            raise DataError(f"{p}, line {lineno}: {model} at bus {bus} needs {len(names)} finite "
                            f"parameters ({', '.join(names)}), got {len(f) - 3}")
        if (bus, gid) in gens:
            raise DataError(f"{p}, line {lineno}: generator {gid!r} at bus {bus} has two "
                            f"generator records")
        gens[(bus, gid)] = DyrRecord(bus, model, gid, vals, lineno)
    return gens, others, units


def classical_machine(rec: DyrRecord, mbase: float, sbase: float, zx: float, source: str) -> dict:
    """A GENCLS record's classical machine on the system base (module docstring).

    Parameters
    ----------
    rec : DyrRecord
        The GENCLS record.
    mbase, sbase : float
        The machine's and the system's MVA base.
    zx : float
        The raw file's source reactance ZX of this generator (p.u. on MBASE).
    source : str
        The file, for messages.

    Returns
    -------
    dict
        Fields H, D, xd_p.
    """
    v = dict(zip(GENERATOR_MODELS["GENCLS"], rec.params))
    where = f"{source}, line {rec.line}: GENCLS of generator {rec.id!r} at bus {rec.bus}"
    if not v["H"] > 0 or not v["D"] >= 0:
        raise DataError(f"{where}: needs H > 0 and D >= 0, got H = {v['H']}, D = {v['D']}")
    if not zx > 0:
        raise DataError(f"{where}: a classical machine's x'_d is the raw file's source "
                        f"reactance ZX, which is {zx} for this generator (needs > 0)")
    k = sbase / mbase
    return {"H": v["H"] / k, "D": v["D"] / k, "xd_p": zx * k}


def flux_decay_machine(rec: DyrRecord, mbase: float, sbase: float, source: str) -> tuple[dict, float]:
    """A machine's flux-decay data on the system base from its generator record (module
    docstring), and its X'q/X'd.

    Parameters
    ----------
    rec : DyrRecord
        The GENROU or GENSAL record.
    mbase, sbase : float
        The machine's and the system's MVA base.
    source : str
        The file, for messages.

    Returns
    -------
    (dict, float)
        Fields H, D, xd, xd_p, Td0_p, xad, saturation (or None), and X'q/X'd.
    """
    v = dict(zip(GENERATOR_MODELS[rec.model], rec.params))
    where = f"{source}, line {rec.line}: {rec.model} of generator {rec.id!r} at bus {rec.bus}"
    if rec.model == "GENCLS":
        raise DataError(f"{where}: a classical machine (GENCLS) has no flux-decay data "
                        f"(classical_machine maps it)")
    for key in ("Td0_p", "H", "Xd", "Xd_p"):
        if not v[key] > 0:
            raise DataError(f"{where}: {key} must be > 0, got {v[key]}")
    if not (0 <= v["Xl"] < v["Xd_p"] < v["Xd"]):
        raise DataError(f"{where}: needs 0 <= Xl < X'd < Xd, got Xl = {v['Xl']}, X'd = "
                        f"{v['Xd_p']}, Xd = {v['Xd']}")
    k = sbase / mbase
    sat = None
    if v["S10"] > 0:
        if not v["S12"] > v["S10"]:
            raise DataError(f"{where}: saturation needs S(1.2) > S(1.0) > 0, got "
                            f"{v['S10']} and {v['S12']}")
        sat = {"a": 1.0, "b": v["S10"], "n": 1 + math.log(v["S12"] / v["S10"]) / math.log(1.2)}
    out = {"H": v["H"] / k, "D": v["D"] / k, "xd": v["Xd"] * k, "xd_p": v["Xd_p"] * k,
           "Td0_p": v["Td0_p"], "xad": (v["Xd"] - v["Xl"]) * k, "saturation": sat}
    xq_p = v.get("Xq_p", v["Xq"])                 # GENSAL: no q-axis transient, X'q = Xq
    return out, xq_p / v["Xd_p"]
