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

from dataclasses import replace

import numpy as np

from ..data.types import Case
from ..control.controllers import applicable_controllers, check_controller, controller_gains
from ..errors import NetworkError, PowerFlowError
from ..parallel import default_workers, run_batch
from ..sim.simulate import simulate
from .cct import warm_up


def draw(case: Case, rng: np.random.Generator) -> dict:
    """One sample (module docstring), drawn from ``rng``.

    Parameters
    ----------
    case : Case
        The nominal case.
    rng : numpy.random.Generator
        The seeded generator.

    Returns
    -------
    dict
    """
    sc = case.scenarios[int(rng.integers(len(case.scenarios)))]
    d = {"scenario": sc.name, "load": float(rng.uniform(0.7, 1.3)),
         "Td0_scale": rng.uniform(0.9, 1.1, case.n).tolist(), "saturation": bool(rng.random() < 0.5),
         "location": float(rng.uniform(0.0, 1.0)), "line_change": None}
    if rng.random() < 0.3:
        ln = case.lines[int(rng.integers(len(case.lines)))]
        d["line_change"] = [ln.name, float(rng.uniform(0.8, 1.25))]
    return d


def sample_case(case: Case, s: dict):
    """(case with the sample's operating point, scenario name).

    Parameters
    ----------
    case : Case
        The nominal case.
    s : dict
        A sample of :func:`draw`.

    Returns
    -------
    (Case, str)
    """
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
    """Simulate one sample with every controller (gains designed for the nominal case).

    Parameters
    ----------
    case : Case
        The nominal case.
    s : dict
        A sample of :func:`draw`.
    gains : dict
        K per controller.

    Returns
    -------
    dict
        The sample with ``status`` and per-controller ``results``.
    """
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


def _study_job(case: Case, job) -> list[dict]:
    samples, gains = job
    return [run_sample(case, s, gains) for s in samples]


def study(case: Case, *, samples: int, seed: int = 0, controllers: list[str] | None = None,
          workers: int | None = None, progress=None, scheduler: str | None = None) -> dict:
    """Draw ``samples`` samples and simulate each with every controller (all cores).

    Parameters
    ----------
    case : Case
        The nominal case (sent to the workers).
    samples : int
        How many samples.
    seed : int
        The generator's seed (the draw is reproducible).
    controllers : list of str, optional
        Default every controller the case supports.
    workers : int, optional
        Worker processes.
    progress : callable, optional
        ``progress(done_samples, total_samples)``.
    scheduler : str, optional
        A Dask scheduler's address: the ``workers`` chunks run on its workers
        (``symdfl[dask]``); the rows are the same as a local run's.

    Returns
    -------
    dict
        ``{"summary", "rows"}``; the summary says where it ran (``backend``, ``where``).
    """
    ctls = controllers or applicable_controllers(case)
    for c in ctls:
        check_controller(c)
    gains = {c: controller_gains(case, c) for c in ctls}          # designed once, nominal case
    rng = np.random.default_rng(seed)
    draws = [draw(case, rng) for _ in range(samples)]
    workers = workers or default_workers(max(1, samples // 20))
    chunks = [draws[k::workers] for k in range(workers)]
    rows: list[dict] = []

    def done(_k, _total, part):
        rows.extend(part)
        if progress:
            progress(len(rows), samples)
    b = run_batch(_study_job, case, [(ch, gains) for ch in chunks], workers=workers,
                  progress=done, scheduler=scheduler, warm_up=(warm_up, tuple(ctls)))
    ok = [r for r in rows if r["status"] == "ok"]
    summary = {"samples": samples, "seed": seed, "simulated": len(ok),
               "skipped": len(rows) - len(ok), "controllers": {}, "backend": b.backend,
               "where": b.where}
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
