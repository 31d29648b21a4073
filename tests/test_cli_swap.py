"""Swapping a component, source SSD folders, every parameter in ``info``, closest-name hints, FMU reasons.

Most tests run the C test FMU (:mod:`cfmu`) through ``microraptor``; a copy
with its model description edited stands for a replacement that does not fit.
``PyLike`` is the Filter with pythonfmu's failure habits: it logs its reason
when a value is set (and accepts it), and a failing call logs only pythonfmu's
generic "Fatal py exception encountered: ... unknown error" and returns
``fmi2Fatal``.  The ``fmu``-marked tests run the project's built FMUs, each
run in a fresh process (the FMUs do not share an interpreter with the checkout's core).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from cfmu import C_SOURCE, CONNECTORS, MODEL_DESCRIPTION, build_filter_fmu, have_gcc
from fmu_driver import fresh_env

from orchestration import cli
from orchestration import ssd_writer as w
from orchestration.cli import main
from orchestration.results import read_csv

ROOT = Path(__file__).resolve().parent.parent
H = 0.1
TAU = 0.5
GENERIC = "Fatal py exception encountered: [%s] PyObject_CallMethod\\nunknown error"
"""pythonfmu's message when it lost the Python exception (C string literal)."""
PYTHONFMU = "Fatal py exception encountered: [%s] PyObject_CallMethod\\nRuntimeError('step failed')"
"""pythonfmu's message when it has the exception (C string literal)."""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if not have_gcc():
        pytest.fail("gcc is needed to build the C test FMUs")
    out = tmp_path_factory.mktemp("cfmu")
    return {"exact": build_filter_fmu(out, "exact"), "euler": build_filter_fmu(out, "euler"),
            "pylike": _build_pylike(out)}


def _build_pylike(out: Path) -> Path:
    """The Filter with pythonfmu's habits (module docstring).

    Setting ``tau <= 0`` logs ``"<name>: parameter 'tau' = <v> must be > 0"`` (Error) and is accepted;
    ``fmi2ExitInitializationMode`` then fails with the generic message only.  From ``t >= fail_at``
    ``fmi2DoStep`` logs ``"<name>: step at t = <t> failed: injected"`` with a traceback, then
    pythonfmu's message with the exception, and returns Fatal; with ``label = "bare"`` it logs no reason
    of its own, only pythonfmu's message; with ``label = "quiet"`` only pythonfmu's generic message, and
    the step at t = 0.2 s logs an Error-level message but succeeds (a message that must not be blamed later).
    """
    ident, guid = "PyLike", "{8c4e810f-3df3-4a00-8276-176fa3c9f0aa}"
    src = C_SOURCE
    for old, new in (
        ("case 2: m->tau = v[i]; break;",
         'case 2: m->tau = v[i]; if (!(v[i] > 0)) { char b[128]; '
         'snprintf(b, sizeof b, "%s: parameter \'tau\' = %g must be > 0", m->name, v[i]); '
         "say(m, fmi2Error, b); } break;"),
        ('if (!(m->tau > 0)) { say(m, fmi2Error, "tau must be > 0"); return fmi2Error; }',
         f'if (!(m->tau > 0)) {{ say(m, fmi2Fatal, "{GENERIC % "exitInitializationMode"}"); '
         "return fmi2Fatal; }"),
        ('char msg[128]; snprintf(msg, sizeof msg, "injected failure at t = %g", t);\n'
         "        say(m, fmi2Error, msg); return fmi2Error; }",
         'if (strcmp(m->label, "quiet") != 0 && strcmp(m->label, "bare") != 0) { char msg[256]; '
         'snprintf(msg, sizeof msg, '
         '"%s: step at t = %g failed: injected\\nTraceback (most recent call last):\\n  File \\"x.py\\"", '
         "m->name, t); say(m, fmi2Error, msg); }\n"
         f'        say(m, fmi2Fatal, strcmp(m->label, "quiet") == 0 ? "{GENERIC % "doStep"}" : '
         f'"{PYTHONFMU % "doStep"}"); return fmi2Fatal; }}\n'
         '    if (strcmp(m->label, "quiet") == 0 && t > 0.15 && t < 0.25) '
         'say(m, fmi2Error, "transient trouble, recovered");'),
    ):
        assert old in src, old
        src = src.replace(old, new)
    work = out / f"_{ident}_build"
    (work / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
    (work / "model.c").write_text(src)
    lib = work / "binaries" / "linux64" / f"{ident}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f'-DMODEL_GUID="{guid}"',
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(work / "model.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    fmu = out / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", MODEL_DESCRIPTION.format(ident=ident, guid=guid))
        zf.write(lib, f"binaries/linux64/{ident}.so")
    return fmu


def edited(fmu: Path, out: Path, old: str, new: str) -> Path:
    """A copy of ``fmu`` with ``old`` replaced by ``new`` (once) in its model description."""
    with zipfile.ZipFile(fmu) as zi, zipfile.ZipFile(out, "w") as zo:
        for info in zi.infolist():
            data = zi.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                assert old in text, old
                data = text.replace(old, new, 1).encode()
            zo.writestr(info, data)
    return out


@pytest.fixture()
def ssd_dir(tmp_path: Path, fmus: dict[str, Path]) -> Path:
    """A -> B, both the exact Filter; A's SSV binds tau and amp (amp is no connector)."""
    d = tmp_path / "sys"
    d.mkdir()
    (d / "Filter.fmu").write_bytes(fmus["exact"].read_bytes())
    w.write_ssv("a", {"tau": TAU, "amp": 0.0}, d / "a.ssv")
    conns = tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)
    spec = w.SystemSpec("pair", (w.ComponentSpec("A", "Filter.fmu", conns, "a.ssv"),
                                 w.ComponentSpec("B", "Filter.fmu", conns)),
                        (w.ConnectionSpec("A", "y", "B", "u"),), stop_time=1.0, base_step_size=H)
    w.write_ssd(spec, d / "SystemStructure.ssd")
    return d


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(code: int, err: str) -> str:
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("microraptor: error: "), err
    return lines[0]


# --------------------------------------------------------------------------- --replace
def test_replace_runs_the_other_fmu(ssd_dir: Path, fmus: dict[str, Path], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.csv"
    common = ["run", str(ssd_dir), "--start", "A.u=1", "--output-file", str(out), "--no-progress", "--quiet"]
    code, _, err = run([*common, "--replace", f"A={fmus['euler']}"], capsys)
    assert code == 0, err
    r = read_csv(out)
    n = np.arange(len(r))
    # A is now 8 explicit-Euler substeps a step: y_n = 1 - (1 - h / (8 tau))^(8 n), with its SSV tau
    np.testing.assert_allclose(r["A.y"], 1.0 - (1.0 - H / 8 / TAU) ** (8 * n), rtol=1e-12, atol=1e-15)
    assert abs(r["A.y"][-1] - (1.0 - math.exp(-1.0 / TAU))) > 1e-4  # and not the exact filter any more
    # B keeps its own FMU: the exact step on A's output
    b = [0.0]
    for k in range(len(r) - 1):
        b.append(b[-1] + (1.0 - math.exp(-H / TAU)) * (r["A.y"][k + 1] - b[-1]))
    np.testing.assert_allclose(r["B.y"], b, rtol=1e-12, atol=1e-15)


MISMATCHES = {
    "missing variable": ('name="tag"', 'name="tagg"', r"Component 'A': the FMU has no variable for connector 'tag'"),
    "wrong causality": ('name="u" valueReference="0" causality="input" variability="continuous"',
                        'name="u" valueReference="0" causality="parameter" variability="fixed" initial="exact"',
                        r"Component 'A': connector 'u' of kind 'input' but the FMU variable has causality "
                        r"'parameter'"),
    "wrong type": ("<Integer/></ScalarVariable>", "<Real/></ScalarVariable>",
                   r"Component 'A': connector 'n' is Integer but the FMU variable is Real"),
    "unbound parameter": ('name="amp"', 'name="ampl"',
                          r"a\.ssv:\d+: parameter 'amp' matches no variable of Component 'A'; did you mean "
                          r"'ampl'\?"),
}


@pytest.mark.parametrize("case", list(MISMATCHES))
def test_a_replacement_that_does_not_fit_is_one_line_before_any_run(
        ssd_dir: Path, fmus: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    old, new, pattern = MISMATCHES[case]
    other = edited(fmus["exact"], tmp_path / "Other.fmu", old, new)
    out = tmp_path / "r.csv"
    code, _, err = run(["run", str(ssd_dir), "--strict-parameters", "--replace", f"A={other}", "--output-file",
                        str(out), "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert line.startswith(f"microraptor: error: --replace A={other}: "), line
    assert re.search(pattern, line), line
    assert not out.exists()  # refused before any FMU was loaded
    # the unedited FMU under the same option runs
    assert run(["run", str(ssd_dir), "--replace", f"A={fmus['exact']}", "--output-file", str(out),
                "--no-progress", "--quiet"], capsys)[0] == 0


def test_an_unbound_parameter_of_a_replacement_is_ignored_when_lenient(
        ssd_dir: Path, fmus: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = edited(fmus["exact"], tmp_path / "Other.fmu", 'name="amp"', 'name="ampl"')
    code, _, err = run(["run", str(ssd_dir), "--replace", f"A={other}", "--lenient-parameters",
                        "--output-file", str(tmp_path / "r.csv"), "--no-progress", "--quiet"], capsys)
    assert code == 0, err


@pytest.mark.parametrize(("spec", "pattern"), [
    ("Aa={euler}", r"--replace Aa=.*: SystemStructure\.ssd has no element 'Aa'; did you mean 'A'\?"),
    ("A={missing}", r"--replace A=.*nothere\.fmu: .*nothere\.fmu: no such file"),
    ("A", r"--replace 'A': expected ELEMENT=PATH\.fmu"),
])
def test_bad_replace_options(ssd_dir: Path, fmus: dict[str, Path], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str], spec: str, pattern: str) -> None:
    spec = spec.format(euler=fmus["euler"], missing=tmp_path / "nothere.fmu")
    line = one_error_line(*run(["run", str(ssd_dir), "--replace", spec, "--no-progress"], capsys)[::2])
    assert re.search(pattern, line), line


def test_one_element_is_replaced_once(ssd_dir: Path, fmus: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["run", str(ssd_dir), "--replace", f"A={fmus['euler']}", "--replace",
                        f"A={fmus['exact']}", "--no-progress"], capsys)
    assert "element 'A' is already replaced" in one_error_line(code, err)


def test_validate_checks_a_replacement(ssd_dir: Path, fmus: dict[str, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    other = edited(fmus["exact"], tmp_path / "Other.fmu", 'name="tag"', 'name="tagg"')
    code, _, err = run(["validate", str(ssd_dir), "--replace", f"B={other}"], capsys)
    assert code == 1 and "Component 'B': the FMU has no variable for connector 'tag'" in err
    assert run(["validate", str(ssd_dir), "--replace", f"B={fmus['euler']}"], capsys)[0] == 0


# --------------------------------------------------------------------------- closest names
@pytest.mark.parametrize(("args", "pattern"), [
    (["--start", "A.tua=1"], r"--start: Component 'A' has no variable 'tua'; did you mean 'tau'\?"),
    (["--start", "AA.tau=1"], r"'AA\.tau' names no component .*; did you mean 'A'\?"),
    (["--record", "B.yy"], r"cannot record B\.yy: Component 'B' has no variable 'yy'; did you mean 'y'\?"),
    (["--record", "Bb.y"], r"cannot record Bb\.y: no component 'Bb'; did you mean 'B'\?"),
])
def test_unknown_names_get_the_closest_ones(ssd_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            args: list[str], pattern: str) -> None:
    out = tmp_path / "r.csv"
    code, _, err = run(["run", str(ssd_dir), "--output-file", str(out), "--no-progress", *args], capsys)
    assert re.search(pattern, one_error_line(code, err)), err


def test_a_name_with_no_close_match_gets_no_guess(ssd_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["run", str(ssd_dir), "--start", "A.zzzzzz=1", "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert "has no variable 'zzzzzz'" in line and "did you mean" not in line


def test_unknown_ssv_names_get_the_closest_ones(ssd_dir: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    w.write_ssv("typo", {"taux": 0.2}, tmp_path / "typo.ssv")
    w.write_ssv("typo2", {"Aa.tau": 0.2}, tmp_path / "typo2.ssv")
    code, _, err = run(["run", str(ssd_dir), "--strict-parameters", "--ssv", f"A={tmp_path / 'typo.ssv'}",
                        "--no-progress"], capsys)
    assert re.search(r"typo\.ssv:\d+: parameter 'taux' matches no variable of Component 'A'; did you mean "
                     r"'tau'\?", one_error_line(code, err)), err
    code, text, err = run(["validate", "--lenient-parameters", str(ssd_dir), ], capsys)
    assert code == 0, err
    # as a warning (the lenient reading): the same hint, for a variable and for an element
    code, text, err = run(["validate", "--lenient-parameters", str(_with_system_ssv(ssd_dir, tmp_path))], capsys)
    assert code == 0, err
    assert re.search(r"warning: .*typo2\.ssv:\d+: Aa\.tau: matches no element; did you mean 'A'\? \(ignored\)",
                     text), text
    assert re.search(r"warning: .*typo\.ssv:\d+: parameter 'taux' matches no variable of Component 'A'; did you "
                     r"mean 'tau'\? \(ignored\)", text), text


def _with_system_ssv(ssd_dir: Path, tmp_path: Path) -> Path:
    """The pair with typo.ssv bound to A and typo2.ssv (hierarchical names) bound to the system."""
    ssd = ssd_dir / "SystemStructure.ssd"
    text = ssd.read_text()
    (ssd_dir / "typo.ssv").write_bytes((tmp_path / "typo.ssv").read_bytes())
    (ssd_dir / "typo2.ssv").write_bytes((tmp_path / "typo2.ssv").read_bytes())
    text = text.replace('<ssd:ParameterBinding source="a.ssv"/>',
                        '<ssd:ParameterBinding source="a.ssv"/><ssd:ParameterBinding source="typo.ssv"/>', 1)
    text = text.replace("<ssd:Elements>", '<ssd:ParameterBindings><ssd:ParameterBinding source="typo2.ssv"/>'
                                          "</ssd:ParameterBindings><ssd:Elements>", 1)
    assert "typo.ssv" in text and "typo2.ssv" in text
    ssd.write_text(text)
    return ssd


# --------------------------------------------------------------------------- info
def test_info_lists_every_parameter_with_unit_start_and_description(
        ssd_dir: Path, fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    described = edited(fmus["exact"], ssd_dir / "Filter.fmu", 'name="tau" valueReference="2"',
                       'name="tau" description="time constant [s]" valueReference="2"')
    edited(Path(str(described)), ssd_dir / "Filter2.fmu", '<Real start="0.5"/></ScalarVariable>\n'
           '    <ScalarVariable name="y0"', '<Real start="0.5" unit="s"/></ScalarVariable>\n'
           '    <ScalarVariable name="y0"')
    (ssd_dir / "Filter2.fmu").replace(ssd_dir / "Filter.fmu")
    code, text, err = run(["info", str(ssd_dir)], capsys)
    assert code == 0, err
    # the Filter has seven parameters; A binds two of them (a.ssv), B none
    assert text.count("  parameters (7, 2 bound):") == 1 and text.count("  parameters (7, 0 bound):") == 1
    assert re.search(r"\n    tau = 0\.5 s \(bound by a\.ssv:\d+; FMU start 0\.5\): time constant\n", text), text
    assert "\n    tau = 0.5 s: time constant\n" in text  # B: the FMU's start, unit and description
    for name, start in (("y0", "0"), ("thr", "0.5"), ("fail_at", "-1"), ("k", "1"), ("label", "filter")):
        assert text.count(f"\n    {name} = {start}\n") == 2, name  # no unit, no description: both components
    code, text, err = run(["info", str(ssd_dir), "--component", "B"], capsys)
    assert code == 0, err
    assert text.startswith("component B (Filter.fmu)") and "component A" not in text
    assert "parameters (7, 0 bound)" in text and "connections" not in text
    code, _, err = run(["info", str(ssd_dir), "--component", "b"], capsys)
    assert re.search(r"no component 'b'; did you mean 'B'\?", one_error_line(code, err)), err


# --------------------------------------------------------------------------- the FMU's reason
def _pylike_pair(tmp_path: Path, fmus: dict[str, Path]) -> Path:
    d = tmp_path / "py"
    d.mkdir()
    (d / "PyLike.fmu").write_bytes(fmus["pylike"].read_bytes())
    conns = tuple(w.ConnectorSpec(n, k, t) for n, k, t in CONNECTORS)
    spec = w.SystemSpec("pylike", (w.ComponentSpec("A", "PyLike.fmu", conns),),
                        (), stop_time=1.0, base_step_size=H)
    return w.write_ssd(spec, d / "SystemStructure.ssd")


def test_the_reason_logged_when_a_value_was_set_reaches_the_error_line(
        tmp_path: Path, fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    ssd = _pylike_pair(tmp_path, fmus)
    code, _, err = run(["run", str(ssd), "--start", "A.tau=-1", "--output-file", str(tmp_path / "r.csv"),
                        "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert "Component 'A': fmi2ExitInitializationMode returned Fatal at t = 0 s; last FMU error: [Error] A: " \
           "parameter 'tau' = -1 must be > 0" in line, line
    assert "unknown error" not in line


def test_a_failing_step_reports_its_own_message_not_pythonfmus_or_the_traceback(
        tmp_path: Path, fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    ssd = _pylike_pair(tmp_path, fmus)
    code, _, err = run(["run", str(ssd), "--start", "A.fail_at=0.5", "--output-file", str(tmp_path / "r.csv"),
                        "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert re.search(r"Component 'A': fmi2DoStep returned Fatal \(step 0\.5 s \+ 0\.1 s\) at t = 0\.5 s; "
                     r"last FMU error: \[Error\] A: step at t = 0\.5 failed: injected \(results", line), line
    assert "unknown error" not in line and "Traceback" not in line


def test_an_error_message_of_a_step_that_succeeded_is_not_blamed_later(
        tmp_path: Path, fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    ssd = _pylike_pair(tmp_path, fmus)
    code, _, err = run(["run", str(ssd), "--start", "A.fail_at=0.5", "--start", "A.label=quiet",
                        "--output-file", str(tmp_path / "r.csv"), "--no-progress"], capsys)
    line = one_error_line(code, err)
    # nothing better than pythonfmu's own message was logged since the last good step
    assert "transient trouble" not in line, line
    assert "last FMU message: [Fatal] Fatal py exception encountered: [doStep]" in line, line


def test_pythonfmus_message_is_quoted_whole_when_the_fmu_logged_no_reason(
        tmp_path: Path, fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    ssd = _pylike_pair(tmp_path, fmus)
    code, _, err = run(["run", str(ssd), "--start", "A.fail_at=0.5", "--start", "A.label=bare",
                        "--output-file", str(tmp_path / "r.csv"), "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert "last FMU message: [Fatal] Fatal py exception encountered: [doStep] PyObject_CallMethod " \
           "RuntimeError('step failed')" in line, line


# --------------------------------------------------------------------------- source folders of ssp/
def test_a_source_folder_of_ssp_resolves_to_the_build_or_says_to_build(
        tmp_path: Path, fmus: dict[str, Path], monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "nobuild"
    empty.mkdir()
    monkeypatch.setattr(cli, "BUILD_FMUS", empty)
    for cmd in ("run", "validate"):
        line = one_error_line(*run([cmd, str(ROOT / "ssp" / "example2")], capsys)[::2])
        assert re.search(r"SystemStructure\.ssd:\d+: Component 'Scenario': source 'resources/Scenario\.fmu' is "
                         r"made by the build, and .*Scenario\.fmu does not exist: build the FMUs first "
                         r"\(microraptor build\)", line), line
    # info still works without the build: the SSV bindings come from ssp/
    code, text, err = run(["info", str(ROOT / "ssp" / "example2"), "--component", "Plant"], capsys)
    assert code == 0, err
    assert "not found: only the bound parameters are listed" in text and "z0 = -40.0 m" in text


@pytest.mark.fmu
def test_info_and_validate_of_a_source_folder_use_the_built_fmus(
        built_fmus: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "BUILD_FMUS", built_fmus["Plant"].parent)
    code, text, err = run(["info", str(ROOT / "ssp" / "example2"), "--component", "Plant"], capsys)
    assert code == 0, err
    assert f"-> {built_fmus['Plant']}" in text or f"-> {built_fmus['Plant'].name}" in text, text.splitlines()[0]
    m = re.search(r"parameters \((\d+), (\d+) bound\)", text)
    assert m and int(m.group(2)) == 7 and int(m.group(1)) > 50  # every parameter, not only the bound ones
    assert re.search(r"\n    vx0 = 5\.0 m/s \(bound by .*ssp/plant_example2\.ssv:\d+; FMU start 20\): initial "
                     r"velocity north", text), text
    assert re.search(r"\n    mass\.m = 5 kg: ", text), text
    code, text, err = run(["validate", str(ROOT / "ssp" / "example2")], capsys)
    assert code == 0 and "valid (4 components" in text, err


@pytest.mark.fmu
def test_a_built_fmu_that_does_not_fit_is_refused(ssp_archives: dict[str, Path], built_fmus: dict[str, Path],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["run", str(ssp_archives["example1_strategy1"]), "--replace",
                        f"Plant={built_fmus['Controller']}", "--no-progress"], capsys)
    line = one_error_line(code, err)
    assert re.search(r"--replace Plant=.*Controller\.fmu: .*SystemStructure\.ssd:\d+: Component 'Plant': the FMU "
                     r"has no variable for connector 'T_L_cmd' \(and \d+ more; -v lists them\)", line), line


def _cli(*args: str, cwd: Path, build: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``microraptor ARGS`` in a fresh process (``build``: the folder a source SSD folder takes its FMUs from)."""
    code = ("import sys; from pathlib import Path; import orchestration.cli as c; "
            + (f"c.BUILD_FMUS = Path({str(build)!r}); " if build is not None else "")
            + "sys.exit(c.main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=fresh_env(),
                          cwd=cwd, timeout=600)


@pytest.mark.fmu
def test_a_source_folder_runs_with_a_replaced_plant(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    other = tmp_path / "other" / "Plant.fmu"
    other.parent.mkdir()
    other.write_bytes(built_fmus["Plant"].read_bytes())
    out = tmp_path / "r.csv"
    proc = _cli("run", str(ROOT / "ssp" / "example2"), "--replace", f"Plant={other}", "--stop-time", "0.05",
                "--output-file", str(out), "--record", "Plant.z,Plant.vx", "--no-progress", "--quiet",
                cwd=tmp_path, build=built_fmus["Plant"].parent)
    assert proc.returncode == 0, proc.stderr
    r = read_csv(out)
    assert len(r) == 6
    # the replaced Plant got example2's bindings from ssp/plant_example2.ssv: 40 m up at 5 m/s
    assert r["Plant.z"][0] == pytest.approx(-40.0, abs=1e-9) and r["Plant.vx"][0] == pytest.approx(5.0, abs=1e-9)


@pytest.mark.fmu
@pytest.mark.parametrize(("start", "reason"), [  # the FMU's words may change; it names the variable and value
    # (a NaN never reaches an FMU: the master refuses it, tests/test_reliability_inputs.py)
    ("Scenario.scenario=7", r"Component 'Scenario': .*; last FMU (message|error): \[(Error|Fatal)\] "
                            r".*\bscenario'? = 7\b"),
    ("Plant.mass.m=-1", r"Component 'Plant': .*; last FMU (message|error): \[(Error|Fatal)\] .*'mass\.m' = "
                        r"-1(\.0)?\b"),
])
def test_a_refused_value_is_named_in_the_fmus_own_words(ssp_archives: dict[str, Path], tmp_path: Path,
                                                        start: str, reason: str) -> None:
    proc = _cli("run", str(ssp_archives["example1_strategy1"]), "--start", start, "--stop-time", "0.01",
                "--output-file", str(tmp_path / "r.csv"), "--no-progress", cwd=tmp_path)
    line = one_error_line(proc.returncode, proc.stderr)
    assert re.search(reason, line), line
    assert "unknown error" not in line and "Traceback" not in line
