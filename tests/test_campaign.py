"""Campaigns on Dask: planning and seeds, a 6-run campaign on a local cluster, replay, failed runs, CLI.

The system is two C filter FMUs (``tests/cfmu.py``) in series, ``A -> B``:
fast, and free of the project's Python FMUs; one test runs the built Plant
FMU on the cluster to show that worker processes run Python FMUs run after run.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cfmu import CONNECTORS, build_filter_fmu, have_gcc

from orchestration import campaign as cp
from orchestration import ssd_writer as w
from orchestration.campaign import worker as cw
from orchestration.cli import main
from orchestration.run import simulate
from orchestration.ssp import ParameterValue, load

ROOT = Path(__file__).resolve().parent.parent
H = 0.05
STOP = 1.0
ROUNDOFF = 1e-12
TAU_B = 0.2


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMU")
    d = tmp_path_factory.mktemp("campaign_sys")
    build_filter_fmu(d)
    conns = tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)
    w.write_ssv("b", {"tau": TAU_B}, d / "b.ssv")
    spec = w.SystemSpec("pair", (w.ComponentSpec("A", "Filter.fmu", conns),
                                 w.ComponentSpec("B", "Filter.fmu", conns, "b.ssv")),
                        (w.ConnectionSpec("A", "y", "B", "u"),), stop_time=STOP, base_step_size=H)
    w.write_ssd(spec, d / "SystemStructure.ssd")
    return d


def campaign_dict(system: Path, runs: int = 3, **extra: object) -> dict:
    data = {
        "campaign": {"name": "pair", "system": str(system), "runs": runs, "seed": 1234},
        "parameters": {"A.u": 1.0},
        "variant": [{"name": "slow", "parameters": {"A.tau": 0.5}},
                    {"name": "fast", "parameters": {"A.tau": 0.1}}],
        "dispersion": [
            {"name": "lag", "targets": ["A.tau", "B.tau"], "uniform": [-0.5, 0.5], "mode": "relative"},
            {"name": "forcing", "targets": ["A.amp"], "normal": [0.0, 0.2], "clip": [-0.3, 0.3]},
            {"name": "gain", "targets": ["A.k"], "integers": [1, 3]},
        ],
        "metrics": {
            "tracking_actual": ["B.y"], "tracking_reference": ["A.y"],
            "peaks": {"y": "B.y"},
            "saturation": {"thr": {"signal": "A.y", "high": "A.thr", "side": "high"},
                           "odd": {"signal": "A.n", "bit": 0}},
            "solver_status": ["A.above"], "solver_ok": [0],
        },
    }
    data.update(extra)
    return data


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    cluster = cp.local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_plan_records_seeded_reproducible_draws_shared_by_variants(system: Path) -> None:
    camp = cp.campaign_from_dict(campaign_dict(system, runs=4))
    specs = cp.plan(camp)
    assert [s.run_id for s in specs] == list(range(8))
    assert specs == cp.plan(camp)  # the same seed gives the same runs
    slow, fast = specs[:4], specs[4:]
    for a, b in zip(slow, fast, strict=True):
        pa, pb = dict(a.parameters), dict(b.parameters)
        assert a.seed == b.seed == cp.run_seed(1234, a.sample)
        # common random numbers: the same relative draw on each variant's nominal value
        assert pa["A.tau"] / 0.5 == pytest.approx(pb["A.tau"] / 0.1, rel=ROUNDOFF)
        assert pa["B.tau"] == pb["B.tau"] and pa["A.amp"] == pb["A.amp"] and pa["A.k"] == pb["A.k"]
        # one draw per dispersion, applied to every target on its own nominal (B.tau from the SSV)
        assert pa["A.tau"] / 0.5 == pytest.approx(pa["B.tau"] / TAU_B, rel=ROUNDOFF)
        assert 0.5 * 0.5 <= pa["A.tau"] <= 0.5 * 1.5
        assert -0.3 <= pa["A.amp"] <= 0.3 and pa["A.k"] in (1, 2, 3)
    assert len({dict(s.parameters)["A.tau"] for s in slow}) == 4  # the samples differ
    # reordering (or adding) dispersions leaves every other dispersion's draws unchanged
    data = campaign_dict(system, runs=4)
    data["dispersion"] = [data["dispersion"][2], data["dispersion"][0],
                          {"name": "threshold", "targets": ["A.thr"], "uniform": [0.4, 0.6]}]
    other = cp.plan(cp.campaign_from_dict(data))
    for a, b in zip(specs, other, strict=True):
        pa, pb = dict(a.parameters), dict(b.parameters)
        assert (pa["A.tau"], pa["B.tau"], pa["A.k"]) == (pb["A.tau"], pb["B.tau"], pb["A.k"])
    assert all(cp.RunSpec.from_json(s.to_json()) == s for s in specs)


def test_variant_ssv_files_give_nominal_values_and_are_bound_first(system: Path, tmp_path: Path) -> None:
    w.write_ssv("v", {"tau": 0.3, "thr": 0.7}, tmp_path / "v.ssv")
    data = campaign_dict(system, runs=2)
    data["variant"] = [{"name": "file", "ssv": [f"A={tmp_path / 'v.ssv'}"], "parameters": {"A.thr": 0.8}}]
    camp = cp.campaign_from_dict(data)
    for s in cp.plan(camp):
        own, ssv = dict(s.parameters), dict(s.ssv_parameters)
        ratio = cp.plan(cp.campaign_from_dict(campaign_dict(system, runs=2)))[s.sample].parameters
        assert own["A.tau"] / 0.3 == pytest.approx(dict(ratio)["A.tau"] / 0.5, rel=ROUNDOFF)  # SSV nominal
        assert own["A.thr"] == 0.8 and "A.thr" not in ssv and "A.tau" not in ssv  # each name bound once
        assert cp.RunSpec.from_json(s.to_json()) == s
    data["variant"][0]["ssv"] = [f"C={tmp_path / 'v.ssv'}"]
    with pytest.raises(cp.CampaignError, match="no element 'C'"):
        cp.plan(cp.campaign_from_dict(data))


def test_plan_refuses_what_the_system_does_not_have(system: Path) -> None:
    bad = campaign_dict(system)
    bad["parameters"] = {"A.mass": 1.0}
    with pytest.raises(cp.CampaignError, match="A.mass"):
        cp.plan(cp.campaign_from_dict(bad))
    bad = campaign_dict(system)
    bad["dispersion"] = [{"name": "k", "targets": ["A.k"], "uniform": [-0.1, 0.1], "mode": "relative"}]
    with pytest.raises(cp.CampaignError, match="Integer"):
        cp.plan(cp.campaign_from_dict(bad))
    bad = campaign_dict(system)
    bad["metrics"]["peaks"] = {"z": "C.y"}
    with pytest.raises(cp.CampaignError, match="C.y"):
        cp.plan(cp.campaign_from_dict(bad))
    with pytest.raises(cp.CampaignError, match="exactly one"):
        cp.campaign_from_dict(campaign_dict(system, dispersion=[{"name": "x", "targets": ["A.tau"]}]))


def test_six_run_campaign_on_a_local_cluster_and_replay(system: Path, client, tmp_path: Path) -> None:
    camp = cp.campaign_from_dict(campaign_dict(system, runs=3))
    specs = cp.plan(camp)
    res = cp.run_campaign(camp, client=client, output=tmp_path, progress=False)
    assert res.workers == 2
    rows = cp.read_table(res.table)
    assert len(rows) == 6 and [r["run_id"] for r in rows] == list(range(6))
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows), [r["error"] for r in rows]
    assert all(r["worker"] and not r["worker"].endswith(f":{os.getpid()}") for r in rows)  # in the workers
    for r, s in zip(rows, specs, strict=True):
        assert (r["variant"], r["sample"], r["seed"]) == (s.variant, s.sample, s.seed)
        for name, value in s.parameters:  # every parameter value set is recorded
            assert r[name] == value
        assert r["steps"] == round(STOP / H) and r["sim_time"] == pytest.approx(STOP, rel=ROUNDOFF)
        assert r["wall_time"] > 0
    # the metrics agree with a direct run of the same parameters, computed here by hand
    r = rows[4]
    structure = load(system).with_parameters(ParameterValue(n, "auto", v, None, "test")
                                             for n, v in cp.RunSpec.from_json(r["spec"]).parameters)
    res_direct = simulate(structure, progress=False).result
    e = np.abs(res_direct["B.y"] - res_direct["A.y"])
    assert r["track_rms"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=ROUNDOFF)
    assert r["track_max"] == pytest.approx(np.max(e), rel=ROUNDOFF)
    assert r["peak_y"] == pytest.approx(np.max(np.abs(res_direct["B.y"])), rel=ROUNDOFF)
    thr = r["A.thr"] if "A.thr" in r else 0.5  # the FMU's start value
    above = res_direct["A.y"] >= thr - 1e-6 * 1.0
    assert r["sat_thr"] == pytest.approx(H * np.sum(above[:-1]), rel=ROUNDOFF, abs=ROUNDOFF)
    assert r["sat_odd"] == pytest.approx(H * np.sum(res_direct["A.n"][:-1] % 2), rel=ROUNDOFF)
    assert r["solver_failures"] == np.sum(res_direct["A.above"])
    # the fast variant's B lags its (faster) input more: pairwise, every sample
    for k in range(3):
        assert rows[3 + k]["track_max"] > rows[k]["track_max"]
    # replaying one row alone reproduces its metrics exactly
    again = cp.replay(res.table, 4)
    assert cp.same_metrics(r, again) == []
    for c in camp.metrics.columns():
        assert again[c] == r[c]
    report = res.report.read_text()
    assert "slow" in report and "fast" in report and "Paired comparison" in report
    assert (tmp_path / "pair_tracking.png").stat().st_size > 0
    assert (tmp_path / "pair_saturation.png").stat().st_size > 0


def test_a_failing_run_is_a_row_with_its_error(system: Path, client, tmp_path: Path) -> None:
    data = campaign_dict(system, runs=4)
    data["variant"] = [{"name": "nominal"}]
    data["dispersion"].append({"name": "fault", "targets": ["A.fail_at"], "sweep": [-1.0, -1.0, 0.5, -1.0]})
    camp = cp.campaign_from_dict(data)
    res = cp.run_campaign(camp, client=client, output=tmp_path, progress=False)
    rows = cp.read_table(res.table)
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "ok"]
    bad = rows[2]
    assert "Component 'A': fmi2DoStep returned Error" in bad["error"] and "t = 0.5 s" in bad["error"]
    assert bad["sim_time"] == pytest.approx(0.5, rel=ROUNDOFF)  # steps up to the fault, and their metrics
    assert math.isfinite(bad["track_rms"])
    for r in (rows[0], rows[1], rows[3]):
        assert math.isfinite(r["track_rms"]) and r["sim_time"] == pytest.approx(STOP, rel=ROUNDOFF)
    assert "Failed runs" in res.report.read_text() and "fmi2DoStep returned Error" in res.report.read_text()
    # a run the task never returned (a worker that died) is a row too
    lost = cp.failed_row(cp.plan(camp)[0], RuntimeError("worker died"))
    assert lost["status"] == "failed" and lost["error"] == "RuntimeError: worker died"


def build_crashing_fmu(out_dir: Path) -> Path:
    """The Filter FMU, except that ``fail_at`` makes ``fmi2DoStep`` abort the process (a crashing FMU)."""
    import zipfile

    import cfmu

    ident, guid = "Crasher", "{8c4e810f-3df3-4a00-8276-176fa3c9f0ff}"
    source = cfmu.C_SOURCE.replace("say(m, fmi2Error, msg); return fmi2Error; }", "abort(); }")
    assert source != cfmu.C_SOURCE
    work = out_dir / "_crasher"
    (work / "binaries" / "linux64").mkdir(parents=True)
    (work / "model.c").write_text(source)
    lib = work / "binaries" / "linux64" / f"{ident}.so"
    headers = Path(cfmu.fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", f'-DMODEL_GUID="{guid}"', f"-I{headers}",
                    str(work / "model.c"), "-o", str(lib), "-lm"], check=True, capture_output=True)
    fmu = out_dir / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", cfmu.MODEL_DESCRIPTION.format(ident=ident, guid=guid))
        zf.write(lib, f"binaries/linux64/{ident}.so")
    return fmu


def test_a_run_that_kills_its_worker_is_a_row_with_its_error(tmp_path: Path, client) -> None:
    build_crashing_fmu(tmp_path)
    conns = tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)
    w.write_ssd(w.SystemSpec("crash", (w.ComponentSpec("A", "Crasher.fmu", conns),), (), stop_time=STOP,
                             base_step_size=H), tmp_path / "crash.ssd")
    data = {"campaign": {"name": "crash", "system": str(tmp_path / "crash.ssd"), "runs": 3, "seed": 5},
            "parameters": {"A.u": 1.0},
            "dispersion": [{"name": "fault", "targets": ["A.fail_at"], "sweep": [-1.0, 0.2, -1.0]}],
            "metrics": {"peaks": {"y": "A.y"}}}
    before = set(client.run(cw._cache_dir).values())  # every worker's FMU folder, made now
    res = cp.run_campaign(cp.campaign_from_dict(data), client=client, progress=False)
    assert [r["status"] for r in res.rows] == ["ok", "failed", "ok"]
    assert "KilledWorker" in res.rows[1]["error"] and math.isnan(res.rows[1]["peak_y"])
    assert res.rows[0]["peak_y"] == pytest.approx(1.0 - math.exp(-STOP / 0.5), rel=ROUNDOFF)  # tau = 0.5
    client.wait_for_workers(2, timeout=60)  # the nannies restart the workers the crash took
    # the killed worker could not remove its FMU folder; the next worker to start removes it
    after = set(client.run(cw._cache_dir).values())
    killed = before - after
    assert killed and after and all(Path(d).is_dir() for d in after)
    assert not any(Path(d).exists() for d in killed), killed  # the killed worker's folder is swept


@pytest.mark.skipif(os.name != "posix", reason="process liveness is read on POSIX only")
def test_stale_worker_folders_are_swept_live_ones_kept(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    host = cw._host_tag()
    gone = tmp_path / f"{cw._CACHE_PREFIX}{host}_{int(dead.stdout)}_abc"
    live = tmp_path / f"{cw._CACHE_PREFIX}{cw._cache_tag()}def"
    elsewhere = tmp_path / f"{cw._CACHE_PREFIX}{'0' * 8 if host != '0' * 8 else '1' * 8}_{int(dead.stdout)}_ghi"
    other = tmp_path / f"{cw._CACHE_PREFIX}notapid"
    for d in (gone, live, elsewhere, other):
        (d / "binaries").mkdir(parents=True)
    assert cw._sweep_stale_cache_dirs(str(tmp_path)) == [str(gone)]
    assert not gone.exists() and live.is_dir() and elsewhere.is_dir() and other.is_dir()


def test_campaign_on_an_existing_cluster_by_scheduler_address(system: Path, client) -> None:
    camp = cp.campaign_from_dict(campaign_dict(system, runs=1))
    res = cp.run_campaign(camp, scheduler=client.scheduler.address, progress=False)
    assert [r["status"] for r in res.rows] == ["ok", "ok"] and res.table is None and res.workers == 2
    assert client.submit(sum, [1, 2]).result() == 3  # the cluster is not ours to close: still up


def test_command_line_run_and_replay(system: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    text = [f'[campaign]\nname = "pair"\nsystem = "{system.as_posix()}"\nruns = 1\nseed = 7\n',
            '[parameters]\n"A.u" = 1.0\n',
            '[[dispersion]]\nname = "lag"\ntargets = ["B.tau"]\nuniform = [-0.2, 0.2]\nmode = "relative"\n',
            '[metrics]\ntracking_actual = ["B.y"]\ntracking_reference = ["A.y"]\n']
    f = tmp_path / "c.toml"
    f.write_text("\n".join(text))
    out = tmp_path / "out"
    code = main(["campaign", "run", str(f), "--workers", "1", "--output-dir", str(out), "--no-progress",
                 "--stop-time", "0.5"])
    text_out, err = capsys.readouterr()
    assert code == 0, err
    assert "1 runs (0 failed)" in text_out and (out / "pair.parquet").is_file()
    assert cp.read_table(out / "pair.parquet")[0]["sim_time"] == pytest.approx(0.5, rel=ROUNDOFF)
    assert main(["campaign", "replay", str(out / "pair.parquet"), "0"]) == 0
    assert "identical metrics" in capsys.readouterr().out
    assert main(["campaign", "run", str(tmp_path / "missing.toml")]) == 1
    assert "missing.toml" in capsys.readouterr().err


@pytest.mark.fmu
def test_plant_fmu_runs_on_worker_processes_run_after_run(tmp_path: Path, built_fmus: dict[str, Path],
                                                          client) -> None:
    """Python FMUs: each worker runs several runs of one FMU, and a fresh process replays one exactly."""
    (tmp_path / "Plant.fmu").write_bytes(built_fmus["Plant"].read_bytes())
    plant = next(c for c in w.closed_loop_components({n: f"{n}.fmu" for n in w.CLOSED_LOOP_ORDER})
                 if c.name == "Plant")
    w.write_ssd(w.SystemSpec("plant", (plant,), (), stop_time=0.2, base_step_size=0.01), tmp_path / "p.ssd")
    data = {
        "campaign": {"name": "plant", "system": str(tmp_path / "p.ssd"), "runs": 4, "seed": 3},
        "parameters": {"Plant.trim_initial": False},
        "dispersion": [{"name": "mass", "targets": ["Plant.mass.m"], "uniform": [-0.1, 0.1],
                        "mode": "relative"}],
        "metrics": {"peaks": {"vz": "Plant.vz"}},
    }
    camp = cp.campaign_from_dict(data)
    res = cp.run_campaign(camp, client=client, output=tmp_path / "out", progress=False, report=False)
    rows = cp.read_table(res.table)
    assert [r["status"] for r in rows] == ["ok"] * 4, [r["error"] for r in rows]
    assert len({r["worker"] for r in rows}) <= 2 < len(rows)  # some worker ran the FMU more than once
    # untrimmed, the commands are the FMU's cruise trim for 5 kg: a lighter plant sinks less
    by_mass = sorted(rows, key=lambda r: r["Plant.mass.m"])
    peaks = [r["peak_vz"] for r in by_mass]
    assert peaks == sorted(peaks)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "orchestration.cli", "campaign", "replay", str(res.table), "2"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr + p.stdout
    assert "identical metrics" in p.stdout


def _shipped_on_built_fmus(name: str, tmp_path: Path, built_fmus: dict[str, Path]) -> cp.Campaign:
    """The shipped campaign ``campaigns/<name>`` with its system replaced by the four built FMUs."""
    import dataclasses

    for n in w.CLOSED_LOOP_ORDER:
        (tmp_path / f"{n}.fmu").write_bytes(built_fmus[n].read_bytes())
    w.write_ssd(w.closed_loop_ssd("example1", {n: f"{n}.fmu" for n in w.CLOSED_LOOP_ORDER}),
                tmp_path / "example1.ssd")
    shipped = cp.load_campaign(ROOT / "campaigns" / name)
    assert [v.name for v in shipped.variants] == ["strategy1", "strategy2"]
    return dataclasses.replace(shipped, system=str(tmp_path / "example1.ssd"))


@pytest.mark.fmu
def test_shipped_campaign_fits_the_closed_loop_fmus(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """Every parameter, SSV value and signal the shipped campaign names exists in the four FMUs."""
    camp = _shipped_on_built_fmus("example1_strategies.toml", tmp_path, built_fmus)
    specs = cp.plan(camp, runs=2)
    assert len(specs) == 4 and all(s.ssv_parameters for s in specs)  # the strategy SSV files are bound
    s1, s2 = dict(specs[0].ssv_parameters), dict(specs[2].ssv_parameters)
    assert s1.keys() == s2.keys() and s1 != s2  # the two strategies differ in their weights
    p0, p2 = dict(specs[0].parameters), dict(specs[2].parameters)
    assert p0["Plant.mass.m"] == p2["Plant.mass.m"] and p0["Scenario.seed"] == p2["Scenario.seed"]
    assert 0.9 * 5.0 <= p0["Plant.mass.m"] <= 1.1 * 5.0
    assert p2["Scenario.fan_schedule"] is True and "Scenario.fan_schedule" not in p0


@pytest.mark.fmu
def test_shipped_seed_campaign_varies_only_the_disturbance_draw(tmp_path: Path, built_fmus: dict[str, Path]) -> None:
    """campaigns/example1_seeds.toml: nominal vehicle, both strategies, the same draw for both."""
    specs = cp.plan(_shipped_on_built_fmus("example1_seeds.toml", tmp_path, built_fmus), runs=3)
    assert len(specs) == 6
    seeds = [dict(s.parameters)["Scenario.seed"] for s in specs]
    assert seeds[:3] == seeds[3:] and len(set(seeds[:3])) == 3  # common draws, all different
    assert all("Plant.mass.m" not in dict(s.parameters) for s in specs)  # the vehicle is nominal
    assert all(dict(s.parameters)["Scenario.disturbance_on"] is True for s in specs)
