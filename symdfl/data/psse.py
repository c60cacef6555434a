"""PSS/E ``.raw`` power-flow files (v32-v35) into MATPOWER-ordered tables (issue 16).

symdfl's own small reader (no maintained MIT/BSD parser read these files correctly when this
was written; ANDES, which has one, is GPL-3).  What is read, per record (PSS/E Program
Operation Manual, "Power Flow Raw Data File Contents"; fields by name):

* the case identification: SBASE, REV (the version; 33 when missing), BASFRQ;
* buses: I, BASKV, IDE (4 = isolated, dropped), VM, VA;
* loads in service: PL + j QL (constant power), IP + j IQ (constant current, taken as constant
  power at the stored voltage, counted), YP + j YQ (constant admittance, to the bus shunt);
* fixed shunts in service and the initial susceptance BINIT of switched shunts in service:
  GL + j BL to the bus shunt (MW, Mvar at 1 p.u.);
* generators: I, ID, PG, QG, QT, QB, VS, MBASE, STAT, PT, PB (v35's NREG is skipped); a
  generator whose QG sits on QT or QB held its bus at the stored VM, not at VS (symdfl's power
  flow has no Q limits), so that is its voltage set-point (counted);
* non-transformer branches: R, X, B, the line-end shunts GI, BI, GJ, BJ (to the buses), ST;
* two-winding transformers (four lines): CW (1 off-nominal p.u., 2 kV, 3 p.u. of NOMV), CZ
  (1 system base, 2 winding base SBASE1-2, 3 load loss in W and |Z|), CM = 1 magnetizing
  admittance (to winding 1's bus), STAT, WINDV1, NOMV1, ANG1, WINDV2, NOMV2.  PSS/E's t1 : 1 —
  Z — 1 : t2 is MATPOWER's tap t1/t2 at the from end with Z t2²;
* three-winding transformers (five lines): the star equivalent, Z1 = (Z12 + Z31 − Z23)/2 and
  so on, to a new star bus numbered after the file's largest, at VMSTAR, ANSTAR.

Every other section is skipped (areas, DC lines, FACTS, ...); a section that holds records
the model cannot represent (DC lines, FACTS devices, VSC) is an error that names it.  Lines
beginning with ``@!`` are comments; v35's system-wide data block is skipped.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import DataError
from .matpower import MatpowerCase

#: Section order after the bus data, by version (each section ends with a record "0").
_SECTIONS_32 = ("load", "fixed_shunt", "generator", "branch", "transformer", "area",
                "two_terminal_dc", "vsc_dc", "impedance_correction", "multi_terminal_dc",
                "multi_section", "zone", "interarea", "owner", "facts", "switched_shunt", "gne",
                "induction_machine")
_SECTIONS_34 = ("load", "fixed_shunt", "generator", "branch", "switching_device", "transformer",
                "area", "two_terminal_dc", "vsc_dc", "impedance_correction", "multi_terminal_dc",
                "multi_section", "zone", "interarea", "owner", "facts", "switched_shunt", "gne",
                "induction_machine", "substation")
#: Sections whose records the model cannot hold.
_REFUSED = {"two_terminal_dc": "two-terminal DC lines", "vsc_dc": "VSC DC lines",
            "multi_terminal_dc": "multi-terminal DC lines", "facts": "FACTS devices",
            "induction_machine": "induction machines", "gne": "GNE devices"}


def tokens(line: str) -> list:
    """The fields of one record: split at commas (or blanks when there is no comma) outside
    quotes; quoted strings unquoted; everything after an unquoted ``/`` dropped; an empty field
    is None.

    Parameters
    ----------
    line : str
        One line of the file.
    """
    out, cur, quote, seen_comma = [], [], None, False
    for ch in line:
        if quote:
            if ch == quote:
                quote = None
            else:
                cur.append(ch)
        elif ch in "'\"":
            quote = ch
            cur.append("\0")                      # marks a quoted field (kept if empty)
        elif ch == "/":
            break
        elif ch == ",":
            seen_comma = True
            out.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur))
    if not seen_comma:
        out = [f for f in "".join(out).split()] or [""]
    fields = []
    for f in out:
        quoted = "\0" in f
        f = f.replace("\0", "")
        fields.append(f.strip() if quoted else (f.strip() or None))
    while fields and fields[-1] is None:
        fields.pop()
    return fields


class _Reader:
    """Numbered lines of the file, with the errors that name them."""

    def __init__(self, path: Path):
        try:
            text = path.read_text(errors="replace")
        except OSError as exc:
            raise DataError(f"{path}: cannot be read ({exc.strerror})") from None
        self.path = path
        self.lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
                      if not ln.lstrip().startswith("@!")]
        self.pos = 0

    def next(self, what: str) -> tuple[int, str]:
        if self.pos >= len(self.lines):
            raise DataError(f"{self.path}: the file ends inside the {what} data")
        self.pos += 1
        return self.lines[self.pos - 1]

    def err(self, lineno: int, msg: str) -> DataError:
        return DataError(f"{self.path}, line {lineno}: {msg}")

    def section(self, what: str) -> list[tuple[int, list]]:
        """Records up to the one that is a lone 0 (or a ``Q``: the end of the file)."""
        out = []
        while self.pos < len(self.lines):
            lineno, ln = self.next(what)
            f = tokens(ln)
            if not f or f == [None] or f[0] in ("0", "Q", "q"):
                if f and f[0] in ("Q", "q"):
                    self.pos = len(self.lines)
                return out
            out.append((lineno, f))
        return out


def _num(r: _Reader, lineno: int, f: list, k: int, name: str, default: float | None = None) -> float:
    v = f[k] if k < len(f) else None
    if v is None or v == "":
        if default is None:
            raise r.err(lineno, f"field {name} (number {k + 1}) is missing")
        return float(default)
    try:
        x = float(v)
    except ValueError:
        raise r.err(lineno, f"field {name} (number {k + 1}): {v!r} is not a number") from None
    if not math.isfinite(x):
        raise r.err(lineno, f"field {name} (number {k + 1}): {v!r} is not a finite number")
    return x


def _header(r: _Reader) -> tuple[float, int, float, str]:
    lineno, ln = r.next("case identification")
    f = tokens(ln)
    sbase = _num(r, lineno, f, 1, "SBASE", 100.0)
    rev = int(_num(r, lineno, f, 2, "REV", 33.0))
    freq = _num(r, lineno, f, 5, "BASFRQ", 60.0)
    if rev not in (32, 33, 34, 35):
        raise r.err(lineno, f"REV: PSS/E version {rev} is not read (32 to 35 are)")
    if not sbase > 0 or not freq > 0:
        raise r.err(lineno, f"SBASE and BASFRQ must be > 0, got {sbase} and {freq}")
    title = r.next("title")[1].strip()
    r.next("title")
    if rev >= 35:                                 # system-wide data, ended by a 0 record
        save = r.pos
        lineno, ln = r.next("bus")
        r.pos = save
        if not ln.strip()[:1].isdigit() and not ln.strip().startswith("-"):
            r.section("system-wide")
    return sbase, rev, freq, title


def _transformer(r: _Reader, head: tuple[int, list], rev: int, sbase: float, basekv: dict,
                 out: dict) -> None:
    lineno, f = head
    I, J, K = (abs(int(_num(r, lineno, f, k, n))) for k, n in ((0, "I"), (1, "J"), (2, "K")))
    cw, cz, cm = (int(_num(r, lineno, f, k, n, 1)) for k, n in ((4, "CW"), (5, "CZ"), (6, "CM")))
    mag1, mag2 = _num(r, lineno, f, 7, "MAG1", 0), _num(r, lineno, f, 8, "MAG2", 0)
    stat = int(_num(r, lineno, f, 11, "STAT", 1))
    rec = [tokens(r.next("transformer")[1]) for _ in range(3 if K == 0 else 4)]
    l2 = rec[0]
    for bus in (I, J) + ((K,) if K else ()):
        if bus not in basekv:
            raise r.err(lineno, f"transformer {I}-{J}{'-' + str(K) if K else ''}: unknown bus {bus}")
    if cw not in (1, 2, 3) or cz not in (1, 2, 3) or cm not in (1, 2):
        raise r.err(lineno, f"transformer {I}-{J}: CW, CZ, CM must be 1-3, 1-3, 1-2; got "
                            f"{cw}, {cz}, {cm}")
    if cm == 2 and (mag1 or mag2):
        raise r.err(lineno, f"transformer {I}-{J}: CM = 2 (no-load loss and exciting current) "
                            f"is not read; give the magnetizing admittance (CM = 1)")

    def z(k: int, bus: int, nomv: float) -> complex:
        R, X = _num(r, lineno, l2, 3 * k, "R"), _num(r, lineno, l2, 3 * k + 1, "X")
        sb = _num(r, lineno, l2, 3 * k + 2, "SBASE", sbase)
        if cz == 3:
            R = R / 1e6 / sb
            X = math.sqrt(max(X * X - R * R, 0.0))
        if cz in (2, 3):
            v = (nomv or basekv[bus]) / basekv[bus] if basekv[bus] else 1.0
            return complex(R, X) * sbase / sb * v * v
        return complex(R, X)

    def wind(k: int, bus: int) -> tuple[float, float, float]:
        w = rec[1 + k]
        t = _num(r, lineno, w, 0, f"WINDV{k + 1}", 1.0)
        nomv = _num(r, lineno, w, 1, f"NOMV{k + 1}", 0.0)
        ang = _num(r, lineno, w, 2, f"ANG{k + 1}", 0.0)
        kv = basekv[bus] or 1.0
        t = t / kv if cw == 2 else t * (nomv or kv) / kv if cw == 3 else t
        return t, nomv, ang
    if mag1 or mag2:
        out["shunt"].append((I, mag1 * sbase, mag2 * sbase))
    if K == 0:
        (t1, nomv1, ang1), (t2, _, _) = wind(0, I), wind(1, J)
        Z = z(0, I, nomv1) * t2 * t2
        out["branch"].append([I, J, Z.real, Z.imag, 0.0, 0, 0, 0, t1 / t2, ang1, float(stat != 0)])
        return
    star = out["next_bus"]
    out["next_bus"] += 1
    vm, va = _num(r, lineno, l2, 9, "VMSTAR", 1.0), _num(r, lineno, l2, 10, "ANSTAR", 0.0)
    out["bus"].append([star, 1, 0, 0, 0, 0, 1, vm, va, basekv[I], 1, 1.1, 0.9])
    basekv[star] = basekv[I]
    w = [wind(k, b) for k, b in enumerate((I, J, K))]
    z12, z23, z31 = z(0, I, w[0][1]), z(1, J, w[1][1]), z(2, K, w[2][1])
    zs = ((z12 + z31 - z23) / 2, (z12 + z23 - z31) / 2, (z23 + z31 - z12) / 2)
    live = {0: (), 1: (0, 1, 2), 2: (0, 2), 3: (0, 1), 4: (1, 2)}.get(stat, (0, 1, 2))
    for k, bus in enumerate((I, J, K)):
        out["branch"].append([bus, star, zs[k].real, zs[k].imag, 0.0, 0, 0, 0, w[k][0], w[k][2],
                              float(k in live)])
    out["three_winding"] += 1


def _buses(r: _Reader) -> tuple[list, dict]:
    rows, basekv = [], {}
    for lineno, f in r.section("bus"):
        i = int(_num(r, lineno, f, 0, "I"))
        if i in basekv:
            raise r.err(lineno, f"bus {i} is listed twice")
        kv = _num(r, lineno, f, 2, "BASKV", 0.0)
        ide = int(_num(r, lineno, f, 3, "IDE", 1))
        vm, va = _num(r, lineno, f, 7, "VM", 1.0), _num(r, lineno, f, 8, "VA", 0.0)
        rows.append([i, ide, 0.0, 0.0, 0.0, 0.0, 1, vm, va, kv, 1, 1.1, 0.9])
        basekv[i] = kv
    if not rows:
        raise DataError(f"{r.path}: no bus data")
    return rows, basekv


def read_raw(path: str | Path) -> MatpowerCase:
    """Read a PSS/E ``.raw`` file (module docstring) into MATPOWER-ordered tables.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    MatpowerCase
        ``gen_ids`` holds each generator's (bus, ID); ``notes`` counts what was converted
        (``constant_current_loads``, ``switched_shunts``, ``three_winding``).

    Raises
    ------
    DataError
        The file is missing, malformed (the message names the line and field), of another
        version, or holds devices the model cannot represent.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such PSS/E raw file")
    r = _Reader(p)
    sbase, rev, freq, title = _header(r)
    bus_rows, basekv = _buses(r)
    row = {int(b[0]): b for b in bus_rows}
    out = {"branch": [], "shunt": [], "bus": [], "three_winding": 0,
           "next_bus": max(basekv) + 1}
    gens, gen_ids, notes = [], [], {"constant_current_loads": 0, "switched_shunts": 0}

    def bus_of(lineno, f, what):
        b = abs(int(_num(r, lineno, f, 0, "I")))
        if b not in row:
            raise r.err(lineno, f"{what}: unknown bus {b}")
        return b
    for name in (_SECTIONS_32 if rev <= 33 else _SECTIONS_34):
        recs = r.section(name) if name != "transformer" else None
        if name == "transformer":
            while True:
                lineno, ln = r.next("transformer")
                f = tokens(ln)
                if not f or f[0] in ("0", "Q", "q"):
                    break
                _transformer(r, (lineno, f), rev, sbase, basekv, out)
            continue
        if recs and name in _REFUSED:
            raise r.err(recs[0][0], f"{len(recs)} {_REFUSED[name]}: the model cannot represent "
                                    f"them (remove them or replace them by equivalent loads)")
        for lineno, f in recs:
            if name == "load" and _num(r, lineno, f, 2, "STATUS", 1):
                b = row[bus_of(lineno, f, "load")]
                ip, iq = _num(r, lineno, f, 7, "IP", 0), _num(r, lineno, f, 8, "IQ", 0)
                b[2] += _num(r, lineno, f, 5, "PL", 0) + ip * b[7]
                b[3] += _num(r, lineno, f, 6, "QL", 0) + iq * b[7]
                b[4] += _num(r, lineno, f, 9, "YP", 0)
                b[5] += _num(r, lineno, f, 10, "YQ", 0)
                notes["constant_current_loads"] += int(bool(ip or iq))
            elif name == "fixed_shunt" and _num(r, lineno, f, 2, "STATUS", 1):
                out["shunt"].append((bus_of(lineno, f, "fixed shunt"),
                                     _num(r, lineno, f, 3, "GL", 0), _num(r, lineno, f, 4, "BL", 0)))
            elif name == "switched_shunt":
                ks, kb = (3, 9) if rev <= 33 else (3, 10) if rev == 34 else (4, 11)
                if _num(r, lineno, f, ks, "STAT", 1):
                    out["shunt"].append((bus_of(lineno, f, "switched shunt"), 0.0,
                                         _num(r, lineno, f, kb, "BINIT", 0)))
                    notes["switched_shunts"] += 1
            elif name == "generator":
                k = 1 if rev >= 35 else 0            # v35 inserts NREG after IREG
                g = bus_of(lineno, f, "generator")
                gens.append([g, _num(r, lineno, f, 2, "PG", 0), _num(r, lineno, f, 3, "QG", 0),
                             _num(r, lineno, f, 4, "QT", 9999), _num(r, lineno, f, 5, "QB", -9999),
                             _num(r, lineno, f, 6, "VS", 1.0), _num(r, lineno, f, 8 + k, "MBASE", sbase),
                             _num(r, lineno, f, 14 + k, "STAT", 1), _num(r, lineno, f, 16 + k, "PT", 9999),
                             _num(r, lineno, f, 17 + k, "PB", -9999)])
                gen_ids.append((str(g), (f[1] if len(f) > 1 and f[1] is not None else "1").strip()))
            elif name == "branch":
                i, j = bus_of(lineno, f, "branch"), abs(int(_num(r, lineno, f, 1, "J")))
                if j not in row:
                    raise r.err(lineno, f"branch {i}-{j}: unknown bus {j}")
                sh = (9, 23) if rev <= 33 else (19, 23)
                st = _num(r, lineno, f, 13 if rev <= 33 else 23, "ST", 1)
                out["branch"].append([i, j, _num(r, lineno, f, 3, "R", 0), _num(r, lineno, f, 4, "X"),
                                      _num(r, lineno, f, 5, "B", 0), 0, 0, 0, 0.0, 0.0, float(st != 0)])
                if st:
                    gi, bi, gj, bj = (_num(r, lineno, f, sh[0] + k, n, 0)
                                      for k, n in enumerate(("GI", "BI", "GJ", "BJ")))
                    out["shunt"] += [(i, gi * sbase, bi * sbase), (j, gj * sbase, bj * sbase)]
        if r.pos >= len(r.lines):
            break
    for b, g, bb in out["shunt"]:
        if b in row:
            row[b][4] += g
            row[b][5] += bb
    notes["three_winding"] = out["three_winding"]
    notes["generators_at_q_limit"] = 0
    for g in gens:                # held at a Q limit: its bus voltage is the stored one, not VS
        if g[7] and g[3] > g[4] and (g[2] >= g[3] - 1e-6 or g[2] <= g[4] + 1e-6):
            g[5] = row[int(g[0])][7]
            notes["generators_at_q_limit"] += 1
    for rows_, what in ((gens, "generator"), (out["branch"], "branch")):
        if not rows_:
            raise DataError(f"{p}: no {what} data")
    return MatpowerCase(title or p.stem, sbase, np.array(bus_rows + out["bus"], dtype=float),
                        np.array(gens, dtype=float), np.array(out["branch"], dtype=float), str(p),
                        tuple(gen_ids), notes, freq)
