"""The robustness study as files: JSON, a Markdown table and histograms."""

from __future__ import annotations

from pathlib import Path

from ..outputs import json_text, make_output_dir
from .plots import plot_study
from .tables import md_table


def write_study(result: dict, out: Path) -> list[Path]:
    """study.json, study.md and study.png (distributions per controller) in ``out``.

    Parameters
    ----------
    result : dict
        The study (:func:`symdfl.analysis.study.study`).
    out : Path
        The output directory (created).

    Returns
    -------
    list of Path
    """
    out = make_output_dir(out)
    jp = out / "study.json"
    jp.write_text(json_text(result))
    s = result["summary"]
    rows = []
    for c, v in s["controllers"].items():
        pk, st = v["peak_swing_deg_percentiles"], v["settling_s_percentiles"]
        rows.append([c, f"{v['stable_fraction']:.3f}" if v["stable_fraction"] is not None else "-",
                     "-" if pk is None else f"{pk[10]:.1f} / {pk[50]:.1f} / {pk[90]:.1f}",
                     "-" if st is None else f"{st[10]:.2f} / {st[50]:.2f} / {st[90]:.2f}"])
    mp_ = out / "study.md"
    mp_.write_text("\n".join([f"# Robustness study ({s['samples']} samples, seed {s['seed']})", "",
                              f"Simulated {s['simulated']}, skipped {s['skipped']} (power flow or "
                              f"network failed). Percentiles 10 / 50 / 90 over the stable runs.", ""]
                             + md_table(["controller", "stable fraction", "peak swing (deg)",
                                         "settling (s)"], rows)) + "\n")
    pp = plot_study(result, out / "study.png")
    return [jp, mp_, pp]
