"""Stopping campaign runs: Ctrl-C keeps the finished rows and ``--resume`` runs the rest; a hung run times out.

The Ctrl-C campaign runs in a session of its own and the signal goes to its whole process
group, as a terminal's Ctrl-C does (the Dask workers get it too).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from fmu_driver import fresh_env

from orchestration import campaign as cp
from orchestration.output_files import table_partial

ROOT = Path(__file__).resolve().parent.parent
RUNS = 3  # per variant: 6 runs
STOP = 1.0  # s


def _campaign_file(tmp_path: Path, archive: Path) -> Path:
    text = (ROOT / "campaigns" / "example1_seeds.toml").read_text()
    text = text.replace('"../build/ssp/example1_strategy1_disturbed.ssp"', repr(str(archive)).replace("'", '"'))
    text = text.replace('"Allocator=../ssp/', f'"Allocator={ROOT / "ssp"}/')
    f = tmp_path / "seeds.toml"
    f.write_text(text)
    return f


def _cli(*args: str, cwd: Path, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "orchestration.cli", "campaign", "run", *args],
                            cwd=cwd, env=fresh_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kw)


def _status(table: Path) -> str:
    return pq.read_schema(table).metadata[b"microraptor.campaign_status"].decode()


@pytest.mark.fmu
def test_ctrl_c_keeps_the_finished_rows_and_resume_runs_only_the_others(ssp_archives: dict[str, Path],
                                                                        tmp_path: Path) -> None:
    toml = _campaign_file(tmp_path, ssp_archives["example1_strategy1_disturbed"])
    out = tmp_path / "out"
    table = out / "example1_seeds.parquet"
    args = (str(toml), "--runs", str(RUNS), "--stop-time", str(STOP), "--workers", "1", "--output-dir", str(out),
            "--no-progress", "--no-report")
    proc = _cli(*args, cwd=tmp_path, start_new_session=True)
    deadline = time.monotonic() + 600
    while not table_partial(table).exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # the first finished row is written
    assert table_partial(table).exists(), proc.communicate()[1][-3000:]
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-3000:]
    m = re.search(r"interrupted: (\d+) of (\d+) runs finished, kept in (\S+); --resume runs the others", err)
    assert m and m.group(3) == str(table), err[-3000:]
    kept, planned = int(m.group(1)), int(m.group(2))
    assert planned == 2 * RUNS and 1 <= kept < planned
    assert not table_partial(table).exists()
    first = cp.read_table(table)
    assert len(first) == kept and _status(table) == f"interrupted: {kept} of {planned} runs"
    assert all(r["status"] == "ok" for r in first), [r["error"] for r in first]

    proc = _cli(*args, "--resume", cwd=tmp_path)
    printed, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err[-3000:]
    assert f"{planned} runs (0 failed)" in printed, printed
    rows = cp.read_table(table)
    assert [r["run_id"] for r in rows] == list(range(planned)) and _status(table) == "complete"
    again = {r["run_id"]: r for r in rows}
    for r in first:  # the kept rows are the first process's own, not run again (a column of the
        new = again[r["run_id"]]  # other variant's parameters is empty in them)
        assert {k: v for k, v in new.items() if k in r} == r and all(new[k] is None for k in set(new) - set(r))
    assert {r["worker"] for r in rows if r["run_id"] not in {k["run_id"] for k in first}}.isdisjoint(
        {r["worker"] for r in first})


def test_resume_refuses_a_table_of_another_campaign(tmp_path: Path) -> None:
    """A kept row whose specification is not the planned run's is refused, naming the table."""
    camp = cp.load_campaign(ROOT / "campaigns" / "example1_seeds.toml")
    spec = cp.plan(camp, 1)[0]
    other = cp.RunSpec(spec.campaign, spec.run_id, spec.variant, spec.sample, spec.seed + 1, spec.system,
                       spec.parameters, spec.metrics)
    table = tmp_path / f"{camp.name}.parquet"
    cp.write_table([{"run_id": spec.run_id, "status": "ok", "error": "", "spec": other.to_json()}], table)
    with pytest.raises(cp.CampaignError, match=re.escape(f"{table}: run {spec.run_id} is not a run of this campaign")):
        cp.run_campaign(camp, output=tmp_path, runs=1, resume=True, progress=False, report=False)


@pytest.mark.fmu
def test_a_run_that_hangs_times_out_and_the_campaign_goes_on(tmp_path: Path) -> None:
    """The Strict C FMU never returns from its step at 0.2 s in the ``hang`` variant: each such
    run is cancelled after the run timeout, its worker process restarted, its row a timeout;
    the other variant's runs, before and after, complete on the restarted worker."""
    from cfmu import STRICT_CONNECTORS, STRICT_MODES, build_strict_fmu, have_gcc

    from orchestration import ssd_writer as w

    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMUs")
    fmu = build_strict_fmu(tmp_path)
    conns = tuple(w.ConnectorSpec(n, k, t) for n, k, t in STRICT_CONNECTORS)
    spec = w.SystemSpec("hangs", (w.ComponentSpec("S", fmu.name, conns),), (), stop_time=1.0, base_step_size=0.1)
    ssd = w.write_ssd(spec, tmp_path / "hangs.ssd")
    camp = cp.campaign_from_dict({
        "campaign": {"name": "hangs", "system": str(ssd), "runs": 2, "seed": 1, "run_timeout": 5.0},
        "parameters": {"S.at": 0.2},
        "variant": [{"name": "steps", "parameters": {"S.mode": STRICT_MODES["none"]}},
                    {"name": "hangs", "parameters": {"S.mode": STRICT_MODES["hang"]}}],
    }, tmp_path)
    res = cp.run_campaign(camp, output=tmp_path / "out", workers=1, progress=False, report=False)
    by_variant = {v: [r for r in res.rows if r["variant"] == v] for v in ("steps", "hangs")}
    assert [r["status"] for r in by_variant["steps"]] == ["ok", "ok"], [r["error"] for r in res.rows]
    for r in by_variant["hangs"]:
        assert r["status"] == cp.STATUS_TIMEOUT and "no result within the run timeout of 5 s" in r["error"]
        assert r["worker"] and r["worker"] in r["error"]
    assert len(res.failed) == 2 and res.interrupted is None
    assert [r["status"] for r in cp.read_table(res.table)] == [r["status"] for r in res.rows]


def test_a_run_timeout_must_be_a_positive_number_of_seconds(tmp_path: Path) -> None:
    with pytest.raises(cp.CampaignError, match=r"c: run_timeout = -1: expected a positive number of seconds"):
        cp.campaign_from_dict({"campaign": {"name": "c", "system": "s.ssd", "runs": 1, "seed": 1,
                                            "run_timeout": -1}}, tmp_path, "c")
