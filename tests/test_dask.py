"""Batches on Dask distributed (issue 17): a 2-worker LocalCluster gives the same results as
local processes, each row names its backend and worker, and a bad scheduler is one line."""

import json
import os
import subprocess
import sys

import pytest

distributed = pytest.importorskip("distributed")

from symdfl.analysis.cct import batch  # noqa: E402
from symdfl.analysis.study import study  # noqa: E402
from symdfl.errors import DataError, SolverError  # noqa: E402

PLACE = {"backend", "worker"}


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as c:   # a free port (None meant 8787)
        yield c


def test_cct_batch_on_dask_equals_the_local_run(case, cluster):
    """Two scenarios x two controllers: every field but where it ran is identical."""
    names = ["case1", "case2"]
    local = batch(case, ["paper", "none"], scenarios=names, workers=2)
    remote = batch(case, ["paper", "none"], scenarios=names, scheduler=cluster.scheduler_address)
    assert [{k: v for k, v in r.items() if k not in PLACE} for r in remote] == \
           [{k: v for k, v in r.items() if k not in PLACE} for r in local]
    assert {r["backend"] for r in local} == {"local"} and {r["backend"] for r in remote} == {"dask"}
    with distributed.Client(cluster) as client:
        pids = {str(p) for p in client.run(os.getpid).values()}
    assert {r["worker"].rsplit(":", 1)[1] for r in remote} <= pids       # ran on those workers
    assert str(os.getpid()) not in pids


def test_study_on_dask_equals_the_local_run(case, cluster):
    local = study(case, samples=6, seed=3, controllers=["paper"], workers=2)
    remote = study(case, samples=6, seed=3, controllers=["paper"], workers=2,
                   scheduler=cluster.scheduler_address)
    assert remote["rows"] == local["rows"]
    assert remote["summary"]["backend"] == "dask" and local["summary"]["backend"] == "local"
    assert remote["summary"]["where"] == f"Dask scheduler {cluster.scheduler_address}"
    drop = {"backend", "where"}
    assert {k: v for k, v in remote["summary"].items() if k not in drop} == \
           {k: v for k, v in local["summary"].items() if k not in drop}


def test_certified_pieces_on_dask_equal_the_local_run(case, cluster):
    """The DFL tube's pieces (one round of two) on the cluster prove the same durations with the
    same boxes as on local processes."""
    from symdfl.analysis.certified import certified_cct
    kw = {"budget_s": 1.0, "piece_s": 1e-4, "pieces": 2}
    local = certified_cct(case, "case1", "paper", **kw)
    remote = certified_cct(case, "case1", "paper", scheduler=cluster.scheduler_address, **kw)
    for key in ("proved_range_s", "covered_s", "boxes", "certified_cct_s", "reason"):
        assert remote[key] == local[key], key


def test_unreachable_scheduler_is_a_solver_error(case):
    with pytest.raises(SolverError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        batch(case, ["paper"], scenarios=["case1"], scheduler="tcp://127.0.0.1:9")


def test_missing_distributed_is_named(case, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)          # import fails
    with pytest.raises(DataError, match=r"symdfl\[dask\]"):
        batch(case, ["paper"], scenarios=["case1"], scheduler="tcp://127.0.0.1:9")


def test_cli_cct_all_on_dask_says_where_it_ran(case, cluster):
    env_cmd = [sys.executable, "-m", "symdfl.cli", "cct", "--all", "--controllers", "none",
               "--scheduler", cluster.scheduler_address, "--json"]
    p = subprocess.run(env_cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["ran_on"]["backend"] == "dask" and len(out["cct"]) == len(case.scenarios)
    assert f"ran on: Dask scheduler {cluster.scheduler_address} (dask;" in p.stderr
