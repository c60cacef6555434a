"""Robustness study: random operating points, parameters, fault locations and network changes.

Each sample draws (seeded, reproducible):
* a load level: every machine's Pm scaled by U(0.7, 1.3) (the built-in example has no loads,
  so the dispatch is what changes);
* the plant's T'd0 of each machine scaled by U(0.9, 1.1) (the law keeps the nominal values);
* saturation on or off (probability 1/2);
* a scenario of the case and a fault location U(0, 1) on its faulted line;
* with probability 0.3 a network change: one line's reactance scaled by U(0.8, 1.25).
Each sample is simulated with every controller.  The controllers are designed once, for the
nominal case, and never change (as in the paper); the DFL law's set points are the sample's
pre-fault measurements.  Samples whose power flow fails are counted, not simulated.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from .case import Case
from .errors import NetworkError, PowerFlowError


def draw(case: Case, rng: np.random.Generator) -> dict:
    sc = case.scenarios[int(rng.integers(len(case.scenarios)))]
    d = {"scenario": sc.name, "load": float(rng.uniform(0.7, 1.3)),
         "Td0_scale": rng.uniform(0.9, 1.1, case.n).tolist(), "saturation": bool(rng.random() < 0.5),
         "location": float(rng.uniform(0.0, 1.0)), "line_change": None}
    if rng.random() < 0.3:
        ln = case.lines[int(rng.integers(len(case.lines)))]
        d["line_change"] = [ln.name, float(rng.uniform(0.8, 1.25))]
    return d


def sample_case(case: Case, s: dict):
    """(case with the sample's operating point, scenario name)."""
    sc = case.scenario(s["scenario"])
    spec = case.operating_point(sc.operating_point)
    new_spec = replace(spec, name="study", Pm=tuple(p * s["load"] for p in spec.Pm))
    line_x = tuple(sc.line_x)
    if s["line_change"]:
        name, f = s["line_change"]
        base = dict(spec.line_x + sc.line_x).get(name, case.line(name).x)
        line_x = line_x + ((name, base * f),)
    new_sc = replace(sc, name="study", operating_point="study", line_x=line_x,
                     fault=replace(sc.fault, location=s["location"]))
    return replace(case, operating_points=case.operating_points + (new_spec,),
                   scenarios=case.scenarios + (new_sc,)), "study"


def run_sample(case: Case, s: dict, gains: dict[str, np.ndarray]) -> dict:
    from .simulate import simulate
    c, name = sample_case(case, s)
    out = dict(s, results={})
    try:
        for ctl, K in gains.items():
            tr = simulate(c, name, ctl, K=K, Td0_scale=np.array(s["Td0_scale"]),
                          saturation=s["saturation"])
            sm = tr.summary(c)
            st = [v for v in sm["settling_time_s"].values()]
            out["results"][ctl] = {"stable": tr.stable,
                                   "peak_swing_deg": max(sm["max_delta_dev_deg"].values()),
                                   "settling_s": max(st) if tr.stable and None not in st else None}
        out["status"] = "ok"
    except (PowerFlowError, NetworkError) as exc:
        out["status"] = f"skipped: {exc}"
    return out


def _work(args):
    case_arg, samples, gains = args
    from .case import load_case
    case = load_case(case_arg)
    return [run_sample(case, s, gains) for s in samples]


def study(case: Case, case_arg: str | None, *, samples: int, seed: int = 0,
          controllers: list[str] | None = None, workers: int | None = None) -> dict:
    """Draw ``samples`` samples and simulate each with every controller (all cores)."""
    import multiprocessing as mp

    from .simulate import CONTROLLERS, controller_gains
    ctls = controllers or [c for c in CONTROLLERS if not (c == "paper" and case.paper_gains is None)]
    gains = {c: controller_gains(case, c) for c in ctls}          # designed once, nominal case
    rng = np.random.default_rng(seed)
    draws = [draw(case, rng) for _ in range(samples)]
    workers = workers or min(os.cpu_count() or 1, max(1, samples // 20))
    chunks = [draws[k::workers] for k in range(workers)]
    rows: list[dict] = []
    with mp.get_context("fork").Pool(workers) as pool:
        for part in pool.imap_unordered(_work, [(case_arg, ch, gains) for ch in chunks]):
            rows.extend(part)
            print(f"  study: {len(rows)}/{samples} samples", file=sys.stderr, flush=True)
    ok = [r for r in rows if r["status"] == "ok"]
    summary = {"samples": samples, "seed": seed, "simulated": len(ok),
               "skipped": len(rows) - len(ok), "controllers": {}}
    for c in ctls:
        st = np.array([r["results"][c]["stable"] for r in ok])
        peaks = np.array([r["results"][c]["peak_swing_deg"] for r in ok if r["results"][c]["stable"]])
        sett = np.array([r["results"][c]["settling_s"] for r in ok
                         if r["results"][c]["settling_s"] is not None])
        summary["controllers"][c] = {"stable_fraction": float(st.mean()) if st.size else None,
                                     "peak_swing_deg_percentiles": _percentiles(peaks),
                                     "settling_s_percentiles": _percentiles(sett)}
    return {"summary": summary, "rows": rows}


def _percentiles(a: np.ndarray) -> dict | None:
    return {p: float(np.percentile(a, p)) for p in (10, 50, 90)} if a.size else None


def write(result: dict, out: Path) -> list[Path]:
    """study.json, study.md and study.png (distributions per controller)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import md_table
    out.mkdir(parents=True, exist_ok=True)
    jp = out / "study.json"
    jp.write_text(json.dumps(result, indent=1))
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
    pp = out / "study.png"
    fig.savefig(pp, dpi=110)
    plt.close(fig)
    return [jp, mp_, pp]
