"""The main job's section on certified critical clearing times: certified against simulated,
with the ratio, the terminal region and the fast estimate (:mod:`symdfl.analysis.certified`)."""

from __future__ import annotations

from .tables import fmt, md_table


def certified_section(rows: list[dict], cct: dict, skipped: str = "") -> list[str]:
    """Markdown lines of the section.

    Parameters
    ----------
    rows : list of dict
        :func:`symdfl.analysis.certified.region_row` results.
    cct : dict
        The simulated CCT (s or None) per (scenario, controller).
    skipped : str
        Why some (or all) rows were left out, if any were.

    Returns
    -------
    list of str
    """
    out = ["", "## Certified critical clearing times (issue 15)", "",
           "A certified CCT T means: the plant (1)-(10) with saturation, the law and its limiter, "
           "is proved to survive every fault duration up to T, by validated integration in ball "
           "arithmetic into a certified region around the post-fault equilibrium. Method "
           "`energy` (one classical machine against an infinite bus): the fault-on enclosure "
           "inside the post-fault energy region {W < W_c} (region c is W_c), the proof "
           "re-checked by the independent checker. Method `tube` (the DFL laws): the enclosure "
           "through fault, open line and reclosing into {V <= c}, V = (x - x*)'P(x - x*) (region "
           "c, and its largest half-width in an angle). The fast estimate is the last duration "
           "whose simulated fault-on state lies inside {V <= c}, with no reachability.", ""]
    if rows:
        body = []
        for r in rows:
            sim = cct.get((r["scenario"], r["controller"]))
            cert = r["certified_cct_s"]
            ratio = cert / sim if cert is not None and sim else None
            hw = r["delta_half_width_rad"]
            body.append([r["scenario"], r["controller"], fmt(sim, "{:.3f}"),
                         "not run" if cert is None else f"{cert:.3f}", fmt(ratio, "{:.3f}"),
                         r["method"], fmt(r["c"], "{:.3g}"),
                         fmt(None if hw is None else hw * 1e3, "{:.3g}"),
                         fmt(r["fast_estimate_s"], "{:.4f}")])
        out += md_table(["scenario", "controller", "simulated (s)", "certified (s)", "ratio",
                         "method", "region c", "region ±δ (mrad)", "fast estimate (s)"], body)
    if any(r["certified_cct_s"] is None for r in rows):
        out += ["", "'not run': the DFL tube is not run by the main job (measured on case 1 with "
                "the printed gains: ~19 s of wall time per 1e-4 s of fault durations near d = 0, "
                "~100 s per 1e-5 s near the CCT; a 300 s budget certified 0.001-0.003 s against "
                "a simulated 0.25 s, README). Run it with `symdfl cct CASE --scenario S "
                "--controller C --certified --budget SECONDS`; add `--out PROOF.json` for the "
                "proof file, which `symdfl check-proof PROOF.json` re-verifies with its own code "
                "(cases without loads or classical machines). A region c of 0 means no level was "
                "certified (the reason is in `symdfl cct --certified --json`)."]
    if any(r["certified_cct_s"] is not None and cct.get((r["scenario"], r["controller"]))
           and r["certified_cct_s"] > cct[(r["scenario"], r["controller"])] for r in rows):
        out += ["", "A ratio above 1: the simulated CCT is the bisection's stable end floored to "
                "1 ms, so a tight certified CCT can exceed it by up to 1 ms (soundness is against "
                "the shortest duration the bisection found unstable, `symdfl cct --certified "
                "--json`: `simulated_unstable_s`)."]
    if skipped:
        out += ["", skipped]
    return out
