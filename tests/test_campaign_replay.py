"""Every row of a campaign replays bit for bit in a fresh process, whatever its worker ran first.

The campaign is the shipped seed campaign (both weight strategies, the disturbance seed
dispersed) on the closed-loop archive built for this session, cut to 0.5 s, three runs per
strategy on two worker processes: each worker runs several runs one after another.

A run's result depends on the BLAS thread count of the process that runs it: SciPy's SLSQP
(the plant's initial trim, the allocator's stage-2 rescue) gives other last bits with another
OpenBLAS thread count, and Dask's workers run one thread each where a shell runs one per CPU.
So each row records its thread settings, back ends and versions, and the replay runs in a
fresh process with the row's settings (``strict``: refusing any difference it cannot remove).
The wall-clock columns (``wall_time``, metrics of ``*_solve_time`` signals) are not compared.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from orchestration import campaign as cp

ROOT = Path(__file__).resolve().parent.parent
STOP = 0.5  # s: the trim and the first half second of both strategies


def _bits(x: object) -> object:
    return "nan" if isinstance(x, float) and math.isnan(x) else float(x).hex() if isinstance(x, float) else x


@pytest.mark.fmu
def test_every_row_of_a_two_worker_campaign_replays_bit_for_bit(ssp_archives: dict[str, Path],
                                                                tmp_path: Path) -> None:
    camp = dataclasses.replace(cp.load_campaign(ROOT / "campaigns" / "example1_seeds.toml"),
                               system=str(ssp_archives["example1_strategy1_disturbed"]), stop_time=STOP)
    before = {k: os.environ.get(k) for k in cp.NANNY_ENVIRONMENT}
    res = cp.run_campaign(camp, workers=2, runs=3, output=tmp_path, progress=False, report=False)
    # this process's environment is as it was (a child started after the campaign must not
    # inherit what the nannies set before they spawned the workers)
    assert {k: os.environ.get(k) for k in cp.NANNY_ENVIRONMENT} == before
    rows = cp.read_table(res.table)
    assert [r["status"] for r in rows] == ["ok"] * 6, [r["error"] for r in rows]
    workers = [r["worker"] for r in rows]
    assert max(workers.count(w) for w in workers) > 1  # a worker ran runs one after another
    for r in rows:  # what the result depends on, as the worker saw it
        env = cp.recorded_environment(r)
        assert env is not None and set(env["environ"]) == set(cp.REPLAY_ENVIRONMENT)
        # the workers ran with this process's thread settings, not Dask's one thread each
        assert {k: env["environ"][k] for k in cp.THREAD_ENVIRONMENT} == {k: before[k] for k in cp.THREAD_ENVIRONMENT}
        assert set(env["versions"]) == set(cp.VERSIONED_PACKAGES) and all(env["versions"].values())
        assert set(env["backends"]) == {"Scenario", "Controller", "Allocator", "Plant"}
        if os.path.exists("/proc/self/maps"):  # the loaded libraries are read on Linux
            assert env["backends"]["Plant"] == env["backends"]["Allocator"] == "compiled", r["backends"]
            assert env["blas_threads"], "no BLAS library seen in the worker"
        assert "Plant compiled" in r["backends"] or "Plant interpreted" in r["backends"]
        assert "numpy" in r["versions"] and ("OPENBLAS_NUM_THREADS" in r["threads"] or "no thread" in r["threads"])

    with ThreadPoolExecutor(max_workers=2) as pool:  # each replay is a process of its own
        again = list(pool.map(lambda r: cp.replay(r, strict=True), rows))
    clock = set(cp.wall_clock_columns(camp.metrics))
    assert "wall_time" in clock and not clock & set(camp.metrics.columns())
    for r, new in zip(rows, again, strict=True):
        assert new["worker"] not in set(workers) and not new["worker"].endswith(f":{os.getpid()}")
        assert new["replay_differences"] == "", new["replay_differences"]
        assert cp.same_metrics(r, new) == [], (r["run_id"], cp.same_metrics(r, new))
        for c in ("steps", *camp.metrics.columns()):  # bit for bit
            assert _bits(new[c]) == _bits(r[c]), (r["run_id"], c, r[c], new[c])


def _row(environment: dict | None) -> dict:
    spec = cp.RunSpec("c", 0, "v", 0, 1, "/nonexistent/system.ssp", (), cp.Metrics())
    return {"run_id": 0, "spec": spec.to_json(),
            "environment": "" if environment is None else json.dumps(environment)}


def test_replay_refuses_an_environment_it_cannot_reproduce() -> None:
    """Strict: another version, or no record at all, is refused before anything runs."""
    here = cp.run_environment()
    other = dict(here, versions={**here["versions"], "numpy": "0.0.1"})
    with pytest.raises(cp.CampaignError, match="version of numpy: 0.0.1 in the run"):
        cp.replay(_row(other), strict=True)
    with pytest.raises(cp.CampaignError, match="records no environment"):
        cp.replay(_row(None), strict=True)
    # in this process, a thread variable the run had otherwise cannot be changed any more
    var = "OPENBLAS_NUM_THREADS"
    other = dict(here, environ={**here["environ"], var: "7" if os.environ.get(var) != "7" else "8"})
    with pytest.raises(cp.CampaignError, match=f"{var}: [78] in the run"):
        cp.replay(_row(other), strict=True, fresh_process=False)
    assert cp.environment_differences(here, cp.run_environment()) == []
    # the master's own sources are part of what a row depends on
    assert cp.environment_differences({"code": {"orchestration": "a1"}}, {"code": {"orchestration": "b2"}}) == [
        "sources of orchestration: a1 in the run, b2 here"]


def test_wall_clock_metrics_are_not_compared() -> None:
    m = cp.Metrics(peaks=(("t2", "Allocator.stage2_solve_time"), ("alpha", "Plant.alpha")))
    assert set(cp.wall_clock_columns(m)) == {"wall_time", "worker_rss_mib", "peak_t2"}
    spec = cp.RunSpec("c", 0, "v", 0, 1, "s.ssp", (), m).to_json()
    a = {"spec": spec, "status": "ok", "error": "", "steps": 5, "sim_time": 1.0, "track_rms": math.nan,
         "track_max": math.nan, "peak_t2": 1e-3, "peak_alpha": 0.1, "solver_failures": 0.0, "wall_time": 2.0}
    assert cp.same_metrics(a, dict(a, peak_t2=2e-3, wall_time=3.0, worker_rss_mib=300.0)) == []
    assert cp.same_metrics(a, dict(a, peak_alpha=math.nextafter(0.1, 1.0))) == ["peak_alpha"]
