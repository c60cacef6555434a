"""Reading TOML tables with field paths, so that every error names the file and the field.

Every message has the form ``FILE: FIELD: what is wrong`` (:class:`~symdfl.errors.DataError`).
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import DataError
from .types import Line

#: Upper limits (and a few lower ones) of the numeric fields: the ranges that make physical
#: sense for a flux-decay machine model in per unit on a system base, in seconds
#: (docs/case-format.md, "Ranges").  Values beyond them are refused, never used.
LIMITS = {
    "omega0": (1.0, 1000.0),       # rad/s (50 Hz: 314.16, 60 Hz: 376.99)
    "load": (-1000.0, 1000.0),     # P, Q of a bus load, p.u.
    "x": (1e-5, 100.0),            # line reactance, p.u.
    "r": (0.0, 100.0), "b": (-100.0, 100.0),   # line resistance, total shunt susceptance, p.u.
    "shift_deg": (-90.0, 90.0),    # phase shifter angle
    "shunt": (-100.0, 100.0),      # bus shunt conductance and susceptance, p.u. at 1 p.u.
    "tap": (0.5, 2.0),             # off-nominal ratio
    "H": (1e-3, 1e4),              # s (an equivalent of a whole interconnection: 500 s in ieee39)
    "D": (0.0, 1e3),               # p.u.
    "xd": (1e-4, 10.0),            # x_d, x'_d, x_ad, p.u.
    "Td0_p": (1e-3, 100.0),        # s
    "kc": (1e-3, 1e3),             # exciter gain
    "Ef": (-100.0, 100.0),         # E_f limits, p.u.
    "sat_a": (1e-6, 10.0), "sat_b": (0.0, 10.0), "sat_n": (1e-3, 20.0),
    "V_inf": (0.1, 2.0),           # p.u.
    "angle_deg": (-360.0, 360.0),
    "Pm": (-100.0, 100.0),         # p.u.
    "Vt": (0.5, 1.5),              # p.u.
    "t": (0.0, 600.0),             # every event time and t_end, s
    "v": (1e-9, 100.0), "Pe_max": (1e-6, 1000.0), "loss_factor": (1.0, 100.0),
    "Ef_ceiling": (1.0, 100.0), "lambda": (1e-9, 1.0), "Td0_uncertainty": (0.0, 1.0),
    "Q": (1e-12, 1e12), "gain": (-1e9, 1e9),
    "K_A": (1e-3, 1e4), "T_R": (1e-4, 10.0), "T_W": (1e-3, 100.0), "T_lead": (1e-4, 100.0),
    "K_S": (1e-6, 1e4), "zeta": (1e-4, 1.0),
}


def finite_number(v) -> bool:
    """Whether ``v`` is a finite int or float (booleans are not numbers here).

    Parameters
    ----------
    v : object
        A parsed TOML value.
    """
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Table:
    """A TOML table read with its path, so every error names the field.

    Parameters
    ----------
    src : str
        The file (errors name it).
    path : str
        The table's path in the file (``machine[0] (G1)``).
    data : Any
        The parsed table (anything else is an error).
    """

    def __init__(self, src: str, path: str, data: Any):
        if not isinstance(data, dict):
            raise DataError(f"{src}: {path}: expected a table, got {type(data).__name__}")
        self.src, self.path, self.data = src, path, data

    def err(self, key: str | None, msg: str) -> DataError:
        """A DataError ``FILE: PATH.KEY: msg``.

        Parameters
        ----------
        key : str or None
            The field (None: the table itself).
        msg : str
            What is wrong.

        Returns
        -------
        DataError
        """
        where = self.path if key is None else (f"{self.path}.{key}" if self.path else key)
        return DataError(f"{self.src}: {where}: {msg}")

    def has(self, key: str) -> bool:
        """Whether the table has field ``key``.

        Parameters
        ----------
        key : str
            The field.
        """
        return key in self.data

    def str(self, key: str, default: str | None = None) -> str:
        """A non-empty string field.

        Parameters
        ----------
        key : str
            The field.
        default : str, optional
            Its value when missing (required when None).
        """
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "required field is missing")
        v = self.data[key]
        if not isinstance(v, str) or not v:
            raise self.err(key, f"expected a non-empty string, got {v!r}")
        return v

    def num(self, key: str, default: float | None = None, *, positive: bool = False,
            nonneg: bool = False, lo: float | None = None, hi: float | None = None,
            lim: tuple[float, float] | None = None, unit: str = "") -> float:
        """A finite number field (booleans refused) within its physical range.

        Parameters
        ----------
        key : str
            The field.
        default : float, optional
            Its value when missing (required when None).
        positive : bool
            Must be > 0.
        nonneg : bool
            Must be >= 0.
        lo, hi : float, optional
            Inclusive bounds of the range that makes sense for the field.
        lim : (float, float), optional
            ``(lo, hi)`` together (an entry of :data:`LIMITS`).
        unit : str
            The unit, for the message.
        """
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "required field is missing")
        v = self.data[key]
        if lim is not None:
            lo, hi = lim
        if not finite_number(v):
            raise self.err(key, f"expected a finite number, got {v!r}")
        v = float(v)
        if positive and v <= 0:
            raise self.err(key, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.err(key, f"must be >= 0, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            left = f"[{lo:g}" if lo is not None else ("(0" if positive else ("[0" if nonneg else "(-inf"))
            right = f"{hi:g}]" if hi is not None else "inf)"
            u = f" {unit}" if unit else ""
            raise self.err(key, f"must be in {left}, {right}{u} (the range that makes sense), got {v!r}")
        return v

    def sub(self, key: str) -> Table:
        """A required sub-table, with its path.

        Parameters
        ----------
        key : str
            The sub-table's name.
        """
        if key not in self.data:
            raise self.err(key, "required table is missing")
        return Table(self.src, f"{self.path}.{key}" if self.path else key, self.data[key])

    def array(self, key: str, *, required: bool = True) -> list[Table]:
        """An array of tables ``[[key]]``, each with its path ``key[i]``.

        Parameters
        ----------
        key : str
            The array's name.
        required : bool
            At least one entry is required.
        """
        if key not in self.data:
            if required:
                raise self.err(key, f"at least one [[{key}]] entry is required")
            return []
        v = self.data[key]
        if not isinstance(v, list):
            raise self.err(key, "expected an array of tables ([[...]])")
        return [Table(self.src, f"{key}[{i}]", item) for i, item in enumerate(v)]

    def unknown(self, allowed: set[str]) -> None:
        """Refuse fields outside ``allowed`` (a misspelt field is an error, not ignored).

        Parameters
        ----------
        allowed : set of str
            The known fields.
        """
        extra = sorted(set(self.data) - allowed)
        if extra:
            raise self.err(None, f"unknown field(s) {', '.join(extra)} "
                                 f"(allowed: {', '.join(sorted(allowed))})")


def named(t: Table, key: str) -> str:
    """The entry's name (field ``key``), appended to its path so errors name the entry.

    Parameters
    ----------
    t : Table
        An entry of an array of tables.
    key : str
        The field holding its name.
    """
    name = t.str(key)
    t.path = f"{t.path} ({name})"
    return name


def unique(src: str, kind: str, names: list[str]) -> None:
    """Refuse duplicate names.

    Parameters
    ----------
    src : str
        The file.
    kind : str
        What is named (``bus``, ``machine``, ...).
    names : list of str
        The names in file order.
    """
    seen: set[str] = set()
    for nm in names:
        if nm in seen:
            raise DataError(f"{src}: {kind}: duplicate name {nm!r}")
        seen.add(nm)


def per_machine(t: Table, key: str, machines: list[str], *, positive: bool,
                lim: tuple[float, float] | None = None) -> tuple[float, ...]:
    """A table ``{MACHINE = number}`` with every machine, in machine order.

    Parameters
    ----------
    t : Table
        The enclosing table.
    key : str
        The field.
    machines : list of str
        The machine names.
    positive : bool
        Every value must be > 0.
    lim : (float, float), optional
        The range of every value.
    """
    sub = t.sub(key)
    sub.unknown(set(machines))
    return tuple(sub.num(m, positive=positive, lim=lim) for m in machines)


def line_x(t: Table, lines: dict[str, Line]) -> tuple[tuple[str, float], ...]:
    """Optional ``line_x = {LINE = x}``: reactances replacing the lines' own (x > 0).

    Parameters
    ----------
    t : Table
        The enclosing table.
    lines : dict
        The known lines by name.
    """
    if not t.has("line_x"):
        return ()
    sub = t.sub("line_x")
    out = []
    for name in sub.data:
        if name not in lines:
            raise sub.err(name, f"no line named {name!r} (known: {', '.join(lines)})")
        out.append((name, sub.num(name, positive=True, lim=LIMITS["x"], unit="p.u.")))
    return tuple(out)
