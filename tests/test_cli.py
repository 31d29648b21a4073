"""The ``microraptor`` command line on SSDs of the C test FMU: run, validate, info, errors."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cfmu import CONNECTORS, build_filter_fmu, have_gcc

from orchestration import ssd_writer as w
from orchestration.cli import main
from orchestration.results import read_csv, read_parquet

H = 0.1
TAU = 0.5


@pytest.fixture(scope="module")
def fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMU")
    return build_filter_fmu(tmp_path_factory.mktemp("cfmu"))


def connectors() -> tuple[w.ConnectorSpec, ...]:
    return tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)


@pytest.fixture()
def ssd_dir(tmp_path: Path, fmu: Path) -> Path:
    d = tmp_path / "sys"
    d.mkdir()
    (d / "Filter.fmu").write_bytes(fmu.read_bytes())
    w.write_ssv("a", {"tau": TAU}, d / "a.ssv")
    spec = w.SystemSpec("pair", (w.ComponentSpec("A", "Filter.fmu", connectors(), "a.ssv"),
                                 w.ComponentSpec("B", "Filter.fmu", connectors())),
                        (w.ConnectionSpec("A", "y", "B", "u"),), stop_time=1.0, base_step_size=H)
    w.write_ssd(spec, d / "SystemStructure.ssd")
    return d


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_run_defaults_record_every_output(ssd_dir: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.csv"
    code, text, err = run(["run", str(ssd_dir), "--output-file", str(out), "--start", "A.u=1",
                           "--no-progress"], capsys)
    assert code == 0, err
    r = read_csv(str(out))
    assert set(r.dtype.names) >= {"time", "A.y", "A.n", "A.above", "B.y", "B.n", "B.above"}
    np.testing.assert_array_equal(r["time"], np.arange(11) / 10)  # 0 .. 1 s by 0.1 s, k / 10 exactly
    assert r["A.y"][-1] == pytest.approx(1.0 - math.exp(-1.0 / TAU), rel=1e-12)  # the SSV binding applies
    assert "real-time factor" in text and "A " in text and "B " in text


def test_run_parquet_equals_csv_and_honours_stop_and_step(ssd_dir: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    common = ["run", str(ssd_dir / "SystemStructure.ssd"), "--stop-time", "0.5", "--step-size", "0.05",
              "--algorithm", "jacobi", "--start", "A.u=1", "--no-progress", "--quiet"]
    assert run([*common, "--output-file", str(tmp_path / "r.csv")], capsys)[0] == 0
    assert run([*common, "--output-file", str(tmp_path / "r.parquet")], capsys)[0] == 0
    c, p = read_csv(str(tmp_path / "r.csv")), read_parquet(tmp_path / "r.parquet")
    assert len(c) == len(p) == 11
    for name in ("time", "A.y", "B.y", "A.n"):
        np.testing.assert_array_equal(c[name], p[name])
    assert p["B.y"][1] == 0.0 and p["B.y"][2] > 0.0  # Jacobi: B sees A's first step one step later


def test_run_extra_ssv_for_one_element(ssd_dir: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    w.write_ssv("fast", {"tau": 0.05}, tmp_path / "fast.ssv")
    out = tmp_path / "r.csv"
    code, _, err = run(["run", str(ssd_dir), "--ssv", f"A={tmp_path / 'fast.ssv'}", "--start", "A.u=1",
                        "--output-file", str(out), "--no-progress", "--quiet"], capsys)
    assert code == 0, err
    assert read_csv(str(out))["A.y"][1] == pytest.approx(1.0 - math.exp(-H / 0.05), rel=1e-12)


def test_ssp_archive_runs(ssd_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    archive = tmp_path / "pair.ssp"
    text = (ssd_dir / "SystemStructure.ssd").read_text()
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("SystemStructure.ssd", text.replace('"Filter.fmu"', '"resources/Filter.fmu"')
                    .replace('"a.ssv"', '"resources/a.ssv"'))
        zf.write(ssd_dir / "Filter.fmu", "resources/Filter.fmu")
        zf.write(ssd_dir / "a.ssv", "resources/a.ssv")
    out = tmp_path / "r.csv"
    assert run(["run", str(archive), "--output-file", str(out), "--no-progress", "--quiet"], capsys)[0] == 0
    assert len(read_csv(str(out))) == 11


@pytest.mark.parametrize(("args", "pattern"), [
    (["--start", "Nobody.x=1"], r"'Nobody\.x' names no component"),
    (["--start", "A.y=1"], r"A\.y .*cannot be set"),
    (["--stop-time", "0.55"], r"whole number of steps"),
    (["--output-file", "r.txt"], r"unknown result format"),
])
def test_bad_input_gives_one_line_and_status_1(ssd_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str], args: list[str],
                                              pattern: str) -> None:
    code, _, err = run(["run", str(ssd_dir), "--no-progress", *args], capsys)
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and err.startswith("microraptor: error: ")
    assert __import__("re").search(pattern, err), err


def test_broken_ssd_names_file_and_line(ssd_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ssd = ssd_dir / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('endConnector="u"', 'endConnector="nope"'))
    for cmd in ("run", "validate", "info"):
        code, _, err = run([cmd, str(ssd)], capsys)
        assert code == 1
        assert "SystemStructure.ssd:" in err and "has no connector 'nope'" in err
        assert len(err.strip().splitlines()) == 1


def test_unknown_subcommand_or_algorithm_is_a_usage_error(ssd_dir: Path) -> None:
    with pytest.raises(SystemExit) as info:
        main(["run", str(ssd_dir), "--algorithm", "newton"])
    assert info.value.code == 2


def test_failure_midway_keeps_partial_results(ssd_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.csv"
    code, _, err = run(["run", str(ssd_dir), "--start", "B.fail_at=0.3", "--output-file", str(out),
                        "--no-progress"], capsys)
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "Component 'B': fmi2DoStep returned Error" in err and "t = 0.3 s" in err and str(out) in err
    r = read_csv(str(out))
    assert r["time"][-1] == pytest.approx(0.3, rel=1e-12)


def test_validate_checks_connectors_against_the_fmu(ssd_dir: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    code, text, err = run(["validate", str(ssd_dir)], capsys)
    assert code == 0, err
    assert "valid (2 components, 1 connections)" in text
    ssd = ssd_dir / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('name="tag" kind="output"', 'name="tagg" kind="output"', 1))
    code, _, err = run(["validate", str(ssd_dir)], capsys)
    assert code == 1 and "Component 'A': the FMU has no variable for connector 'tagg'" in err
    assert run(["validate", "--no-fmus", str(ssd_dir)], capsys)[0] == 0


def test_info_lists_components_connectors_and_parameters(ssd_dir: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    code, text, _ = run(["info", str(ssd_dir)], capsys)
    assert code == 0
    assert "component A (Filter.fmu)" in text and "component B (Filter.fmu)" in text
    assert "inputs (2): u:Real, enable:Boolean" in text
    assert f"tau = {TAU!r}" in text
    assert "A.y -> B.u" in text and "execution order: A -> B" in text


def test_csv_numbers_read_back_as_the_same_doubles_and_types(tmp_path: Path) -> None:
    """The CSV writer's numbers read back bit for bit by our reader and by fmpy's; an all-integral
    Real column stays a Real column, Booleans are 1/0, a String is quoted where it must be (RFC 4180
    section 2, rules 6 and 7)."""
    from fmpy.util import read_csv as fmpy_read_csv

    from orchestration.results import write_csv

    rng = np.random.default_rng(7)
    x = rng.standard_normal(500) * 10.0 ** rng.integers(-30, 30, 500)
    x[:8] = (0.0, -0.0, 1.0, 1e-5, 1e-7, 1e16, 123456789012.0, 5e-324)
    res = np.zeros(500, dtype=[("time", "f8"), ("x", "f8"), ("whole", "f8"), ("n", "i4"), ("b", "?")])
    res["time"], res["x"], res["whole"] = np.arange(500) * 0.01, x, np.arange(500) % 7
    res["n"], res["b"] = np.arange(500) - 250, np.arange(500) % 3 == 0
    write_csv(tmp_path / "r.csv", res)
    for back in (read_csv(str(tmp_path / "r.csv")), fmpy_read_csv(str(tmp_path / "r.csv"))):
        np.testing.assert_array_equal(back["x"], x)
        assert back["whole"].dtype.kind == "f" and back["time"].dtype.kind == "f"
        np.testing.assert_array_equal(back["whole"], res["whole"])
        np.testing.assert_array_equal(back["n"], res["n"])
    assert {line.split(",")[4] for line in (tmp_path / "r.csv").read_text().splitlines()[1:]} == {"0", "1"}
    s = np.zeros(2, dtype=[("time", "f8"), ("s", object)])
    s["s"] = ['a,"b"', "plain"]
    write_csv(tmp_path / "s.csv", s)
    assert (tmp_path / "s.csv").read_text().splitlines()[1:] == ['0.0,"a,""b"""', "0.0,plain"]
