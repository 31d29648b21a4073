"""Bad system descriptions through the command line: one line naming file and element, status 1, no output.

Each case writes a broken (or hostile) SSD, SSV, FMU or SSP archive next to two
instances of the fault-injecting C FMU (:mod:`faultfmu`) and runs
``microraptor run`` on it.  Every case must end with exit status 1, exactly one
line on stderr (``microraptor: error: <file>:<line>: <element>: <what>``), no
traceback anywhere, and no result file.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import bounded
import pytest
from faultfmu import CONNECTORS, build_faulty_fmu

from orchestration.cli import main

ROOT = Path(__file__).resolve().parent.parent

SSD_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
          'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
          'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" '
          'xmlns:mr="urn:microraptor:ssp-annotations"')

XML_DECL = '<?xml version="1.0" encoding="UTF-8"?>'

ENTITY_BOMB = ('<!DOCTYPE bomb [<!ENTITY a "aaaaaaaaaa">'
               + "".join(f'<!ENTITY {chr(98 + k)} "{("&" + chr(97 + k) + ";") * 10}">' for k in range(8))
               + "]>")
"""A 'billion laughs' DTD: ``&i;`` would expand to 10^9 characters."""

BOMB_MEMORY = 512 * 1024**2  # bytes of address space a refused bomb runs within (an expanded one needs GiB)
"""Wall time within which a hostile file must be refused (expanding the bomb would take far longer)."""


def connectors_xml(extra: str = "") -> str:
    rows = "".join(f'<ssd:Connector name="{n}" kind="{k}"><ssc:{t}/></ssd:Connector>'
                   for n, k, t in CONNECTORS)
    return f"<ssd:Connectors>{rows}{extra}</ssd:Connectors>"


def ssd_text(*, a_source: str = "Faulty.fmu", a_name: str = "A", b_name: str = "B", a_extra: str = "",
             a_bindings: str = "", connections: str | None = None, system_extra: str = "",
             start: str = "0", stop: str = "1", step: str = "0.1") -> str:
    pb = f"<ssd:ParameterBindings>{a_bindings}</ssd:ParameterBindings>" if a_bindings else ""
    if connections is None:
        connections = '<ssd:Connection startElement="A" startConnector="y" endElement="B" endConnector="u"/>'
    return f"""{XML_DECL}
<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="pair">
  <ssd:System name="pair">
    <ssd:Elements>
      <ssd:Component name="{a_name}" source="{a_source}">{connectors_xml(a_extra)}{pb}</ssd:Component>
      <ssd:Component name="{b_name}" source="Faulty.fmu">{connectors_xml()}</ssd:Component>
    </ssd:Elements>
    <ssd:Connections>{connections}</ssd:Connections>
    {system_extra}
  </ssd:System>
  <ssd:DefaultExperiment startTime="{start}" stopTime="{stop}">
    <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
      <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm>
    </ssc:Annotation></ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def ssv_text(body: str, doctype: str = "") -> str:
    return (f'{XML_DECL}\n{doctype}<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
            f'SystemStructureParameterValues" version="1.0" name="set"><ssv:Parameters>{body}'
            "</ssv:Parameters></ssv:ParameterSet>\n")


def conn(se: str, sc: str, ee: str, ec: str, inner: str = "") -> str:
    return (f'<ssd:Connection startElement="{se}" startConnector="{sc}" endElement="{ee}" '
            f'endConnector="{ec}">{inner}</ssd:Connection>')


DELAY = ('<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:Delay/></ssc:Annotation>'
         "</ssd:Annotations>")


def inline(params: str) -> str:
    return ('<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="inline">'
            f"<ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>"
            "</ssd:ParameterBinding>")


def fmu_with_model_description(folder: Path, name: str, md: str | None) -> None:
    with zipfile.ZipFile(folder / name, "w") as zf:
        if md is not None:
            zf.writestr("modelDescription.xml", md)
        zf.writestr("binaries/linux64/readme.txt", "no binary")


def archive(folder: Path, members: dict[str, str | bytes], symlinks: dict[str, str] | None = None) -> Path:
    path = folder / "pair.ssp"
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        for name, target in (symlinks or {}).items():
            info = zipfile.ZipInfo(name)
            info.external_attr = (0o120777 << 16)
            zf.writestr(info, target)
    return path


# --------------------------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """Write the bad input into ``folder``; return (path to run, extra CLI args); expect ``pattern``."""

    make: Callable[[Path], tuple[Path, list[str]]]
    pattern: str
    escaped: str | None = None  # a file outside the folder that must not be created


def ssd_case(text: str | bytes | Callable[[Path], str], pattern: str, args: tuple[str, ...] = ()) -> Case:
    def make(folder: Path) -> tuple[Path, list[str]]:
        body = text(folder) if callable(text) else text
        p = folder / "pair.ssd"
        if isinstance(body, bytes):
            p.write_bytes(body)
        else:
            p.write_text(body)
        return p, list(args)
    return Case(make, pattern)


def with_files(files: dict[str, str], text: str, pattern: str, args: tuple[str, ...] = ()) -> Case:
    def make(folder: Path) -> tuple[Path, list[str]]:
        for name, body in files.items():
            (folder / name).write_text(body)
        (folder / "pair.ssd").write_text(text)
        return folder / "pair.ssd", list(args)
    return Case(make, pattern)


def with_fmu(name: str, md: str | None, text: str, pattern: str) -> Case:
    def make(folder: Path) -> tuple[Path, list[str]]:
        fmu_with_model_description(folder, name, md)
        (folder / "pair.ssd").write_text(text)
        return folder / "pair.ssd", []
    return Case(make, pattern)


def with_archive(members: dict[str, str], pattern: str, symlinks: dict[str, str] | None = None,
                 escaped: str | None = None) -> Case:
    def make(folder: Path) -> tuple[Path, list[str]]:
        return archive(folder, members, symlinks), []
    return Case(make, pattern, escaped)


def xxe_ssd(folder: Path) -> str:
    secret = folder.parent / "secret.txt"
    secret.write_text("TOP-SECRET")
    return ssd_text().replace(XML_DECL, f'{XML_DECL}\n<!DOCTYPE x [<!ENTITY e SYSTEM "file://{secret}">]>'
                              ).replace('<ssd:System name="pair">', '<ssd:System name="&e;">')


BOMB_SSD = ssd_text().replace(XML_DECL, f"{XML_DECL}\n{ENTITY_BOMB}").replace(
    '<ssd:System name="pair">', '<ssd:System name="&i;">')
FAULTY_MD_BOMB = f'{XML_DECL}\n{ENTITY_BOMB}<fmiModelDescription fmiVersion="2.0" modelName="&i;" guid="x"/>'

BAD_INPUTS: dict[str, Case] = {
    # not XML
    "not XML (text)": ssd_case("this is not XML at all <", r"pair\.ssd:1: not well-formed XML"),
    "not XML (binary)": ssd_case(b"\x00\xff\xfe garbage \x89PNG", r"pair\.ssd:1: not well-formed XML"),
    "not XML (truncated)": ssd_case(ssd_text()[:400], r"pair\.ssd:\d+: not well-formed XML"),
    # namespaces
    "wrong SSD namespace": ssd_case(
        ssd_text().replace("SSP1/SystemStructureDescription", "SSP1/SystemStructureDescriptio"),
        r"pair\.ssd:2: root element .*SystemStructureDescription is not ssd:SystemStructureDescription"),
    "no namespace": ssd_case(
        re.sub(r' xmlns:\w+="[^"]*"', "", ssd_text()).replace("ssd:", "").replace("ssc:", "").replace(
            "osp:", ""),
        r"pair\.ssd:2: root element SystemStructureDescription is not ssd:SystemStructureDescription"),
    "undeclared prefix": ssd_case(
        ssd_text().replace('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" ', ""),
        r"pair\.ssd:\d+: not well-formed XML: Namespace prefix ssc .* is not defined"),
    "element in a foreign namespace": ssd_case(
        ssd_text().replace('<ssd:Connections>', '<osp:Connections>').replace(
            '</ssd:Connections>', '</osp:Connections>'),
        r"pair\.ssd:\d+: schema violation: Element 'osp:Connections'"),
    # schema
    "schema-invalid (connector without kind)": ssd_case(
        ssd_text().replace('<ssd:Connector name="n" kind="output">', '<ssd:Connector name="n">', 1),
        r"pair\.ssd:\d+: schema violation: Element 'ssd:Connector': The attribute 'kind' is required"),
    "schema-invalid (unknown attribute value)": ssd_case(
        ssd_text().replace('kind="output"', 'kind="sideways"', 1),
        r"pair\.ssd:\d+: schema violation: Element 'ssd:Connector', attribute 'kind'"),
    # sources and FMU files
    "unknown component source": ssd_case(
        ssd_text(a_source="Nowhere.fmu"), r"pair\.ssd:\d+: Component 'A': source 'Nowhere.fmu' not found"),
    "network component source": ssd_case(
        ssd_text(a_source="https://example.invalid/Faulty.fmu"),
        r"pair\.ssd:\d+: Component 'A' source 'https://example.invalid/Faulty.fmu': only relative or file"),
    "FMU that is not a zip": with_files(
        {"Broken.fmu": "this is a text file"}, ssd_text(a_source="Broken.fmu"),
        r"pair\.ssd:\d+: Component 'A': .*Broken\.fmu is not an FMU \(not a zip archive"),
    "FMU without modelDescription": with_fmu(
        "Empty.fmu", None, ssd_text(a_source="Empty.fmu"),
        r"pair\.ssd:\d+: Component 'A': .*Empty\.fmu is not an FMU \(no modelDescription\.xml"),
    "FMU with malformed modelDescription": with_fmu(
        "Bad.fmu", "<fmiModelDescription", ssd_text(a_source="Bad.fmu"),
        r"pair\.ssd:\d+: Component 'A': .*Bad\.fmu: modelDescription\.xml:1: not well-formed XML"),
    # connectors and connections
    "connector missing in the FMU": ssd_case(
        ssd_text(a_extra='<ssd:Connector name="ghost" kind="output"><ssc:Real/></ssd:Connector>'),
        r"pair\.ssd:\d+: Component 'A': the FMU has no variable for connector 'ghost'"),
    "connector type differs from the FMU": ssd_case(
        ssd_text().replace('<ssd:Connector name="u" kind="input"><ssc:Real/>',
                           '<ssd:Connector name="u" kind="input"><ssc:Boolean/>', 1),
        r"pair\.ssd:\d+: Component 'A': connector 'u' is Boolean but the FMU variable is Real"),
    "connector kind differs from the FMU": ssd_case(
        ssd_text().replace('<ssd:Connector name="yf" kind="output">',
                           '<ssd:Connector name="yf" kind="input">', 1),
        r"pair\.ssd:\d+: Component 'A': connector 'yf' of kind 'input' but the FMU variable has causality "
        r"'output'"),
    "type mismatch across a connection": ssd_case(
        ssd_text(connections=conn("A", "n", "B", "u")),
        r"pair\.ssd:\d+: ssd:Connection A\.n -> B\.u: type mismatch Integer -> Real"),
    "output connected to output": ssd_case(
        ssd_text(connections=conn("A", "y", "B", "y")),
        r"pair\.ssd:\d+: ssd:Connection A\.y -> B\.y: end connector is of kind 'output', not an input"),
    "two sources into one input": ssd_case(
        ssd_text(connections=conn("A", "y", "B", "u") + conn("A", "yf", "B", "u")),
        r"pair\.ssd:\d+: ssd:Connection A\.yf -> B\.u: input B\.u already has a source \(A\.y -> B\.u"),
    "connection to an unknown element": ssd_case(
        ssd_text(connections=conn("A", "y", "C", "u")),
        r"pair\.ssd:\d+: ssd:Connection A\.y -> C\.u: unknown endElement 'C'"),
    "duplicate component names": ssd_case(
        ssd_text(b_name="A"), r"pair\.ssd:\d+: duplicate element name 'A'"),
    # parameters
    "binding to an unknown parameter": ssd_case(
        ssd_text(a_bindings=inline('<ssv:Parameter name="rat"><ssv:Real value="1"/></ssv:Parameter>')),
        r"pair\.ssd:\d+: parameter 'rat' matches no variable of Component 'A'", ("--strict-parameters",)),
    "binding to an unknown element": ssd_case(
        ssd_text(system_extra="").replace(
            '<ssd:Elements>',
            '<ssd:ParameterBindings>'
            + inline('<ssv:Parameter name="C.rate"><ssv:Real value="1"/></ssv:Parameter>')
            + '</ssd:ParameterBindings><ssd:Elements>'),
        r"pair\.ssd:\d+: C\.rate: matches no element", ("--strict-parameters",)),
    "binding to an output": ssd_case(
        ssd_text(a_bindings=inline('<ssv:Parameter name="y"><ssv:Real value="1"/></ssv:Parameter>')),
        r"pair\.ssd:\d+: A\.y \(causality output, variability continuous\) cannot be parameterised"),
    "parameter value of the wrong type (Real for Integer)": ssd_case(
        ssd_text(a_bindings=inline('<ssv:Parameter name="fault"><ssv:Real value="2.5"/></ssv:Parameter>')),
        r"pair\.ssd:\d+: A\.fault: value 2\.5 does not fit the variable's type Integer"),
    "parameter value of the wrong type (String for Real)": with_files(
        {"p.ssv": ssv_text('<ssv:Parameter name="rate"><ssv:String value="fast"/></ssv:Parameter>')},
        ssd_text(a_bindings='<ssd:ParameterBinding source="p.ssv"/>'),
        r"p\.ssv:\d+: A\.rate: value 'fast' does not fit the variable's type Real"),
    "parameter literal that is no number": with_files(
        {"p.ssv": ssv_text('<ssv:Parameter name="rate"><ssv:Real value="1,5"/></ssv:Parameter>')},
        ssd_text(a_bindings='<ssd:ParameterBinding source="p.ssv"/>'),
        r"p\.ssv:\d+: schema violation: Element 'ssv:Real', attribute 'value': '1,5' is not a valid value"),
    "parameter set that is not a parameter set": with_files(
        {"p.ssv": ssd_text()}, ssd_text(a_bindings='<ssd:ParameterBinding source="p.ssv"/>'),
        r"p\.ssv:2: root element ssd:SystemStructureDescription is not ssv:ParameterSet"),
    "missing parameter set": ssd_case(
        ssd_text(a_bindings='<ssd:ParameterBinding source="missing.ssv"/>'),
        r"missing\.ssv: cannot read"),
    # time
    "stop time before start time": ssd_case(
        ssd_text(start="2", stop="1"),
        r"pair\.ssd:\d+: ssd:DefaultExperiment stopTime must exceed startTime"),
    "stop time equal to start time": ssd_case(
        ssd_text(start="1", stop="1"),
        r"pair\.ssd:\d+: ssd:DefaultExperiment stopTime must exceed startTime"),
    "--stop-time before --start-time": ssd_case(
        ssd_text(), r"stop time 1(\.0)? s must be after the start time 5(\.0)? s", ("--start-time", "5")),
    "zero step size": ssd_case(
        ssd_text(step="0"), r"pair\.ssd:\d+: osp:FixedStepAlgorithm baseStepSize must be > 0"),
    "negative step size": ssd_case(
        ssd_text(step="-0.1"), r"pair\.ssd:\d+: osp:FixedStepAlgorithm baseStepSize must be > 0"),
    "non-numeric step size": ssd_case(
        ssd_text(step="fast"), r"pair\.ssd:\d+: osp:FixedStepAlgorithm needs a numeric baseStepSize"),
    "--step-size 0": ssd_case(ssd_text(), r"step size 0(\.0)? s must be positive", ("--step-size", "0")),
    "--step-size -1": ssd_case(ssd_text(), r"step size -1(\.0)? s must be positive", ("--step-size", "-1")),
    "--step-size nan": ssd_case(ssd_text(), r"step size nan s must be positive", ("--step-size", "nan")),
    "negative step size hint": ssd_case(
        ssd_text().replace(f"{connectors_xml()}</ssd:Component>",
                           f'{connectors_xml()}<ssd:Annotations>'
                           '<ssc:Annotation type="com.opensimulationplatform">'
                           '<osp:StepSizeHint value="-0.2"/></ssc:Annotation></ssd:Annotations>'
                           '</ssd:Component>',
                           1),
        r"pair\.ssd:\d+: Component 'A': osp:StepSizeHint value -0\.2 must be a positive number"),
    # algebraic loop
    "cycle with no declared way to break it": ssd_case(
        ssd_text(connections=conn("A", "yf", "B", "u") + conn("B", "yf", "A", "u")),
        r"pair\.ssd:\d+: algebraic loop A\.yf -> B\.yf -> A\.yf: .* no connection of it declares how to "
        r"break it \(annotate one with mr:Delay\)"),
    "self loop through feed-through": ssd_case(
        ssd_text(connections=conn("A", "yf", "A", "u")),
        r"pair\.ssd:\d+: algebraic loop A\.yf -> A\.yf"),
    # envelope annotation
    "bound on an unknown variable": ssd_case(
        ssd_text(system_extra='<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:Envelope>'
                              '<mr:Bound element="A" variable="speed" max="1"/></mr:Envelope>'
                              '</ssc:Annotation>'
                              '</ssd:Annotations>'),
        r"pair\.ssd:\d+: mr:Bound: Component 'A' has no variable 'speed'"),
    # archives
    "archive member escaping with ../": with_archive(
        {"SystemStructure.ssd": ssd_text(), "../escaped.txt": "x"},
        r"pair\.ssp: member '\.\./escaped\.txt' escapes the archive folder", escaped="escaped.txt"),
    "archive member escaping deeper": with_archive(
        {"SystemStructure.ssd": ssd_text(), "resources/../../escaped.txt": "x"},
        r"pair\.ssp: member 'resources/\.\./\.\./escaped\.txt' escapes the archive folder",
        escaped="escaped.txt"),
    "archive member with an absolute path": with_archive(
        {"SystemStructure.ssd": ssd_text(), "/tmp/escaped.txt": "x"},
        r"pair\.ssp: member '/tmp/escaped\.txt' escapes the archive folder"),
    "archive member that is a symbolic link": with_archive(
        {"SystemStructure.ssd": ssd_text()}, r"pair\.ssp: member 'resources/link' is a symbolic link",
        symlinks={"resources/link": "/etc/passwd"}),
    "archive source pointing outside": with_archive(
        {"SystemStructure.ssd": ssd_text(a_source="../Faulty.fmu")},
        r"SystemStructure\.ssd:\d+: Component 'A' source '\.\./Faulty\.fmu' points outside the SSP archive"),
    "archive without SystemStructure.ssd": with_archive(
        {"other.ssd": ssd_text()}, r"pair\.ssp: archive has no SystemStructure\.ssd at its root"),
    "archive that is not a zip": ssd_case(
        "x", r"pair\.ssp is not an SSP \(not a zip archive"),
    # hostile XML
    "XML external entity in the SSD": ssd_case(
        xxe_ssd, r"pair\.ssd:2: a DOCTYPE declaration is not allowed"),
    "entity-expansion bomb in the SSD": ssd_case(
        BOMB_SSD, r"pair\.ssd:2: a DOCTYPE declaration is not allowed"),
    "entity-expansion bomb in an SSV": with_files(
        {"p.ssv": ssv_text('<ssv:Parameter name="rate"><ssv:Real value="&i;"/></ssv:Parameter>',
                           ENTITY_BOMB)},
        ssd_text(a_bindings='<ssd:ParameterBinding source="p.ssv"/>'),
        r"p\.ssv:2: a DOCTYPE declaration is not allowed"),
    "entity-expansion bomb in an FMU's modelDescription": with_fmu(
        "Bomb.fmu", FAULTY_MD_BOMB, ssd_text(a_source="Bomb.fmu"),
        r"pair\.ssd:\d+: Component 'A': .*Bomb\.fmu: modelDescription\.xml:2: a DOCTYPE declaration"),
}

# the archive cases run the .ssp, the "archive that is not a zip" case needs its file named .ssp
_NOT_ZIP = BAD_INPUTS["archive that is not a zip"]


def _not_zip(folder: Path) -> tuple[Path, list[str]]:
    p = folder / "pair.ssp"
    p.write_text("this is not a zip")
    return p, []


BAD_INPUTS["archive that is not a zip"] = Case(_not_zip, _NOT_ZIP.pattern)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_faulty_fmu(tmp_path_factory.mktemp("faulty"))


@pytest.fixture()
def folder(tmp_path: Path, faulty: Path) -> Path:
    d = tmp_path / "sys"
    d.mkdir()
    (d / "Faulty.fmu").write_bytes(faulty.read_bytes())
    return d


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_gives_one_line_status_1_and_no_output(folder: Path, case: str,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    c = BAD_INPUTS[case]
    path, args = c.make(folder)
    out = folder / "result.csv"
    code = main(["run", str(path), "--output-file", str(out), "--no-progress", *args])
    text, err = capsys.readouterr()
    assert code == 1, (text, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("microraptor: error: "), err
    assert "Traceback" not in err + text and "internal error" not in err, err
    assert re.search(c.pattern, lines[0]), lines[0]
    assert not out.exists(), "a bad input must not leave a result file"
    if c.escaped:
        assert not (folder.parent / c.escaped).exists() and not (folder / c.escaped).exists()
    assert "TOP-SECRET" not in err


def test_validate_reports_the_algebraic_loop_too(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    BAD_INPUTS["cycle with no declared way to break it"].make(folder)
    code = main(["validate", str(folder / "pair.ssd")])
    _, err = capsys.readouterr()
    assert code == 1 and "algebraic loop A.yf -> B.yf -> A.yf" in err


def test_an_unknown_parameter_is_ignored_with_a_warning(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SSP 1.0 section 5.2.3: a value whose name matches no variable is not applied (the default)."""
    BAD_INPUTS["binding to an unknown parameter"].make(folder)
    out = folder / "r.csv"
    code = main(["run", str(folder / "pair.ssd"), "--output-file", str(out), "--no-progress", "--quiet"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert out.exists()
    assert re.search(r"parameter 'rat' matches no variable of Component 'A'; did you mean 'rate'\?", err), err


def test_a_loop_broken_by_a_declared_delay_runs(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A.yf -> B.u -> B.yf -> A.u with mr:Delay on B -> A: A sees B's output one step late."""
    text = ssd_text(connections=conn("A", "yf", "B", "u") + conn("B", "yf", "A", "u", DELAY))
    (folder / "pair.ssd").write_text(text)
    out = folder / "r.csv"
    code = main(["run", str(folder / "pair.ssd"), "--start", "A.y0=1", "--output-file", str(out),
                 "--no-progress", "--quiet"])
    assert code == 0, capsys.readouterr().err
    from orchestration.results import read_csv

    r = read_csv(out)
    # initialisation: A.u keeps its start 0 (delayed), so A.yf = 1, B.u = 1, B.yf = B.u + B.y = 1
    assert r["A.yf"][0] == 1.0 and r["B.yf"][0] == 1.0
    # y' = u (rate 0), Euler with h = 0.1: A.y grows by 0.1 * A.u each step
    for k in range(len(r) - 1):
        assert r["A.y"][k + 1] == pytest.approx(r["A.y"][k] + 0.1 * (r["A.yf"][k + 1] - r["A.y"][k + 1]),
                                                rel=1e-12)


def test_feedback_without_feedthrough_is_not_a_loop(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = ssd_text(connections=conn("A", "y", "B", "u") + conn("B", "y", "A", "u"))
    (folder / "pair.ssd").write_text(text)
    code = main(["run", str(folder / "pair.ssd"), "--output-file", str(folder / "r.csv"), "--no-progress",
                 "--quiet"])
    assert code == 0, capsys.readouterr().err


def test_command_line_process_prints_no_traceback(folder: Path) -> None:
    """The console entry point in its own process: status 1 and one line for three kinds of bad input."""
    cases = ("not XML (text)", "FMU that is not a zip", "cycle with no declared way to break it")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for case in cases:
        path, args = BAD_INPUTS[case].make(folder)
        proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "run", str(path), "--no-progress",
                               "--output-file", str(folder / "r.csv"), *args],
                              capture_output=True, text=True, env=env, cwd=folder, timeout=120)
        assert proc.returncode == 1, proc
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert re.search(BAD_INPUTS[case].pattern, proc.stderr), proc.stderr
        assert not (folder / "r.csv").exists()


@pytest.mark.parametrize("case", [c for c in BAD_INPUTS if "bomb" in c])
def test_an_entity_bomb_is_refused_within_a_bounded_process(folder: Path, case: str) -> None:
    """The refusal costs nothing: the command runs in a child held to ``BOMB_MEMORY`` of address space."""
    c = BAD_INPUTS[case]
    path, args = c.make(folder)
    proc = bounded.cli(["run", str(path), "--output-file", str(folder / "result.csv"), "--no-progress", *args],
                       folder, bounded.Bounds(memory=BOMB_MEMORY, seconds=120.0))
    assert re.search(c.pattern, bounded.one_error_line(proc))
    assert not (folder / "result.csv").exists()
