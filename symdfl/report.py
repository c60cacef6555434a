"""Outputs for people: CSV trajectories, PNG plots, Markdown tables.  Degrees
appear only here (and in the CLI)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulate import Trajectory


def write_csv(tr: Trajectory, path: Path) -> Path:
    """Columns ``t, delta_G1_deg, omega_G1, Pe_G1, Vt_G1, Ef_G1, Eq_p_G1, ...``."""
    cols, names = [tr.t], ["t"]
    for i, m in enumerate(tr.machines):
        cols += [np.degrees(tr.delta[:, i] - tr.angle_ref), tr.omega[:, i], tr.Pe[:, i],
                 tr.Vt[:, i], tr.Ef[:, i], tr.Eq_p[:, i]]
        names += [f"delta_{m}_deg", f"omega_{m}", f"Pe_{m}", f"Vt_{m}", f"Ef_{m}", f"Eq_p_{m}"]
    path = Path(path)
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(names), comments="",
               fmt="%.10g")
    return path


PANELS = (("delta", r"$\delta_i$ (deg)"), ("omega", r"$\omega_i$ (rad/s)"),
          ("Pe", r"$P_{ei}$ (p.u.)"), ("Vt", r"$V_{ti}$ (p.u.)"), ("Ef", r"$E_{fi}$ (p.u.)"))


def _series(tr: Trajectory, key: str) -> np.ndarray:
    if key == "delta":
        return np.degrees(tr.delta - tr.angle_ref)
    return getattr(tr, key)


def plot_trajectory(tr: Trajectory, path: Path, *, title: str | None = None,
                    panels: tuple[str, ...] = ("delta", "omega", "Pe", "Vt", "Ef")) -> Path:
    """One panel per signal, every machine; event times dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = dict(PANELS)
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 1.9 * len(panels) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, key in zip(axes, panels, strict=True):
        y = _series(tr, key)
        for i, m in enumerate(tr.machines):
            ax.plot(tr.t, y[:, i], label=m)
        for te in tr.events:
            ax.axvline(te, color="0.6", lw=0.7, ls="--")
        ax.set_ylabel(labels[key])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    status = "stable" if tr.stable else tr.reason
    fig.suptitle(title or f"{tr.case}: {tr.scenario}, controller {tr.controller} ({status})",
                 fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_signal(tr: Trajectory, key: str, path: Path, *, title: str) -> Path:
    """One signal of one run, every machine on shared axes (the paper's figure style)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.4))
    y = _series(tr, key)
    for i, m in enumerate(tr.machines):
        ax.plot(tr.t, y[:, i], label=m)
    for te in tr.events:
        ax.axvline(te, color="0.6", lw=0.7, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(dict(PANELS)[key])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_overlay(trs: list[Trajectory], key: str, path: Path, *, title: str,
                 labels: list[str]) -> Path:
    """One signal of several runs on shared axes (e.g. case 3's fault locations)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(trs[0].machines)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.4 * n + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for i, ax in enumerate(axes):
        for tr, lab in zip(trs, labels, strict=True):
            ax.plot(tr.t, _series(tr, key)[:, i], label=lab)
        ax.set_ylabel(f"{dict(PANELS)[key]}, {trs[0].machines[i]}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def md_table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table; '|' inside a cell is escaped."""
    def cell(c) -> str:
        return str(c).replace("|", "\\|")
    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(cell(c) for c in r) + " |")
    return out
