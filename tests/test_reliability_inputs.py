"""Inputs built to break the tool: each refused in one line, or run safely, within the bounds the harness sets.

Every case runs the command line in a child process whose address space, largest
file and time are limited (:mod:`bounded`); a case that would unpack a bomb,
read a device or build a billion runs would hit those limits instead of the
refusal it asserts.  What a standard says must happen is cited where it applies.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bounded import Bounds, GiB, MiB, cli, declare_size, files_under, one_error_line, python, rezip
from fmu_driver import fresh_env

from orchestration.results import read_csv
from orchestration.ssp import quote_name

REFUSAL = Bounds(memory=GiB, file_size=4 * MiB, seconds=120)
"""A refusal before anything runs: little memory, no file of any size, and soon."""
RUN = Bounds(memory=4 * GiB, file_size=64 * MiB, seconds=300)
"""A short run of the paper's FMUs (CasADi and the allocator's solvers among them)."""

ROOT = Path(__file__).resolve().parents[1]


def _ssd(elements: str, connections: str = "", stop: float = 0.03) -> str:
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="hostile">
  <ssd:System name="S"><ssd:Elements>{elements}</ssd:Elements>
    {f"<ssd:Connections>{connections}</ssd:Connections>" if connections else ""}</ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{stop}"/>
</ssd:SystemStructureDescription>
"""


def _component(name: str, source: str, inner: str = "") -> str:
    escaped = name.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;")
    return f'<ssd:Component name="{escaped}" source="{source}">{inner}</ssd:Component>'


def _left_empty(tmp: Path) -> None:
    """Nothing of the run is left in its temporary folder."""
    assert files_under(tmp) == [], files_under(tmp)[:5]


# --------------------------------------------------------------------------- 1. bounded extraction
@pytest.fixture
def scenario_ssp(ssp_archives: dict[str, Path]) -> Path:
    return ssp_archives["example1_strategy1"]


def _with_scenario(ssp: Path, folder: Path, fmu: Path) -> Path:
    return rezip(ssp, folder / "hostile.ssp", replace={"resources/Scenario.fmu": fmu.read_bytes()})


def test_an_fmu_that_inflates_to_6_gib_inside_an_ssp_is_refused_before_a_byte_is_unpacked(
        scenario_ssp: Path, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    bomb = rezip(built_fmus["Scenario"], tmp_path / "Scenario.fmu", add=[("resources/pad.bin", b"\0" * 4096)])
    declare_size(bomb, "resources/pad.bin", 6 * GiB - 1 if 6 * GiB < 2**32 else 2**32 - 1)
    ssp = _with_scenario(scenario_ssp, tmp_path, bomb)
    proc = cli(["run", str(ssp), "--stop-time", "0.02", "--output-file", "r.csv", "--no-progress"], tmp_path,
               RUN)
    line = one_error_line(proc)
    assert "Component 'Scenario'" in line and "Scenario.fmu" in line, line
    assert "unpacks to more than 2147483648 bytes" in line and "--max-unpacked" in line, line
    _left_empty(tmp_path / "tmp")
    assert not (tmp_path / "r.csv").exists()


def test_a_member_compressed_beyond_200_to_1_is_refused_and_the_option_raises_the_limit(
        scenario_ssp: Path, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    padded = rezip(built_fmus["Scenario"], tmp_path / "Scenario.fmu", add=[("resources/pad.bin", b"\0" * 20 * MiB)])
    ssp = _with_scenario(scenario_ssp, tmp_path, padded)
    args = ["run", str(ssp), "--stop-time", "0.02", "--output-file", "r.csv", "--no-progress", "--quiet"]
    line = one_error_line(cli(args, tmp_path, RUN))
    assert "member 'resources/pad.bin' unpacks to 20971520 bytes" in line and "200:1" in line, line
    assert "--max-ratio" in line
    raised = cli(["--max-ratio", "5000", *args], tmp_path, RUN)
    assert raised.returncode == 0, raised.stderr[-3000:]
    assert len(read_csv(tmp_path / "r.csv")) == 3


def test_a_member_that_inflates_past_its_header_stops_at_the_declared_size(
        scenario_ssp: Path, built_fmus: dict[str, Path], tmp_path: Path) -> None:
    liar = rezip(built_fmus["Scenario"], tmp_path / "Scenario.fmu", add=[("resources/pad.bin", b"\0" * 20 * MiB)])
    declare_size(liar, "resources/pad.bin", 1000)
    ssp = _with_scenario(scenario_ssp, tmp_path, liar)
    # a file limit of 4 MiB: unpacking the 20 MiB the member really holds would fail differently
    bounds = Bounds(memory=4 * GiB, file_size=4 * MiB, seconds=300)
    line = one_error_line(cli(["run", str(ssp), "--output-file", "r.csv", "--no-progress"], tmp_path, bounds))
    assert "Component 'Scenario'" in line and "'resources/pad.bin'" in line, line
    assert "corrupt" in line or "more than the 1000 bytes its header declares" in line, line
    _left_empty(tmp_path / "tmp")


def test_an_ssd_that_inflates_to_3_gib_is_refused_from_the_central_directory(scenario_ssp: Path,
                                                                              tmp_path: Path) -> None:
    ssp = rezip(scenario_ssp, tmp_path / "hostile.ssp")
    declare_size(ssp, "SystemStructure.ssd", 3 * GiB)
    for command in (["validate"], ["info"], ["run"]):
        line = one_error_line(cli([*command, str(ssp)], tmp_path, REFUSAL))
        assert "hostile.ssp: unpacks to more than 2147483648 bytes" in line, line
    _left_empty(tmp_path / "tmp")


def test_two_members_of_one_name_are_refused(scenario_ssp: Path, tmp_path: Path) -> None:
    ssd = zipfile.ZipFile(scenario_ssp).read("SystemStructure.ssd")
    ssp = rezip(scenario_ssp, tmp_path / "twice.ssp", add=[("SystemStructure.ssd", ssd.replace(b"0.01", b"0.02"))])
    line = one_error_line(cli(["validate", str(ssp)], tmp_path, REFUSAL))
    assert "twice.ssp: two members named 'SystemStructure.ssd'" in line, line


def test_more_than_20000_members_are_refused(scenario_ssp: Path, tmp_path: Path) -> None:
    ssp = rezip(scenario_ssp, tmp_path / "many.ssp", add=[(f"resources/x{i}", b"") for i in range(20_000)],
                compress=zipfile.ZIP_STORED)
    line = one_error_line(cli(["validate", "--no-fmus", str(ssp)], tmp_path, REFUSAL))
    assert "many.ssp: 20008 members; the limit is 20000" in line and "--max-members" in line, line
    assert cli(["--max-members", "30000", "validate", "--no-fmus", str(ssp)], tmp_path, REFUSAL).returncode == 0


# --------------------------------------------------------------------------- 5. files read bounded
def test_an_ssd_larger_than_the_document_limit_is_refused_unread(tmp_path: Path) -> None:
    folder = tmp_path / "sys"
    folder.mkdir()
    with open(folder / "SystemStructure.ssd", "wb") as f:  # 3 GiB that cost no disk: a sparse file
        f.truncate(3 * GiB)
    line = one_error_line(cli(["validate", "--no-fmus", str(folder)], tmp_path, REFUSAL))
    assert "SystemStructure.ssd: the SSD is larger than 67108864 bytes" in line, line


@pytest.mark.parametrize("command", [["run", "--no-progress"], ["info"], ["validate", "--no-fmus"]])
def test_an_ssv_that_links_to_dev_zero_is_refused_unread(built_fmus: dict[str, Path], tmp_path: Path,
                                                          command: list[str]) -> None:
    folder = tmp_path / "sys"
    folder.mkdir()
    (folder / "A.fmu").write_bytes(built_fmus["Scenario"].read_bytes())
    (folder / "zero.ssv").symlink_to("/dev/zero")
    binding = '<ssd:ParameterBindings><ssd:ParameterBinding source="zero.ssv"/></ssd:ParameterBindings>'
    (folder / "SystemStructure.ssd").write_text(_ssd(_component("A", "A.fmu", binding)))
    line = one_error_line(cli([command[0], str(folder), *command[1:]], tmp_path, REFUSAL))
    assert "zero.ssv: the SSV is not a regular file" in line, line


@pytest.mark.parametrize(("value", "shown"), [("INF", "'INF'"), ("1e309", "'1e309'"), ("NaN", "'NaN'")])
def test_a_non_finite_real_in_an_ssv_is_refused_at_load_naming_file_line_and_parameter(
        tmp_path: Path, value: str, shown: str) -> None:
    folder = tmp_path / "sys"
    folder.mkdir()
    (folder / "p.ssv").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'version="1.0" name="p">\n<ssv:Parameters>\n'
        f'<ssv:Parameter name="k"><ssv:Real value="{value}"/></ssv:Parameter>\n'
        '</ssv:Parameters></ssv:ParameterSet>\n')
    binding = '<ssd:ParameterBindings><ssd:ParameterBinding source="p.ssv"/></ssd:ParameterBindings>'
    (folder / "SystemStructure.ssd").write_text(_ssd(_component("A", "A.fmu", binding)))
    line = one_error_line(cli(["validate", "--no-fmus", str(folder)], tmp_path, REFUSAL))
    assert f"p.ssv:4: ssv:Parameter 'k': {shown} is not a finite Real" in line, line


@pytest.mark.parametrize(("start", "reason"), [
    # fmi2Integer is a C int (FMI 2.0 section 2.1.2): 2**32 + 1 would wrap to 1
    ("Scenario.scenario=4294967297", "Scenario.scenario: value 4294967297 is outside the range of an FMI 2.0 "
                                     "Integer (-2147483648 .. 2147483647)"),
    ("Plant.vx0=nan", "Plant.vx0: value nan is not a finite Real"),
    ("Plant.mass.m=1e309", "Plant.mass.m: value inf is not a finite Real"),
])
def test_a_value_beyond_its_fmi_type_is_refused_before_it_reaches_an_fmu(scenario_ssp: Path, tmp_path: Path,
                                                                          start: str, reason: str) -> None:
    proc = cli(["-v", "run", str(scenario_ssp), "--start", start, "--stop-time", "0.02", "--no-progress",
                "--output-file", "r.csv"], tmp_path, RUN)
    assert proc.returncode == 1 and reason in proc.stderr, proc.stderr[-3000:]
    assert "initialised" not in proc.stderr and "[Error]" not in proc.stderr  # no FMU saw it
    assert not (tmp_path / "r.csv").exists()


# --------------------------------------------------------------------------- 2. any legal name
NAMES = ['say "hi"', "a,b", "100%s%n", "x;y", "R&D", "a<b", "Flügel", "x/../../escaped", "w" * 300, "with.dot"]
"""Element names SSP allows (any string): each reaches an FMU, a folder name and a result column safely."""


def _scenarios_named(folder: Path, fmu: Path, names: list[str]) -> Path:
    """An SSD folder with one Scenario FMU element of each of ``names``."""
    folder.mkdir()
    (folder / "Scenario.fmu").write_bytes(fmu.read_bytes())
    (folder / "SystemStructure.ssd").write_text(_ssd("".join(_component(n, "Scenario.fmu") for n in names)),
                                                encoding="utf-8")
    return folder


def test_any_element_name_runs_and_names_its_columns(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    folder = _scenarios_named(tmp_path / "sys", built_fmus["Scenario"], NAMES)
    work = tmp_path / "work"
    work.mkdir()
    proc = cli(["run", str(folder), "--step-size", "0.01", "--output-file", "r.csv", "--no-progress", "--quiet"],
               work, RUN)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(work / "r.csv", newline="", encoding="utf-8") as f:  # RFC 4180: any name survives the header
        header, *rows = list(csv.reader(f))
    outputs = [c.split(".", 1)[1] for c in header[1:] if c.startswith("Flügel.")]
    assert outputs and header == ["time", *(f"{quote_name(n)}.{v}" for n in NAMES for v in outputs)]
    assert len(rows) == 4 and all(len(r) == len(header) for r in rows)
    r = read_csv(work / "r.csv")
    for n in NAMES:  # every instance ran the same scenario
        np.testing.assert_array_equal(r[f"{quote_name(n)}.{outputs[0]}"], r[f"Flügel.{outputs[0]}"])
    assert not any("escaped" in p.name for p in tmp_path.parent.iterdir())  # nothing written outside
    _left_empty(work / "tmp")


HOST_NAMES = ['quote"d', "100%s%n%%", "Flügel ünd Ölkännchen", "a b,c;d&e<f>", "n" * 1000]
"""``instanceName`` values a host may pass (FMI 2.0 section 2.1.5: any string)."""


@pytest.mark.fmu
def test_our_fmus_accept_any_instance_name_under_fmpy(built_fmus: dict[str, Path]) -> None:
    from fmu_driver import instance_name_round_trip, isolated

    for name in HOST_NAMES:
        result = isolated(instance_name_round_trip, built_fmus["Plant"], name)
        assert result["error"] is None and result["refused"], (name[:40], result)
        assert result["names"] == {name}, (name[:40], result["names"])  # every message carries it whole


@pytest.mark.fmu
def test_our_fmus_accept_any_instance_name_in_the_native_host(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    from native_host.native import compile_host, documented_environment, run_native

    from fmus.build import RUNTIME_CONTRACT

    host = compile_host(tmp_path)
    env = documented_environment(RUNTIME_CONTRACT, Path(sys.executable).parent)
    for k, name in enumerate(HOST_NAMES):
        (tmp_path / f"w{k}").mkdir()
        run = run_native(host, built_fmus["Scenario"], tmp_path / f"w{k}", env, steps=5, h=0.01, instance=name)
        assert run.returncode == 0, (name[:40], run.log[-2000:])
        assert run.table.shape[0] == 6


@pytest.mark.fmu
def test_our_fmus_accept_any_instance_name_under_libcosim(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    # libcosim passes each SSD element's name as the instanceName
    folder = _scenarios_named(tmp_path / "sys", built_fmus["Scenario"], HOST_NAMES)
    out = tmp_path / "lc.npz"
    proc = subprocess.run([sys.executable, "-m", "orchestration.libcosim_run", str(folder), "0.05", str(out),
                           *(f"{n}.x_c" for n in HOST_NAMES)], cwd=tmp_path, env=fresh_env(),
                          capture_output=True, text=True, timeout=RUN.seconds, preexec_fn=RUN.apply)
    assert proc.returncode == 0, proc.stderr[-3000:]
    series = np.load(out)
    reference = series[f"{HOST_NAMES[0]}.x_c"]
    assert len(reference) == 5
    for n in HOST_NAMES:  # each instance ran, and ran the same scenario
        np.testing.assert_array_equal(series[f"{n}.x_c"], reference)


# --------------------------------------------------------------------------- 3. honest outputs
@pytest.mark.parametrize(("output", "reason"), [
    ("folder.csv", "folder.csv: the output is a folder"),
    ("plain/r.csv", "plain/r.csv: cannot write the results here: "),
    ("/proc/r.csv", "/proc/r.csv: cannot write the results here: "),
    ("hostile.ssp", "hostile.ssp: unknown result format"),
    ("same.csv", "same.csv: the output is one of the run's input files"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_run(scenario_ssp: Path, tmp_path: Path,
                                                                      output: str, reason: str) -> None:
    (tmp_path / "folder.csv").mkdir()
    (tmp_path / "plain").write_text("a regular file\n")
    ssp = rezip(scenario_ssp, tmp_path / "hostile.ssp")
    (tmp_path / "same.csv").write_bytes(ssp.read_bytes())  # an archive by its content, whatever its name
    source = tmp_path / "same.csv" if output == "same.csv" else ssp
    proc = cli(["-v", "run", str(source), "--output-file", output, "--no-progress"], tmp_path, RUN)
    assert proc.returncode == 1 and reason in proc.stderr, proc.stderr[-3000:]
    assert "initialised" not in proc.stderr  # found before any FMU ran
    assert (tmp_path / "plain").read_text() == "a regular file\n" and not list(tmp_path.glob("*.partial"))


def test_two_runs_on_one_output_never_interleave(scenario_ssp: Path, tmp_path: Path) -> None:
    args = [sys.executable, "-m", "orchestration.cli", "run", str(scenario_ssp), "--stop-time", "3",
            "--output-file", "r.csv", "--no-progress", "--quiet"]
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    env.pop("PYTHONPATH", None)
    first = subprocess.Popen(args, cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True,
                             preexec_fn=RUN.apply)
    second = subprocess.Popen(args, cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True,
                              preexec_fn=RUN.apply)
    for proc in (first, second):
        _, err = proc.communicate(timeout=RUN.seconds)
        assert proc.returncode == 0, err[-3000:]
    data = (tmp_path / "r.csv").read_bytes()
    assert b"\0" not in data
    r = read_csv(tmp_path / "r.csv")  # one whole run: every row, once, in order
    np.testing.assert_allclose(r["time"], np.arange(301) * 0.01, rtol=0, atol=1e-9)
    assert not list(tmp_path.glob("r.csv*.partial"))


def test_a_full_disk_keeps_the_rows_written_and_says_so(scenario_ssp: Path, tmp_path: Path) -> None:
    # RLIMIT_FSIZE stands for the full disk: the write fails as a write to a full disk does (EFBIG, ENOSPC)
    bounds = Bounds(memory=4 * GiB, file_size=3 * MiB, seconds=300)
    proc = cli(["run", str(scenario_ssp), "--stop-time", "60", "--output-file", "r.csv", "--no-progress"],
               tmp_path, bounds)
    line = one_error_line(proc)
    r = read_csv(tmp_path / "r.csv")
    assert "cannot write the results to r.csv: File too large" in line, line
    assert f"(results up to t = {r['time'][-1]:g} s kept in r.csv)" in line, line
    assert 0 < r["time"][-1] < 60 and np.all(np.diff(r["time"]) > 0)
    with open(tmp_path / "r.csv", newline="") as f:
        widths = {len(row) for row in csv.reader(f)}
    assert len(widths) == 1  # the file ends with a whole row
    unpacked = scenario_ssp.with_suffix("")  # its FMUs' files are each under the 1 MiB limit; the archive is not
    parquet = cli(["run", str(unpacked), "--stop-time", "60", "--output-file", "r.parquet", "--no-progress"],
                  tmp_path, Bounds(memory=4 * GiB, file_size=MiB, seconds=300))
    line = one_error_line(parquet)
    assert "cannot write the results to" in line and "(no results were kept)" in line, line
    assert not (tmp_path / "r.parquet").exists() and not list(tmp_path.glob("*.partial"))


# --------------------------------------------------------------------------- 4. sizes that scale
def _many_connections(folder: Path, n: int) -> Path:
    lines = [f'<ssd:Connector name="x{i}" kind="{{kind}}"><ssc:Real/></ssd:Connector>' for i in range(n)]
    elements = "".join(
        _component(c, f"{c}.fmu", "<ssd:Connectors>" + "".join(lines).replace("{kind}", kind) + "</ssd:Connectors>")
        for c, kind in (("A", "output"), ("B", "input")))
    connections = "".join(f'<ssd:Connection startElement="A" startConnector="x{i}" endElement="B" '
                          f'endConnector="x{i}"/>' for i in range(n))
    folder.mkdir()
    (folder / "SystemStructure.ssd").write_text(_ssd(elements, connections))
    return folder


def test_100000_connections_load_in_seconds(tmp_path: Path) -> None:
    # was 397 s: each connection searched its component's connector list (quadratic)
    folder = _many_connections(tmp_path / "big", 100_000)
    proc = cli(["validate", "--no-fmus", str(folder)], tmp_path, Bounds(memory=2 * GiB, seconds=90))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "(2 components, 100000 connections)" in proc.stdout


def _output_columns(ssp: Path, scratch: Path) -> int:
    """Time and every output of the archive's FMUs: what a run records by default."""
    import zipfile

    from fmpy import read_model_description

    n = 1
    with zipfile.ZipFile(ssp) as z:
        for name in z.namelist():
            if name.endswith(".fmu"):
                fmu = Path(z.extract(name, scratch))
                n += sum(v.causality == "output" for v in read_model_description(str(fmu)).modelVariables)
    return n


@pytest.mark.parametrize(("args", "reason"), [
    (["--stop-time", "1e9", "--step-size", "1e-6"], "the run would take 1e+15 steps of 1e-06 s (more than 1e+08)"),
    # 9e7 rows of time and every output, 24 bytes each as CSV text
    (["--stop-time", "9e5"], "the run would record about {gb:.3g} GB (9e+07 rows of {n} columns"),
])
def test_a_run_too_large_is_refused_with_its_numbers(scenario_ssp: Path, tmp_path: Path, args: list[str],
                                                      reason: str) -> None:
    line = one_error_line(cli(["run", str(scenario_ssp), *args, "--no-progress"], tmp_path, RUN))
    n = _output_columns(scenario_ssp, tmp_path / "fmus") if "{n}" in reason else 0
    reason = reason.format(gb=(9e7 + 1) * n * 24 / 1e9, n=n)
    assert reason in line and "--force" in line, line


def test_a_campaign_of_a_billion_runs_is_planned_without_materialising_them(tmp_path: Path,
                                                                             ssp_archives: dict[str, Path]) -> None:
    system = ssp_archives["example1_strategy1"].with_suffix("")
    code = f"""
import dataclasses
import tracemalloc
from orchestration import campaign as cp
camp = cp.load_campaign({str(ROOT / 'campaigns' / 'example1_seeds.toml')!r})
camp = dataclasses.replace(camp, runs=10**9, system={str(system)!r})
tracemalloc.start()
planned = cp.plan(camp)
last = planned[-1]
print(len(planned), last.run_id, last.sample, tracemalloc.get_traced_memory()[1])
"""
    proc = python(code, tmp_path, Bounds(memory=2 * GiB, seconds=120))
    assert proc.returncode == 0, proc.stderr[-3000:]
    count, last_id, sample, peak = map(int, proc.stdout.split())
    assert count == last_id + 1 == 2 * 10**9 and sample == 10**9 - 1
    assert peak < 128 * MiB  # the system and its FMUs' model descriptions; no run is held


@pytest.mark.parametrize(("line", "reason"), [
    ("runs = -1", "runs = -1: expected a whole number of runs per variant, at least 1"),
    ("runs = 0", "runs = 0: expected a whole number"),
    ("runs = 2.5", "runs = 2.5: expected a whole number"),
    ('seed = "abc"', "seed = 'abc': expected a non-negative integer"),
    ("seed = -1", "seed = -1: expected a non-negative integer"),
    ("stop_time = -1", "stop_time = -1: expected a positive number of seconds"),
])
def test_a_campaign_file_with_a_bad_number_is_refused_in_one_line(tmp_path: Path, line: str, reason: str) -> None:
    text = (ROOT / "campaigns" / "example1_seeds.toml").read_text()
    key = line.split(" = ")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} =")]
    head = lines.index("[campaign]")
    lines.insert(head + 1, line)
    (tmp_path / "bad.toml").write_text("\n".join(lines) + "\n")
    error = one_error_line(cli(["campaign", "run", str(tmp_path / "bad.toml")], tmp_path, REFUSAL))
    assert reason in error, error


@pytest.mark.parametrize("runs", ["-1", "0", "many"])
def test_campaign_runs_below_one_on_the_command_line_are_a_usage_error(tmp_path: Path, runs: str) -> None:
    proc = cli(["campaign", "run", str(ROOT / "campaigns" / "example1_seeds.toml"), "--runs", runs], tmp_path,
               REFUSAL)
    assert proc.returncode == 2 and "--runs: invalid _run_count value" in proc.stderr, proc.stderr[-2000:]


def test_the_harness_bounds_hold(tmp_path: Path) -> None:
    """The limits the cases rely on are real: past them a child fails instead of succeeding."""
    big = python("open('f', 'wb').write(b'x' * (8 * 1024**2))", tmp_path, REFUSAL)
    assert big.returncode != 0 and "File too large" in big.stderr
    hungry = python("b = bytearray(2 * 1024**3)", tmp_path, REFUSAL)
    assert hungry.returncode != 0 and "MemoryError" in hungry.stderr
    t0 = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        python("import time; time.sleep(60)", tmp_path, Bounds(seconds=1))
    assert time.monotonic() - t0 < 30
