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
* generators: I, ID, PG, QG, QT, QB, VS, MBASE, ZX (the source reactance, on MBASE: a
  classical machine's x'_d), STAT, PT, PB (v35's NREG is skipped); a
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


def _has_comma(line: str) -> bool:
    quote = None
    for ch in line:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "/":
            return False
        elif ch == ",":
            return True
    return False


def tokens(line: str) -> list:
    """The fields of one record: split at commas (or blanks when there is no comma) outside
    quotes; quoted strings unquoted; everything after an unquoted ``/`` dropped; an empty field
    is None.

    Parameters
    ----------
    line : str
        One line of the file.
    """
    comma = _has_comma(line)
    fields, cur, quote, quoted = [], [], None, False

    def close():
        text = "".join(cur)
        fields.append(text.strip() if quoted else (text.strip() or None))
    for ch in line:
        if quote:
            if ch == quote:
                quote = None
            else:
                cur.append(ch)
        elif ch in "'\"":
            quote, quoted = ch, True
        elif ch == "/":
            break
        elif ch == "," if comma else ch.isspace():
            if comma or cur or quoted:
                close()
            cur, quoted = [], False
        else:
            cur.append(ch)
    if cur or quoted or comma:
        close()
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


class _Tables:
    """The tables being filled, and one method per kind of record."""

    def __init__(self, r: _Reader, rev: int, sbase: float, bus_rows: list, basekv: dict):
        self.r, self.rev, self.sbase, self.basekv = r, rev, sbase, basekv
        self.bus_rows, self.row = bus_rows, {int(b[0]): b for b in bus_rows}
        self.out = {"branch": [], "shunt": [], "bus": [], "three_winding": 0,
                    "next_bus": max(basekv) + 1}
        self.gens, self.gen_ids, self.gen_zx = [], [], []
        self.notes = {"constant_current_loads": 0, "switched_shunts": 0}

    def num(self, lineno, f, k, name, default=None):
        return _num(self.r, lineno, f, k, name, default)

    def bus(self, lineno, f, what, k=0):
        b = abs(int(self.num(lineno, f, k, "I" if k == 0 else "J")))
        if b not in self.row:
            raise self.r.err(lineno, f"{what}: unknown bus {b}")
        return b

    def load(self, lineno, f):
        if self.num(lineno, f, 2, "STATUS", 1):
            b = self.row[self.bus(lineno, f, "load")]
            ip, iq = self.num(lineno, f, 7, "IP", 0), self.num(lineno, f, 8, "IQ", 0)
            b[2] += self.num(lineno, f, 5, "PL", 0) + ip * b[7]
            b[3] += self.num(lineno, f, 6, "QL", 0) + iq * b[7]
            b[4] += self.num(lineno, f, 9, "YP", 0)
            b[5] += self.num(lineno, f, 10, "YQ", 0)
            self.notes["constant_current_loads"] += int(bool(ip or iq))

    def fixed_shunt(self, lineno, f):
        if self.num(lineno, f, 2, "STATUS", 1):
            self.out["shunt"].append((self.bus(lineno, f, "fixed shunt"),
                                      self.num(lineno, f, 3, "GL", 0), self.num(lineno, f, 4, "BL", 0)))

    def switched_shunt(self, lineno, f):
        ks, kb = (3, 9) if self.rev <= 33 else (3, 10) if self.rev == 34 else (4, 11)
        if self.num(lineno, f, ks, "STAT", 1):
            self.out["shunt"].append((self.bus(lineno, f, "switched shunt"), 0.0,
                                      self.num(lineno, f, kb, "BINIT", 0)))
            self.notes["switched_shunts"] += 1

    def generator(self, lineno, f):
        k = 1 if self.rev >= 35 else 0                   # v35 inserts NREG after IREG
        g, n = self.bus(lineno, f, "generator"), self.num
        self.gens.append([g, n(lineno, f, 2, "PG", 0), n(lineno, f, 3, "QG", 0),
                          n(lineno, f, 4, "QT", 9999), n(lineno, f, 5, "QB", -9999),
                          n(lineno, f, 6, "VS", 1.0), n(lineno, f, 8 + k, "MBASE", self.sbase),
                          n(lineno, f, 14 + k, "STAT", 1), n(lineno, f, 16 + k, "PT", 9999),
                          n(lineno, f, 17 + k, "PB", -9999)])
        self.gen_ids.append((str(g), (f[1] if len(f) > 1 and f[1] is not None else "1").strip()))
        self.gen_zx.append(n(lineno, f, 10 + k, "ZX", 0.0))

    def branch(self, lineno, f):
        i = self.bus(lineno, f, "branch")
        j = abs(int(self.num(lineno, f, 1, "J")))
        if j not in self.row:
            raise self.r.err(lineno, f"branch {i}-{j}: unknown bus {j}")
        k0, kst = (9, 13) if self.rev <= 33 else (19, 23)
        st = self.num(lineno, f, kst, "ST", 1)
        self.out["branch"].append([i, j, self.num(lineno, f, 3, "R", 0), self.num(lineno, f, 4, "X"),
                                   self.num(lineno, f, 5, "B", 0), 0, 0, 0, 0.0, 0.0, float(st != 0)])
        if st:
            gi, bi, gj, bj = (self.num(lineno, f, k0 + k, n, 0)
                              for k, n in enumerate(("GI", "BI", "GJ", "BJ")))
            self.out["shunt"] += [(i, gi * self.sbase, bi * self.sbase), (j, gj * self.sbase, bj * self.sbase)]

    def transformers(self):
        while True:
            lineno, ln = self.r.next("transformer")
            f = tokens(ln)
            if not f or f[0] in ("0", "Q", "q"):
                return
            _transformer(self.r, (lineno, f), self.rev, self.sbase, self.basekv, self.out)

    def finish(self):
        for b, g, bb in self.out["shunt"]:
            if b in self.row:
                self.row[b][4] += g
                self.row[b][5] += bb
        self.notes["three_winding"] = self.out["three_winding"]
        self.notes["generators_at_q_limit"] = 0
        for g in self.gens:       # held at a Q limit: its bus voltage is the stored one, not VS
            if g[7] and g[3] > g[4] and (g[2] >= g[3] - 1e-6 or g[2] <= g[4] + 1e-6):
                g[5] = self.row[int(g[0])][7]
                self.notes["generators_at_q_limit"] += 1


def read_raw(path: str | Path) -> MatpowerCase:
    """Read a PSS/E ``.raw`` file (module docstring) into MATPOWER-ordered tables.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    MatpowerCase
        ``gen_ids`` holds each generator's (bus, ID), ``gen_zx`` its ZX (p.u. on MBASE);
        ``notes`` counts what was converted
        (``constant_current_loads``, ``switched_shunts``, ``three_winding``,
        ``generators_at_q_limit``).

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
    t = _Tables(r, rev, sbase, bus_rows, basekv)
    for name in (_SECTIONS_32 if rev <= 33 else _SECTIONS_34):
        if name == "transformer":
            t.transformers()
            continue
        recs = r.section(name)
        if recs and name in _REFUSED:
            raise r.err(recs[0][0], f"{len(recs)} {_REFUSED[name]}: the model cannot represent "
                                    f"them (remove them or replace them by equivalent loads)")
        handle = getattr(t, name, None)
        for lineno, f in recs if handle else ():
            handle(lineno, f)
        if r.pos >= len(r.lines):
            break
    t.finish()
    for rows_, what in ((t.gens, "generator"), (t.out["branch"], "branch")):
        if not rows_:
            raise DataError(f"{p}: no {what} data")
    return MatpowerCase(title or p.stem, sbase, np.array(bus_rows + t.out["bus"], dtype=float),
                        np.array(t.gens, dtype=float), np.array(t.out["branch"], dtype=float),
                        str(p), tuple(t.gen_ids), t.notes, freq, tuple(t.gen_zx))
