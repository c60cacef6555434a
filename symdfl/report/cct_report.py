"""The CCT table as files: ``cct.csv`` and ``cct.md``."""

from __future__ import annotations

import csv
from pathlib import Path

from ..outputs import make_output_dir
from .tables import md_table


def write_cct_table(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """``cct.csv`` and ``cct.md`` in ``out`` (created).

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`symdfl.analysis.cct.batch`.
    out : Path
        The output directory.

    Returns
    -------
    (Path, Path)
    """
    out = make_output_dir(out)
    cp = out / "cct.csv"
    with cp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "controller", "cct_s", "stable_at_scenario", "note"])
        for r in rows:
            w.writerow([r["scenario"], r["controller"], "" if r["cct_s"] is None else f"{r['cct_s']:.3f}",
                        r["stable_at_scenario"], r["note"]])
    mp_ = out / "cct.md"
    mp_.write_text("\n".join(["# Critical clearing times", ""] + md_table(
        ["scenario", "controller", "CCT (s)", "stable at the scenario's clearing", "note"],
        [[r["scenario"], r["controller"], "-" if r["cct_s"] is None else f"{r['cct_s']:.3f}",
          "yes" if r["stable_at_scenario"] else "no", r["note"]] for r in rows])) + "\n")
    return cp, mp_
