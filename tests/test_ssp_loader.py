"""SSD/SSV loader: bindings and their precedence, transformations, schema and structure errors, archives."""

from __future__ import annotations

import math
import re
import zipfile
from pathlib import Path

import pytest
from cfmu import build_filter_fmu, have_gcc

from orchestration import ssp
from orchestration.errors import SspError
from orchestration.run import simulate

SSD_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
          'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
          'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
          'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
          'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" '
          'xmlns:mr="urn:microraptor:ssp-annotations"')

FILTER_CONNECTORS = """
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real{u_unit}/></ssd:Connector>
          <ssd:Connector name="enable" kind="input"><ssc:Boolean/></ssd:Connector>
          <ssd:Connector name="y" kind="output"><ssc:Real{y_unit}/></ssd:Connector>
          <ssd:Connector name="n" kind="output"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="above" kind="output"><ssc:Boolean/></ssd:Connector>
        </ssd:Connectors>"""

EXACT = 1e-15
"""Relative tolerance for values that go through the same floating-point operations."""


def inline_set(values: dict[str, float]) -> str:
    pars = "".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                   for k, v in values.items())
    return (f'<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="inline">'
            f'<ssv:Parameters>{pars}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
            f'</ssd:ParameterBinding>')


def ssd_text(*, a_bindings: str = "", b_bindings: str = "", sys_bindings: str = "",
             connection_extra: str = "", extra_connections: str = "", units: str = "",
             u_unit: str = "", y_unit: str = "",
             order: str = "", source: str = "Filter.fmu", stop: float = 1.0, step: float = 0.1) -> str:
    def comp(name: str, bindings: str, src: str = source) -> str:
        pb = f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>" if bindings else ""
        return (f'<ssd:Component name="{name}" source="{src}">'
                f'{FILTER_CONNECTORS.format(u_unit=u_unit, y_unit=y_unit)}{pb}</ssd:Component>')
    sys_pb = f"<ssd:ParameterBindings>{sys_bindings}</ssd:ParameterBindings>" if sys_bindings else ""
    ann = (f'<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:ExecutionOrder>{order}'
           f'</mr:ExecutionOrder></ssc:Annotation></ssd:Annotations>') if order else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="pair">
  <ssd:System name="pair">
    {sys_pb}
    <ssd:Elements>
      {comp("A", a_bindings)}
      {comp("B", b_bindings)}
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="A" startConnector="y" endElement="B" endConnector="u">{connection_extra}
      </ssd:Connection>
      {extra_connections}
    </ssd:Connections>
    {ann}
  </ssd:System>
  {units}
  <ssd:DefaultExperiment startTime="0" stopTime="{stop!r}">
    <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
      <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step!r}"/></osp:Algorithm>
    </ssc:Annotation></ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def ssv_text(values: dict[str, float], name: str = "set") -> str:
    pars = "".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                   for k, v in values.items())
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet '
            f'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" '
            f'name="{name}"><ssv:Parameters>{pars}</ssv:Parameters></ssv:ParameterSet>\n')


@pytest.fixture(scope="module")
def filter_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not have_gcc():
        pytest.fail("gcc is needed to build the test FMU")
    return build_filter_fmu(tmp_path_factory.mktemp("cfmu"))


@pytest.fixture()
def folder(tmp_path: Path, filter_fmu: Path) -> Path:
    (tmp_path / "Filter.fmu").write_bytes(filter_fmu.read_bytes())
    return tmp_path


def write(folder: Path, text: str, name: str = "pair.ssd") -> Path:
    p = folder / name
    p.write_text(text)
    return p


def value(structure: ssp.SystemStructure, comp: str, name: str) -> object:
    return structure.component(comp).parameters[name].value


# ----------------------------------------------------------------------------- bindings
def test_component_bindings_later_wins(folder: Path) -> None:
    (folder / "slow.ssv").write_text(ssv_text({"tau": 2.0, "thr": 0.25}))
    text = ssd_text(a_bindings='<ssd:ParameterBinding source="slow.ssv"/>' + inline_set({"tau": 0.3}))
    s = ssp.load(write(folder, text))
    assert value(s, "A", "tau") == 0.3  # the later (inline) binding wins
    assert value(s, "A", "thr") == 0.25  # what only the first one sets stays
    assert s.component("B").parameters == {}


def test_system_binding_wins_over_component_binding(folder: Path) -> None:
    text = ssd_text(a_bindings=inline_set({"tau": 0.3}),
                    sys_bindings=inline_set({"A.tau": 0.7, "B.thr": 0.9}))
    s = ssp.load(write(folder, text))
    assert value(s, "A", "tau") == 0.7
    assert value(s, "B", "thr") == 0.9


def test_prefix_and_parameter_mapping_with_transformation(folder: Path) -> None:
    mapping = ('<ssd:ParameterMapping><ssm:ParameterMapping version="1.0">'
               '<ssm:MappingEntry source="B.time_constant_ms" target="B.tau">'
               '<ssc:LinearTransformation factor="0.001"/></ssm:MappingEntry>'
               '</ssm:ParameterMapping></ssd:ParameterMapping>')
    binding = ('<ssd:ParameterBinding prefix="B."><ssd:ParameterValues>'
               '<ssv:ParameterSet version="1.0" name="ms"><ssv:Parameters>'
               '<ssv:Parameter name="time_constant_ms"><ssv:Real value="250"/></ssv:Parameter>'
               '<ssv:Parameter name="thr"><ssv:Real value="0.125"/></ssv:Parameter>'
               f'</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>{mapping}</ssd:ParameterBinding>')
    s = ssp.load(write(folder, ssd_text(sys_bindings=binding)))
    assert value(s, "B", "tau") == pytest.approx(0.25, rel=EXACT)
    # with a mapping only the mapped values are applied: 'B.thr' has no entry
    assert "thr" not in s.component("B").parameters
    assert s.component("A").parameters == {}


SSM_NS = 'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" ' \
         'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"'


def ssm_text(entries: str) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssm:ParameterMapping {SSM_NS} version="1.0">{entries}'
            '</ssm:ParameterMapping>\n')


def mapped_binding(parameters: str, mapping: str, prefix: str = "") -> str:
    """A binding with inline values (ssv:Parameter elements) and a mapping (inline entries or source='x.ssm')."""
    pm = (f'<ssd:ParameterMapping source="{mapping}"/>' if mapping.endswith(".ssm") else
          f'<ssd:ParameterMapping><ssm:ParameterMapping version="1.0">{mapping}</ssm:ParameterMapping>'
          '</ssd:ParameterMapping>')
    pre = f' prefix="{prefix}"' if prefix else ""
    return (f'<ssd:ParameterBinding{pre}><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="v">'
            f'<ssv:Parameters>{parameters}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>{pm}'
            '</ssd:ParameterBinding>')


def par(name: str, typ: str, text: str) -> str:
    return f'<ssv:Parameter name="{name}"><ssv:{typ} value="{text}"/></ssv:Parameter>'


def test_an_ssm_file_maps_one_source_to_several_targets_with_each_type_of_transformation(folder: Path) -> None:
    (folder / "m.ssm").write_text(ssm_text(
        '<ssm:MappingEntry source="t_ms" target="A.tau"><ssc:LinearTransformation factor="0.001"/>'
        '</ssm:MappingEntry>'
        '<ssm:MappingEntry source="t_ms" target="B.tau"><ssc:LinearTransformation factor="0.002" offset="0.1"/>'
        '</ssm:MappingEntry>'
        '<ssm:MappingEntry source="on" target="A.enable"><ssc:BooleanMappingTransformation>'
        '<ssc:MapEntry source="true" target="false"/></ssc:BooleanMappingTransformation></ssm:MappingEntry>'
        '<ssm:MappingEntry source="gain" target="A.k"><ssc:IntegerMappingTransformation>'
        '<ssc:MapEntry source="1" target="3"/><ssc:MapEntry source="2" target="5"/>'
        '</ssc:IntegerMappingTransformation></ssm:MappingEntry>'
        '<ssm:MappingEntry source="gain" target="B.k"/>'
        '<ssm:MappingEntry source="mode" target="A.label"><ssc:EnumerationMappingTransformation>'
        '<ssc:MapEntry source="fast" target="slow"/></ssc:EnumerationMappingTransformation></ssm:MappingEntry>'))
    binding = mapped_binding(par("t_ms", "Real", "250") + par("on", "Boolean", "true")
                             + par("gain", "Integer", "2") + par("mode", "Enumeration", "fast")
                             + par("unmapped", "Real", "9"), "m.ssm")
    s = ssp.load(write(folder, ssd_text(sys_bindings=binding)))
    assert value(s, "A", "tau") == pytest.approx(0.25, rel=EXACT)
    assert value(s, "B", "tau") == pytest.approx(0.6, rel=EXACT)
    assert value(s, "A", "enable") is False
    assert (value(s, "A", "k"), value(s, "B", "k")) == (5, 2)  # one source, two targets, one transformed
    assert value(s, "A", "label") == "slow"
    assert not any("unmapped" in n for c in s.components for n in c.parameters)
    assert s.unbound == ()


def test_two_sources_onto_one_target_are_refused_naming_the_file_and_the_names(folder: Path) -> None:
    (folder / "m.ssm").write_text(ssm_text('<ssm:MappingEntry source="a" target="A.tau"/>\n'
                                           '<ssm:MappingEntry source="b" target="A.tau"/>'))
    binding = mapped_binding(par("a", "Real", "1") + par("b", "Real", "2"), "m.ssm")
    with pytest.raises(SspError, match=r"m\.ssm:\d+: ssm:MappingEntry 'b' -> 'A\.tau': 'a' is already mapped to "
                                       r"it \(line \d+\); several parameters must not be mapped to one name"):
        ssp.load(write(folder, ssd_text(sys_bindings=binding)))


@pytest.mark.parametrize(("entry", "values", "pattern"), [
    ('<ssm:MappingEntry source="x" target="A.k"><ssc:LinearTransformation factor="2"/></ssm:MappingEntry>',
     par("x", "Integer", "3"), r"'x' -> 'A\.k': a LinearTransformation cannot transform the Integer value 3"),
    ('<ssm:MappingEntry source="x" target="A.k"><ssc:BooleanMappingTransformation>'
     '<ssc:MapEntry source="true" target="false"/></ssc:BooleanMappingTransformation></ssm:MappingEntry>',
     par("x", "Integer", "3"), r"a BooleanMappingTransformation cannot transform the Integer value 3"),
    ('<ssm:MappingEntry source="x" target="A.k"><ssc:IntegerMappingTransformation>'
     '<ssc:MapEntry source="1" target="2"/><ssc:MapEntry source="1" target="3"/>'
     '</ssc:IntegerMappingTransformation></ssm:MappingEntry>',
     par("x", "Integer", "1"), r"ssc:IntegerMappingTransformation maps the source value '1' twice"),
])
def test_a_mapping_transformation_that_does_not_fit_is_refused(folder: Path, entry: str, values: str,
                                                               pattern: str) -> None:
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: .*" + pattern):
        ssp.load(write(folder, ssd_text(sys_bindings=mapped_binding(values, entry))))


def test_a_mapping_entry_with_no_value_is_a_warning_with_the_closest_names(folder: Path) -> None:
    binding = mapped_binding(par("tau_s", "Real", "0.2"),
                             '<ssm:MappingEntry source="tau_ss" target="A.tau"/>'
                             '<ssm:MappingEntry source="tau_s" target="B.tau"/>')
    s = ssp.load(write(folder, ssd_text(sys_bindings=binding)))
    assert "tau" not in s.component("A").parameters and value(s, "B", "tau") == 0.2
    assert len(s.warnings) == 1
    assert re.search(r"pair\.ssd:\d+: ssm:MappingEntry 'tau_ss' -> 'A\.tau': the parameter set .* has no value "
                     r"'tau_ss'; did you mean 'tau_s'\?; nothing is mapped to 'A\.tau'", s.warnings[0]), s.warnings


def test_unknown_hierarchical_names_are_listed_not_bound(folder: Path) -> None:
    s = ssp.load(write(folder, ssd_text(sys_bindings=inline_set({"Nobody.tau": 1.0}))))
    assert any("Nobody.tau" in u for u in s.unbound)
    assert all(c.parameters == {} for c in s.components)


def test_binding_changes_the_result(folder: Path) -> None:
    h, tau_default, tau_bound = 0.1, 0.5, 0.05
    base = ssd_text()
    bound = ssd_text(sys_bindings=inline_set({"A.tau": tau_bound}))
    runs = []
    for name, text in (("base.ssd", base), ("bound.ssd", bound)):
        s = ssp.load(write(folder, text, name))
        runs.append(simulate(s, start_values=[ssp.parse_start_value("A.u=1")], progress=False).result)
    for r, tau in zip(runs, (tau_default, tau_bound), strict=True):
        # exact discretisation of y' = (1 - y) / tau from y = 0: y(t) = 1 - exp(-t / tau)
        expected = 1.0 - math.exp(-h / tau)
        assert r["A.y"][1] == pytest.approx(expected, rel=1e-12)
    assert runs[0]["A.y"][1] != pytest.approx(runs[1]["A.y"][1], rel=1e-3)


# ----------------------------------------------------------------------------- transformations
def test_linear_transformation_scales_the_value(folder: Path) -> None:
    factor, offset = 2.5, -0.75
    text = ssd_text(connection_extra=f'<ssc:LinearTransformation factor="{factor}" offset="{offset}"/>')
    s = ssp.load(write(folder, text))
    r = simulate(s, start_values=[ssp.parse_start_value("A.u=1")], variables={"A": ["y"], "B": ["u"]},
                 progress=False).result
    assert len(r) == 11
    for ya, ub in zip(r["A.y"], r["B.u"], strict=True):
        assert ub == pytest.approx(factor * ya + offset, rel=EXACT, abs=EXACT)
    assert r["A.y"][-1] > 0.5  # a transformation of a moving signal, not of zeros


def test_unit_conversion_between_defined_units(folder: Path) -> None:
    units = ('<ssd:Units><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
             '<ssc:Unit name="cm"><ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit></ssd:Units>')
    text = ssd_text(units=units, y_unit=' unit="m"', u_unit=' unit="cm"')
    s = ssp.load(write(folder, text))
    r = simulate(s, start_values=[ssp.parse_start_value("A.u=1")], variables={"A": ["y"], "B": ["u"]},
                 progress=False).result
    assert r["B.u"][-1] == pytest.approx(100.0 * r["A.y"][-1], rel=1e-14)


def test_undefined_differing_units_are_an_error(folder: Path) -> None:
    text = ssd_text(y_unit=' unit="m"', u_unit=' unit="ft"')
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: ssd:Connection A\.y -> B\.u: units 'm' and 'ft'"):
        ssp.load(write(folder, text))


# ----------------------------------------------------------------------------- errors
def test_malformed_xml_names_file_and_line(folder: Path) -> None:
    text = ssd_text().replace("</ssd:Elements>", "</ssd:Element>")
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: not well-formed XML"):
        ssp.load(write(folder, text))


def test_schema_violation_names_the_element(folder: Path) -> None:
    text = ssd_text().replace('<ssd:Connector name="n" kind="output">', '<ssd:Connector name="n">')
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: schema violation: .*ssd:Connector.*kind"):
        ssp.load(write(folder, text))


def test_schema_invalid_ssv_names_the_ssv_file(folder: Path) -> None:
    (folder / "bad.ssv").write_text(ssv_text({"tau": 1.0}).replace(' version="1.0" name=', " name="))
    text = ssd_text(a_bindings='<ssd:ParameterBinding source="bad.ssv"/>')
    with pytest.raises(SspError, match=r"bad\.ssv:\d+: schema violation: .*ParameterSet.*version"):
        ssp.load(write(folder, text))


def test_doctype_and_entities_are_refused(folder: Path) -> None:
    secret = folder / "secret.txt"
    secret.write_text("do-not-read")
    text = ssd_text().replace('<?xml version="1.0" encoding="UTF-8"?>',
                              f'<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY e SYSTEM "file://{secret}">]>')
    text = text.replace('name="pair">', 'name="&e;">', 1)
    with pytest.raises(SspError, match="DOCTYPE|external entity") as info:
        ssp.load(write(folder, text))
    assert "do-not-read" not in str(info.value)


STRUCTURE_ERRORS = {
    "unknown connector": (
        dict(extra_connections='<ssd:Connection startElement="A" startConnector="nope" endElement="B" '
                               'endConnector="enable"/>'),
        r"ssd:Connection A\.nope -> B\.enable: element 'A' has no connector 'nope'"),
    "unknown element": (
        dict(extra_connections='<ssd:Connection startElement="C" startConnector="y" endElement="B" '
                               'endConnector="enable"/>'),
        r"unknown startElement 'C'"),
    "type mismatch": (
        dict(extra_connections='<ssd:Connection startElement="A" startConnector="n" endElement="B" '
                               'endConnector="enable"/>'),
        r"A\.n -> B\.enable: type mismatch Integer -> Boolean"),
    "output to output": (
        dict(extra_connections='<ssd:Connection startElement="A" startConnector="above" endElement="B" '
                               'endConnector="above"/>'),
        r"A\.above -> B\.above: end connector is of kind 'output', not an input \(output -> output\?\)"),
    "two sources": (
        dict(extra_connections='<ssd:Connection startElement="B" startConnector="y" endElement="B" '
                               'endConnector="u"/>'),
        r"B\.y -> B\.u: input B\.u already has a source \(A\.y -> B\.u"),
    "transformation on Boolean": (
        dict(extra_connections='<ssd:Connection startElement="A" startConnector="above" endElement="B" '
                               'endConnector="enable"><ssc:LinearTransformation factor="2"/>'
                               '</ssd:Connection>'),
        r"LinearTransformation on a Boolean connection"),
    "bad order": (dict(order="A C"), r"mr:ExecutionOrder names unknown element\(s\) C"),
}


@pytest.mark.parametrize("case", list(STRUCTURE_ERRORS))
def test_structure_errors_name_file_line_and_element(folder: Path, case: str) -> None:
    kwargs, pattern = STRUCTURE_ERRORS[case]
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: .*" + pattern):
        ssp.load(write(folder, ssd_text(**kwargs)))


def test_duplicate_component_names(folder: Path) -> None:
    text = ssd_text().replace('name="B"', 'name="A"')
    with pytest.raises(SspError, match=r"pair\.ssd:\d+: duplicate element name 'A'"):
        ssp.load(write(folder, text))


def test_missing_fmu_is_named_but_optional_for_inspection(folder: Path) -> None:
    text = ssd_text(source="Missing.fmu")
    with pytest.raises(SspError, match=r"Component 'A': source 'Missing.fmu' not found"):
        ssp.load(write(folder, text))
    s = ssp.load(folder / "pair.ssd", check_sources=False)
    assert [c.name for c in s.components] == ["A", "B"]


def test_execution_order_annotation_and_default(folder: Path) -> None:
    assert ssp.load(write(folder, ssd_text())).order == ("A", "B")
    assert ssp.load(write(folder, ssd_text(order="B A"))).order == ("B", "A")


# ----------------------------------------------------------------------------- inputs and archives
def test_folder_input_finds_the_only_ssd_and_refuses_ambiguity(folder: Path) -> None:
    write(folder, ssd_text())
    assert ssp.load(folder).ssd_path.name == "pair.ssd"
    write(folder, ssd_text(), "other.ssd")
    with pytest.raises(SspError, match="several .ssd files"):
        ssp.load(folder)


def test_ssp_archive_with_resources_runs(tmp_path: Path, filter_fmu: Path) -> None:
    text = ssd_text(source="resources/Filter.fmu",
                    a_bindings='<ssd:ParameterBinding source="resources/a.ssv"/>')
    archive = tmp_path / "pair.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("SystemStructure.ssd", text)
        zf.write(filter_fmu, "resources/Filter.fmu")
        zf.writestr("resources/a.ssv", ssv_text({"tau": 0.05}))
    s = ssp.load(archive)
    assert value(s, "A", "tau") == 0.05
    r = simulate(s, start_values=[ssp.parse_start_value("A.u=1")], progress=False).result
    assert r["A.y"][1] == pytest.approx(1.0 - math.exp(-0.1 / 0.05), rel=1e-12)


@pytest.mark.parametrize("member", ["../evil.txt", "/abs/evil.txt", "resources/../../evil.txt"])
def test_archive_members_cannot_escape(tmp_path: Path, member: str) -> None:
    archive = tmp_path / "bad.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd_text())
        zf.writestr(member, "x")
    dest = tmp_path / "x" / "y"
    with pytest.raises(SspError, match="escapes the archive"):
        ssp.load(archive, extract_dir=dest)
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "x" / "evil.txt").exists()


def test_component_source_cannot_point_outside_the_archive(tmp_path: Path) -> None:
    archive = tmp_path / "out.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd_text(source="../Filter.fmu"))
    with pytest.raises(SspError, match="points outside the SSP archive"):
        ssp.load(archive, check_sources=False)


def test_network_sources_are_refused(folder: Path) -> None:
    with pytest.raises(SspError, match="no network"):
        ssp.load(write(folder, ssd_text(source="http://example.invalid/Filter.fmu")))


# ----------------------------------------------------------------------------- time
@pytest.mark.parametrize(("text", "ns"), [("0.01", 10_000_000), ("280", 280_000_000_000), ("1e-9", 1),
                                          ("0.1", 100_000_000)])
def test_seconds_to_ns_is_exact_for_decimal_strings(text: str, ns: int) -> None:
    assert ssp.seconds_to_ns(text) == ns
    assert ssp.seconds_to_ns(float(text)) == ns


# ----------------------------------------------------------------------------- names and nested systems
@pytest.mark.parametrize("path", [("Plant",), ("Sub", "B"), ("wing.left", "flap"), ('say "hi"',), ("",),
                                  ('".', '"'), ("a..b", ".", "c")])
def test_element_paths_round_trip(path: tuple[str, ...]) -> None:
    name = ssp.element_path_name(path)
    assert ssp.split_element_path(name) == path
    assert ssp.split_column(f"{name}.v.x[1]", [name, "other"]) == (name, "v.x[1]")


def test_flat_names_without_dots_are_ssp_hierarchical_names() -> None:
    assert ssp.element_path_name(("Sub", "B")) == "Sub.B"
    assert ssp.element_path_name(("a.b", "c")) == '"a.b".c'
    assert ssp.split_column("Sub.B.mass.m", ["Sub", "Sub.B"]) == ("Sub", "B.mass.m")  # the first whole match
    assert ssp.split_column("Nobody.y", ["Sub.B"]) is None


@pytest.mark.parametrize("text", ['"a', 'a"b', '"a"b', "a.", ".a", '"a"".b'])
def test_malformed_element_paths_are_refused(text: str) -> None:
    with pytest.raises(SspError, match="is not an element path"):
        ssp.split_element_path(text)


def nested_text(*, sub_connectors: str = '<ssd:Connector name="u_in" kind="input"><ssc:Real/></ssd:Connector>'
                '<ssd:Connector name="y_out" kind="output"><ssc:Real/></ssd:Connector>',
                sub_connections: str = '<ssd:Connection startConnector="u_in" endElement="B" endConnector="u"/>'
                '<ssd:Connection startElement="B" startConnector="y" endConnector="y_out"/>',
                top_connections: str = '<ssd:Connection startElement="A" startConnector="y" endElement="Sub" '
                'endConnector="u_in"/>', sub_extra: str = "", top_extra: str = "", elements_extra: str = "",
                enumerations: str = "") -> str:
    comp = f'<ssd:Component name="{{}}" source="Filter.fmu">{FILTER_CONNECTORS.format(u_unit="", y_unit="")}' \
           '</ssd:Component>'
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="nested">
  <ssd:System name="top">
    <ssd:Elements>
      {comp.format("A")}
      <ssd:System name="Sub">
        <ssd:Connectors>{sub_connectors}</ssd:Connectors>
        <ssd:Elements>{comp.format("B")}{comp.format("C")}</ssd:Elements>
        <ssd:Connections>{sub_connections}</ssd:Connections>
        {sub_extra}
      </ssd:System>
      {elements_extra}
    </ssd:Elements>
    <ssd:Connections>{top_connections}</ssd:Connections>
    {top_extra}
  </ssd:System>
  {enumerations}
</ssd:SystemStructureDescription>
"""


NESTED_ERRORS = {
    "unknown system connector": (
        dict(sub_connections='<ssd:Connection startConnector="u_inn" endElement="B" endConnector="u"/>'),
        r"ssd:Connection u_inn -> B\.u: system 'Sub' has no connector 'u_inn'; did you mean 'u_in'\?"),
    "unknown connector of a nested system": (
        dict(top_connections='<ssd:Connection startElement="A" startConnector="y" endElement="Sub" '
                             'endConnector="nope"/>'),
        r"ssd:Connection A\.y -> Sub\.nope: element 'Sub' has no connector 'nope'"),
    "no data flow between two outputs": (
        dict(sub_connections='<ssd:Connection startElement="B" startConnector="y" endConnector="u_in"/>'),
        r"ssd:Connection B\.y -> u_in: no data can flow between a connector of kind 'output' and one of kind "
        r"'input' of system 'Sub'"),
    "a loop of system connectors": (
        dict(sub_connections='<ssd:Connection startConnector="u_in" endConnector="y_out"/>',
             top_connections='<ssd:Connection startElement="Sub" startConnector="y_out" endElement="Sub" '
                             'endConnector="u_in"/>'),
        r"the connections through system connector Sub\.\w+ form a loop that passes no component"),
    "signal dictionaries": (
        dict(elements_extra='<ssd:SignalDictionaryReference name="bus" dictionary="d"/>'),
        r"ssd:SignalDictionaryReference 'bus': signal dictionaries are not supported"),
    "an untyped system connector between types that differ": (
        dict(sub_connectors='<ssd:Connector name="u_in" kind="input"/>'
                            '<ssd:Connector name="y_out" kind="output"><ssc:Real/></ssd:Connector>',
             sub_connections='<ssd:Connection startConnector="u_in" endElement="B" endConnector="u"/>',
             top_connections='<ssd:Connection startElement="A" startConnector="n" endElement="Sub" '
                             'endConnector="u_in"/>'),
        r"ssd:Connection u_in -> B\.u: type mismatch Integer -> Real \(from A\.n\)"),
    "an enumeration mapping on undeclared types": (
        dict(top_connections='<ssd:Connection startElement="A" startConnector="y" endElement="Sub" '
                             'endConnector="u_in"><ssc:EnumerationMappingTransformation><ssc:MapEntry '
                             'source="a" target="b"/></ssc:EnumerationMappingTransformation></ssd:Connection>'),
        r"an EnumerationMappingTransformation needs two Enumeration connectors whose types are declared"),
}


@pytest.mark.parametrize("case", list(NESTED_ERRORS))
def test_nested_structure_errors_name_file_line_and_connection(folder: Path, case: str) -> None:
    kwargs, pattern = NESTED_ERRORS[case]
    with pytest.raises(SspError, match=r"nested\.ssd:\d+: .*" + pattern):
        ssp.load(write(folder, nested_text(**kwargs), "nested.ssd"))


def test_nested_order_envelope_and_a_value_for_an_output_connector(folder: Path) -> None:
    sub_extra = ('<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:ExecutionOrder>C B'
                 '</mr:ExecutionOrder></ssc:Annotation><ssc:Annotation type="org.microraptor.cosim"><mr:Envelope>'
                 '<mr:Bound element="B" variable="y" max="10"/></mr:Envelope></ssc:Annotation></ssd:Annotations>')
    top_extra = ('<ssd:Annotations><ssc:Annotation type="org.microraptor.cosim"><mr:ExecutionOrder>Sub A'
                 '</mr:ExecutionOrder></ssc:Annotation></ssd:Annotations>')
    text = nested_text(sub_extra=sub_extra, top_extra=top_extra).replace(
        '<ssd:System name="top">', '<ssd:System name="top"><ssd:ParameterBindings>'
        + inline_set({"Sub.y_out": 1.0}) + "</ssd:ParameterBindings>")
    s = ssp.load(write(folder, text, "nested.ssd"))
    assert s.order == ("Sub.C", "Sub.B", "A")
    assert [(b.element, b.variable, b.max) for b in s.bounds] == [("Sub.B", "y", 10.0)]
    assert len(s.warnings) == 1 and re.search(
        r"nested\.ssd:\d+: Sub\.y_out: system connector Sub\.y_out feeds no component variable", s.warnings[0])
    assert [n.flat_name for n in s.systems] == ["", "Sub"]
    assert s.systems[1].elements == (("Component", "B"), ("Component", "C"))


def test_an_enumeration_mapping_on_a_connection_maps_the_items_values(folder: Path) -> None:
    enums = ('<ssd:Enumerations><ssc:Enumeration name="In"><ssc:Item name="off" value="0"/>'
             '<ssc:Item name="on" value="1"/></ssc:Enumeration><ssc:Enumeration name="Out">'
             '<ssc:Item name="low" value="1"/><ssc:Item name="high" value="7"/></ssc:Enumeration></ssd:Enumerations>')
    text = nested_text(
        sub_connectors='<ssd:Connector name="u_in" kind="input"><ssc:Enumeration name="Out"/></ssd:Connector>',
        sub_connections="", enumerations=enums,
        top_connections='<ssd:Connection startElement="A" startConnector="n" endElement="Sub" endConnector="u_in">'
                        '<ssc:EnumerationMappingTransformation><ssc:MapEntry source="off" target="high"/>'
                        '<ssc:MapEntry source="on" target="low"/></ssc:EnumerationMappingTransformation>'
                        '</ssd:Connection>')
    text = text.replace('<ssd:Connector name="n" kind="output"><ssc:Integer/>',
                        '<ssd:Connector name="n" kind="output"><ssc:Enumeration name="In"/>', 1)
    text = text.replace("<ssd:Connections></ssd:Connections>", "")
    assert ssp.load(write(folder, text, "nested.ssd")).connections == ()  # loads; Sub.u_in feeds nothing
    # the connection itself, as the loader reads it (no component of these FMUs has an Enumeration input)
    from orchestration.ssp.connections import _parse_hops
    from orchestration.ssp.elements import _parse_enumerations, _parse_system, _Reader

    root = ssp.parse_xml(folder / "nested.ssd", "ssd")
    top = _parse_system(root.find("ssd:System", ssp.NS), (), _Reader(folder / "nested.ssd", None, folder, (), False))
    (hop,) = _parse_hops(top, folder / "nested.ssd", {}, _parse_enumerations(root), {})
    assert hop.transformation == ssp.MappingTransformation("Integer", ((0, 7), (1, 1)))
    assert [hop.transformation(v) for v in (0, 1, 5)] == [7, 1, 5]


def test_the_writer_writes_nested_systems_that_the_loader_flattens(tmp_path: Path) -> None:
    from orchestration import ssd_writer as w

    filt = (w.ConnectorSpec("u", "input"), w.ConnectorSpec("y", "output"))
    sub = w.SubsystemSpec("Sub", (w.ConnectorSpec("u_in", "input"),), (w.ComponentSpec("B", "Filter.fmu", filt),),
                          connections=(w.ConnectionSpec("", "u_in", "B", "u", factor=3.0),))
    spec = w.SystemSpec("two", (w.ComponentSpec("A", "Filter.fmu", filt),),
                        (w.ConnectionSpec("A", "y", "Sub", "u_in"),), subsystems=(sub,))
    s = ssp.load(w.write_ssd(spec, tmp_path / "two.ssd"), check_sources=False)
    assert [c.name for c in s.components] == ["A", "Sub.B"]
    (c,) = s.connections
    assert (c.label, c.via, c.transform) == ("A.y -> Sub.B.u", ("Sub.u_in",), ssp.LinearTransformation(3.0, 0.0))


def test_without_a_default_experiment_the_run_starts_at_zero_with_no_stop_or_step(folder: Path) -> None:
    text = re.sub(r"<ssd:DefaultExperiment.*</ssd:DefaultExperiment>", "", ssd_text(), flags=re.S)
    de = ssp.load(write(folder, text)).default_experiment
    assert (de.start_time, de.stop_time, de.base_step_size) == (0.0, None, None)


@pytest.mark.parametrize(("lo", "hi", "x", "side"), [
    (0.0, 1.0, 0.0, None), (0.0, 1.0, 1.0, None), (0.0, 1.0, 0.5, None),  # the ends belong to the bound
    (0.0, 1.0, -1e-12, "min"), (0.0, 1.0, 1.0 + 1e-12, "max"),
    (None, 1.0, -1e300, None), (0.0, None, 1e300, None), (None, None, math.nan, None),
    (0.0, 1.0, math.nan, "min"), (None, 1.0, math.nan, "max"),  # not a number is outside any bound
])
def test_a_bound_says_which_side_a_value_crosses(lo: float | None, hi: float | None, x: float,
                                                 side: str | None) -> None:
    from orchestration.ssp.records import Bound, Location

    assert Bound("A", "y", lo, hi, Location("f.ssd", 3)).violated_by(x) == side


def test_the_records_of_a_loaded_structure_cannot_be_changed() -> None:
    """A loaded structure is shared by every run of a campaign and copied by ``with_parameters`` and
    ``with_source``: its records (units, connectors, transformations, connections, bounds, values,
    components, systems, the experiment) are immutable, so no run can alter what the next one gets."""
    import dataclasses

    from orchestration.ssp import records

    classes = [c for c in vars(records).values()
               if isinstance(c, type) and dataclasses.is_dataclass(c) and c.__module__ == records.__name__]
    assert len(classes) >= 14
    for cls in classes:
        blank = object.__new__(cls)
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(blank, dataclasses.fields(cls)[0].name, None)
