"""Reading TOML tables with field paths, so that every error names the file and the field.

Every message has the form ``FILE: FIELD: what is wrong`` (:class:`~symdfl.errors.DataError`).
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import DataError
from .types import Line


class Table:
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

    def sub(self, key: str) -> Table:
        if key not in self.data:
            raise self.err(key, "required table is missing")
        return Table(self.src, f"{self.path}.{key}" if self.path else key, self.data[key])

    def array(self, key: str, *, required: bool = True) -> list[Table]:
        if key not in self.data:
            if required:
                raise self.err(key, f"at least one [[{key}]] entry is required")
            return []
        v = self.data[key]
        if not isinstance(v, list):
            raise self.err(key, "expected an array of tables ([[...]])")
        return [Table(self.src, f"{key}[{i}]", item) for i, item in enumerate(v)]

    def unknown(self, allowed: set[str]) -> None:
        extra = sorted(set(self.data) - allowed)
        if extra:
            raise self.err(None, f"unknown field(s) {', '.join(extra)} "
                                 f"(allowed: {', '.join(sorted(allowed))})")


def named(t: Table, key: str) -> str:
    name = t.str(key)
    t.path = f"{t.path} ({name})"
    return name


def unique(src: str, kind: str, names: list[str]) -> None:
    seen: set[str] = set()
    for nm in names:
        if nm in seen:
            raise DataError(f"{src}: {kind}: duplicate name {nm!r}")
        seen.add(nm)


def per_machine(t: Table, key: str, machines: list[str], *, positive: bool) -> tuple[float, ...]:
    sub = t.sub(key)
    sub.unknown(set(machines))
    return tuple(sub.num(m, positive=positive) for m in machines)


def line_x(t: Table, lines: dict[str, Line]) -> tuple[tuple[str, float], ...]:
    if not t.has("line_x"):
        return ()
    sub = t.sub("line_x")
    out = []
    for name in sub.data:
        if name not in lines:
            raise sub.err(name, f"no line named {name!r} (known: {', '.join(lines)})")
        out.append((name, sub.num(name, positive=True)))
    return tuple(out)
