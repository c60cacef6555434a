"""PNG plots of trajectories, comparisons and studies.  Degrees appear only in reports.

matplotlib is imported inside each function: it is heavy (about 0.3 s) and only the
plotting paths need it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data.types import Case

from ..sim.trajectory import Trajectory


PANELS = (("delta", r"$\delta_i$ (deg)"), ("omega", r"$\omega_i$ (rad/s)"),
          ("Pe", r"$P_{ei}$ (p.u.)"), ("Vt", r"$V_{ti}$ (p.u.)"), ("Ef", r"$E_{fi}$ (p.u.)"))


def _pyplot():
    """matplotlib's pyplot on the Agg backend."""
    import matplotlib  # heavy (~0.3 s) and only the plotting paths need it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, as above
    return plt


#: Margins of the stacked-panel figures (inches; ``hspace``: the gap as a fraction of a panel's
#: height): room for 7-character tick labels and the y label on the left, the title on top.
#: Fixed instead of ``tight_layout``, which draws the figure once more to measure it: 0.47 ->
#: 0.30 s per five-panel figure (a third of the main job's plotting).
MARGINS_IN = {"left": 0.9, "right": 0.2, "top": 0.42, "bottom": 0.5, "hspace": 0.12}


def _stacked_layout(fig) -> None:
    """Fixed margins (:data:`MARGINS_IN`) for a figure of panels stacked on a shared x axis."""
    w, h = fig.get_size_inches()
    m = MARGINS_IN
    fig.subplots_adjust(left=m["left"] / w, right=1 - m["right"] / w, top=1 - m["top"] / h,
                        bottom=m["bottom"] / h, hspace=m["hspace"])


def _series(tr: Trajectory, key: str) -> np.ndarray:
    if key == "delta":
        return np.degrees(tr.delta - tr.angle_ref)
    return getattr(tr, key)


#: Signals that jump at an event (the network changes under continuous states).
JUMPING = ("Pe", "Vt", "Ef")


def broken_at_events(t, y, events, key: str):
    """(t, y) with the drawn line broken at each event for a signal that jumps there.

    A run keeps one value per time: at an event time the sample is the post-event one, and the
    sample before it can be a whole output spacing earlier (adaptive runs: up to
    ``rodas_dt_out``), so a plain line would draw the jump as a slanted fall.  A NaN row between
    the last sample before the event and the first at or after it leaves the jump undrawn.

    Parameters
    ----------
    t : ndarray
        Sample times (increasing).
    y : ndarray
        Samples, shape (t.size,) or (t.size, m).
    events : sequence of float
        The event times (s).
    key : str
        The signal; only those in :data:`JUMPING` are broken.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    if key not in JUMPING:
        return t, y
    cut = [k for k in np.searchsorted(t, np.asarray(events, float), side="left")
           if 0 < k < t.size]
    if not cut:
        return t, y
    cut = np.unique(cut)
    return np.insert(t, cut, t[cut]), np.insert(y, cut, np.nan, axis=0)


#: Above this many machines a figure labels only this many, those of largest angle swing.
LABELLED_MAX = 8


def _labelled(tr: Trajectory) -> set[int]:
    """The machines a figure labels: all up to :data:`LABELLED_MAX`, else the largest swings."""
    if len(tr.machines) <= LABELLED_MAX:
        return set(range(len(tr.machines)))
    swing = np.ptp(tr.delta, axis=0)
    return set(np.argsort(-swing)[:LABELLED_MAX].tolist())


def plot_trajectory(tr: Trajectory, path: Path, *, title: str | None = None,
                    panels: tuple[str, ...] = ("delta", "omega", "Pe", "Vt", "Ef")) -> Path:
    """One panel per signal, every machine; event times dashed.

    Parameters
    ----------
    tr : Trajectory
        The run.
    path : Path
        The PNG.
    title : str, optional
        Default: case / scenario / controller.
    panels : tuple of str
        The signals, one panel each.
    """
    plt = _pyplot()
    labels = dict(PANELS)
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 1.9 * len(panels) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    shown = _labelled(tr)
    for ax, key in zip(axes, panels, strict=True):
        t, y = broken_at_events(tr.t, _series(tr, key), tr.events, key)
        for i, m in enumerate(tr.machines):
            if i in shown:
                ax.plot(t, y[:, i], label=m)
            else:                                   # many machines: the rest thin, unlabelled
                ax.plot(t, y[:, i], color="0.7", lw=0.6)
        for te in tr.events:
            ax.axvline(te, color="0.6", lw=0.7, ls="--")
        ax.set_ylabel(labels[key])
        ax.grid(alpha=0.3)
    more = len(tr.machines) - len(shown)
    axes[0].legend(loc="best", fontsize=8, title=f"largest swings ({more} more in grey)" if more
                   else None, title_fontsize=7)
    axes[-1].set_xlabel("time (s)")
    status = "stable" if tr.stable else tr.reason
    name = tr.case if len(tr.case) <= 40 else tr.case[:37] + "..."
    fig.suptitle(title or f"{name}: {tr.scenario}, controller {tr.controller} ({status})",
                 fontsize=10)
    _stacked_layout(fig)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_signal(tr: Trajectory, key: str, path: Path, *, title: str) -> Path:
    """One signal of one run, every machine on shared axes (the paper's figure style).

    Parameters
    ----------
    tr : Trajectory
        The run.
    key : str
        The signal (``delta``, ``omega``, ``Pe``, ``Vt``, ``Ef``).
    path : Path
        The PNG.
    title : str
        The title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    t, y = broken_at_events(tr.t, _series(tr, key), tr.events, key)
    for i, m in enumerate(tr.machines):
        ax.plot(t, y[:, i], label=m)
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
    """One signal of several runs on shared axes (e.g. case 3's fault locations).

    Parameters
    ----------
    trs : list of Trajectory
        The runs.
    key : str
        The signal.
    path : Path
        The PNG.
    title : str
        The title.
    labels : list of str
        One label per run.
    """
    plt = _pyplot()
    n = len(trs[0].machines)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.4 * n + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for i, ax in enumerate(axes):
        for tr, lab in zip(trs, labels, strict=True):
            ax.plot(*broken_at_events(tr.t, _series(tr, key)[:, i], tr.events, key), label=lab)
        ax.set_ylabel(f"{dict(PANELS)[key]}, {trs[0].machines[i]}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    _stacked_layout(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_comparison(case: Case, scenario: str, runs: dict, path: Path) -> Path:
    """delta of the machine that swings most, its V_t and E_f, one line per controller.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    runs : dict
        Thinned runs by controller (:class:`symdfl.analysis.compare.Comparison`).
    path : Path
        The PNG.
    """
    plt = _pyplot()
    swing = {c: np.abs(r["delta"] - r["delta"][0]).max(axis=0) for c, r in runs.items()}
    i = int(np.argmax(np.max(np.vstack(list(swing.values())), axis=0)))
    m = case.machine_names[i]
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.6), sharex=True)
    for c, r in runs.items():
        lab = c if r["stable"] else f"{c} (unstable)"
        axes[0].plot(r["t"], r["delta"][:, i], label=lab)
        for ax, key in ((axes[1], "Vt"), (axes[2], "Ef")):
            ax.plot(*broken_at_events(r["t"], r[key][:, i], r["events"], key), label=lab)
    for ax, lab in zip(axes, (rf"$\delta$ {m} (deg)", rf"$V_t$ {m} (p.u.)", rf"$E_f$ {m} (p.u.)"),
                       strict=True):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        for te in next(iter(runs.values()))["events"]:
            ax.axvline(te, color="0.6", lw=0.7, ls="--")
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{case.name}: {scenario}, machine {m} (largest swing)", fontsize=10)
    _stacked_layout(fig)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_study(result: dict, path: Path) -> Path:
    """Histograms of the peak swing and settling time of a study, one line per controller.

    Parameters
    ----------
    result : dict
        The study (:func:`symdfl.analysis.study.study`).
    path : Path
        The PNG to write.

    Returns
    -------
    Path
    """
    plt = _pyplot()
    s = result["summary"]
    ok = [r for r in result["rows"] if r["status"] == "ok"]
    ctls = list(s["controllers"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for c in ctls:
        pk = [r["results"][c]["peak_swing_deg"] for r in ok if r["results"][c]["stable"]]
        st = [r["results"][c]["settling_s"] for r in ok if r["results"][c]["settling_s"] is not None]
        frac = s["controllers"][c]["stable_fraction"]
        axes[0].hist(pk, bins=30, histtype="step", label=f"{c} (stable {frac:.0%})")
        axes[1].hist(st, bins=30, histtype="step", label=c)
    axes[0].set_xlabel("peak swing |delta - delta0| (deg), stable runs")
    axes[1].set_xlabel("settling time (s), stable runs")
    for ax in axes:
        ax.set_ylabel("samples")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Robustness study: {s['samples']} samples, seed {s['seed']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
