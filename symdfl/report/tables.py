"""Tables and CSV files for people: Markdown tables, number formatting, trajectory CSV."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sim.trajectory import Trajectory


def md_table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table; '|' inside a cell is escaped.

    Parameters
    ----------
    header : list
        Column titles.
    rows : list of list
        The cells.
    """
    def cell(c) -> str:
        return str(c).replace("|", "\\|")
    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(cell(c) for c in r) + " |")
    return out


def fmt(v, f="{:.3f}", none="-"):
    """A number formatted, or ``none`` for None.

    Parameters
    ----------
    v : float or None
        The value.
    f : str
        The format.
    none : str
        The text for None.
    """
    return none if v is None else f.format(v)


def write_csv(tr: Trajectory, path: Path) -> Path:
    """Columns ``t, delta_G1_deg, omega_G1, Pe_G1, Vt_G1, Ef_G1, Eq_p_G1, ...``.

    Parameters
    ----------
    tr : Trajectory
        The run.
    path : Path
        The CSV file.
    """
    cols, names = [tr.t], ["t"]
    for i, m in enumerate(tr.machines):
        cols += [np.degrees(tr.delta[:, i] - tr.angle_ref), tr.omega[:, i], tr.Pe[:, i],
                 tr.Vt[:, i], tr.Ef[:, i], tr.Eq_p[:, i]]
        names += [f"delta_{m}_deg", f"omega_{m}", f"Pe_{m}", f"Vt_{m}", f"Ef_{m}", f"Eq_p_{m}"]
    path = Path(path)
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(names), comments="",
               fmt="%.10g")
    return path
