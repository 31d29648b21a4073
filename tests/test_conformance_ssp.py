"""Conformance with SSP 1.0: parameter bindings and mappings, hierarchical systems.

One test a clause, each written from the standard's text and citing its section:
section 5.2.3 (ParameterBindings), 5.3 and 5.3.2 (System, Connections) and
7.1 / 7.1.1 (ParameterMapping, MappingEntry) of "System Structure and
Parameterization 1.0".  The passages quoted are those of the standard's
published text, which keeps the 1.0 section numbers; the direction rule of
5.3.2 is quoted from the documentation in the 1.0 schema (as fmpy ships it).
The systems are built of the small C ``Filter`` FMU of
``tests/cfmu.py``: ``y' = (k u + amp sin t - y) / tau``, advanced per step with the
exact exponential, so a value that reaches the FMU shows in its output.
"""

from __future__ import annotations

import math
import re
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pytest
from cfmu import build_filter_fmu, have_gcc

from orchestration import ssp
from orchestration.cli import main
from orchestration.errors import SspError
from orchestration.run import simulate

NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"')
H = 0.1
"""Communication step of every run here (s)."""
EXACT = 1e-15
"""Relative tolerance for values computed by the same floating-point operations in another order."""

UNITS = ('<ssd:Units><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
         '<ssc:Unit name="cm"><ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit>'
         '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit></ssd:Units>')


# --------------------------------------------------------------------------- SSD text
def connectors(*specs: tuple[str, str, str] | tuple[str, str, str, str]) -> str:
    """``(name, kind, type[, unit])`` -> an ``ssd:Connectors`` element."""
    out = []
    for name, kind, typ, *unit in specs:
        u = f' unit="{unit[0]}"' if unit else ""
        out.append(f'<ssd:Connector name="{name}" kind="{kind}"><ssc:{typ}{u}/></ssd:Connector>')
    return f"<ssd:Connectors>{''.join(out)}</ssd:Connectors>"


FILTER = connectors(("u", "input", "Real"), ("y", "output", "Real"))
FILTER_TAU = connectors(("u", "input", "Real"), ("y", "output", "Real"), ("tau", "parameter", "Real"))


def component(name: str, conns: str = FILTER, bindings: str = "") -> str:
    pb = f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>" if bindings else ""
    return f'<ssd:Component name={quoteattr(name)} source="Filter.fmu">{conns}{pb}</ssd:Component>'


def system(name: str, elements: str, connections: str = "", conns: str = "", bindings: str = "") -> str:
    pb = f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>" if bindings else ""
    cs = f"<ssd:Connections>{connections}</ssd:Connections>" if connections else ""
    return f'<ssd:System name={quoteattr(name)}>{conns}{pb}<ssd:Elements>{elements}</ssd:Elements>{cs}</ssd:System>'


def connection(start: str, end: str, extra: str = "") -> str:
    """``"A.y"`` names an element's connector, ``"u"`` (no dot) a connector of the system itself."""
    def end_attrs(role: str, text: str) -> str:
        elem, dot, conn = text.rpartition(".")
        return f'{role}Element="{elem}" {role}Connector="{conn}"' if dot else f'{role}Connector="{conn}"'
    return f'<ssd:Connection {end_attrs("start", start)} {end_attrs("end", end)}>{extra}</ssd:Connection>'


def linear(factor: float, offset: float = 0.0) -> str:
    return f'<ssc:LinearTransformation factor="{factor!r}" offset="{offset!r}"/>'


def values(pars: dict[str, object]) -> str:
    """``ssv:Parameter`` elements typed from the Python values."""
    out = []
    for name, v in pars.items():
        typ = ("Boolean" if isinstance(v, bool) else "Integer" if isinstance(v, int) else "Real"
               if isinstance(v, float) else "String")
        text = ("true" if v else "false") if isinstance(v, bool) else repr(v) if isinstance(v, float) else v
        out.append(f'<ssv:Parameter name={quoteattr(name)}><ssv:{typ} value="{text}"/></ssv:Parameter>')
    return "".join(out)


def binding(pars: dict[str, object] | str, mapping: str = "", prefix: str = "") -> str:
    """An inline ``ssd:ParameterBinding``; ``mapping`` holds ``ssm:MappingEntry`` elements (or names an .ssm)."""
    body = values(pars) if isinstance(pars, dict) else pars
    pm = ""
    if mapping.endswith(".ssm"):
        pm = f'<ssd:ParameterMapping source="{mapping}"/>'
    elif mapping:
        pm = (f'<ssd:ParameterMapping><ssm:ParameterMapping version="1.0">{mapping}</ssm:ParameterMapping>'
              '</ssd:ParameterMapping>')
    pre = f' prefix="{prefix}"' if prefix else ""
    return (f'<ssd:ParameterBinding{pre}><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="p">'
            f'<ssv:Parameters>{body}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>{pm}'
            '</ssd:ParameterBinding>')


def entry(source: str, target: str, transformation: str = "") -> str:
    return f'<ssm:MappingEntry source="{source}" target="{target}">{transformation}</ssm:MappingEntry>'


def ssd(top: str, units: str = "", stop: float = 0.5) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription {NS} version="1.0" '
            f'name="conformance">{top}{units}<ssd:DefaultExperiment startTime="0" stopTime="{stop!r}"/>'
            '</ssd:SystemStructureDescription>\n')


# --------------------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="module")
def filter_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not have_gcc():
        pytest.fail("gcc is needed to build the test FMU")
    return build_filter_fmu(tmp_path_factory.mktemp("cfmu"))


@pytest.fixture()
def folder(tmp_path: Path, filter_fmu: Path) -> Path:
    (tmp_path / "Filter.fmu").write_bytes(filter_fmu.read_bytes())
    return tmp_path


def write(folder: Path, text: str, name: str = "system.ssd") -> Path:
    p = folder / name
    p.write_text(text)
    return p


def bound(s: ssp.SystemStructure, comp: str, name: str) -> object:
    return s.component(comp).parameters[name].value


def first_step(tau: float, u: float = 1.0) -> float:
    """``y`` after one step from ``y = 0`` with the input held at ``u``: the exact exponential."""
    return u * (1.0 - math.exp(-H / tau))


def run(s: ssp.SystemStructure, record: dict[str, list[str]], starts: tuple[str, ...] = ()) -> np.ndarray:
    return simulate(s, step_size=H, variables=record, progress=False,
                    start_values=[ssp.parse_start_value(x) for x in starts]).result


def cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- parameter bindings and mappings
def test_5_2_3_with_a_mapping_only_the_mapped_values_are_applied(folder: Path) -> None:
    """SSP 1.0 section 5.2.3: "When a parameter mapping is specified as part of the binding, then only the
    mapped parameter values are applied, using their mapped-to names.  Non-mapped parameter values are not
    applied in this case."  (Without a mapping every value applies under its own name.)
    """
    pars = {"tau": 2.0, "thr": 0.01}
    top = system("top", component("A", bindings=binding(pars, entry("tau", "tau"))) + component(
        "B", bindings=binding(pars)))
    s = ssp.load(write(folder, ssd(top)))
    assert s.component("A").parameters.keys() == {"tau"}
    assert s.component("B").parameters.keys() == {"tau", "thr"}
    r = run(s, {"A": ["y", "above"], "B": ["y", "above"]}, ("A.u=1", "B.u=1"))
    y1 = first_step(2.0)  # 0.049: the mapped tau reached the FMU ...
    assert r["A.y"][1] == r["B.y"][1] == pytest.approx(y1, rel=1e-12)
    # ... the non-mapped thr did not: A compares with the FMU's own 0.5, B with the bound 0.01
    assert 0.01 < y1 < 0.5 and not r["A.above"][1] and r["B.above"][1]


def test_7_1_one_parameter_may_be_mapped_to_several_names(folder: Path) -> None:
    """SSP 1.0 section 7.1: "Implementations CAN map the same parameter to multiple names."  Every target gets
    the value, each through its own entry's transformation.
    """
    mapping = entry("T", "A.tau") + entry("T", "B.tau", linear(2.0)) + entry("T", "Sub.C.tau")
    top = system("top", component("A") + component("B") + system("Sub", component("C")),
                 bindings=binding({"T": 0.05}, mapping))
    s = ssp.load(write(folder, ssd(top)))
    assert (bound(s, "A", "tau"), bound(s, "B", "tau"), bound(s, "Sub.C", "tau")) == (0.05, 0.1, 0.05)
    r = run(s, {"A": ["y"], "B": ["y"], "Sub.C": ["y"]}, ("A.u=1", "B.u=1", "Sub.C.u=1"))
    assert r["A.y"][1] == r["Sub.C.y"][1] == pytest.approx(first_step(0.05), rel=1e-12)
    assert r["B.y"][1] == pytest.approx(first_step(0.1), rel=1e-12)


def test_7_1_several_parameters_mapped_onto_one_name_are_refused(folder: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """SSP 1.0 section 7.1: "Implementations MUST NOT map multiple parameters to the same name."  Refused in
    one line naming the mapping file, both parameters and the name, with status 1.
    """
    (folder / "two_to_one.ssm").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>\n<ssm:ParameterMapping {NS} version="1.0">\n'
        f'{entry("tau_a", "A.tau")}\n{entry("tau_b", "A.tau")}\n</ssm:ParameterMapping>\n')
    top = system("top", component("A"), bindings=binding({"tau_a": 0.1, "tau_b": 0.2}, "two_to_one.ssm"))
    code, _, err = cli(["validate", str(write(folder, ssd(top)))], capsys)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1, err
    assert re.search(r"two_to_one\.ssm:4: ssm:MappingEntry 'tau_b' -> 'A\.tau': 'tau_a' is already mapped to it "
                     r"\(line 3\); several parameters must not be mapped to one name", lines[0]), lines[0]


def test_7_1_1_a_mapping_entry_transforms_the_value(folder: Path) -> None:
    """SSP 1.0 section 7.1.1: a MappingEntry's optional transformation "is to be applied to the parameter value
    prior to its application to its target parameter": LinearTransformation (factor * value + offset, for
    Real values) and Boolean, Integer and Enumeration mapping transformations (a table of MapEntry elements;
    values the table does not name pass unchanged).
    """
    mapping = (entry("t_ms", "A.tau", linear(0.001, 0.01))
               + entry("on", "A.enable", '<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" '
                                         'target="false"/></ssc:BooleanMappingTransformation>')
               + entry("gain", "A.k", '<ssc:IntegerMappingTransformation><ssc:MapEntry source="2" target="3"/>'
                                      '</ssc:IntegerMappingTransformation>')
               + entry("gain2", "B.k", '<ssc:IntegerMappingTransformation><ssc:MapEntry source="2" target="3"/>'
                                       '</ssc:IntegerMappingTransformation>')
               + entry("mode", "A.label", '<ssc:EnumerationMappingTransformation><ssc:MapEntry source="fast" '
                                          'target="slow"/></ssc:EnumerationMappingTransformation>'))
    pars = (values({"t_ms": 40.0, "on": True, "gain": 2, "gain2": 5})
            + '<ssv:Parameter name="mode"><ssv:Enumeration value="fast"/></ssv:Parameter>')
    top = system("top", component("A") + component("B"), bindings=binding(pars, mapping))
    s = ssp.load(write(folder, ssd(top)))
    assert bound(s, "A", "tau") == pytest.approx(0.001 * 40.0 + 0.01, rel=EXACT)
    assert bound(s, "A", "enable") is False
    assert (bound(s, "A", "k"), bound(s, "B", "k")) == (3, 5)  # 5 has no MapEntry: unchanged
    assert bound(s, "A", "label") == "slow"
    # the transformed values reach the FMU: k = 3 triples the input, enable = false freezes y at 0
    # in the FMUs: enable = false freezes A's y at 0 under u = 1; B's unmapped k = 5 scales its input;
    # the String label comes back as the output tag
    r = run(s, {"A": ["y", "tag"], "B": ["y"]}, ("A.u=1", "B.u=1"))
    assert r["A.y"].tolist() == [0.0] * len(r) and r["A.tag"][-1] == "slow"
    assert r["B.y"][1] == pytest.approx(first_step(0.5, u=5.0), rel=1e-12)


def test_5_2_3_a_value_whose_name_matches_nothing_is_ignored_with_a_warning(
        folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SSP 1.0 section 5.2.3: "If a parameter matching this name is found in the system, the parameter value is
    applied.  Otherwise that parameter value is ignored."  With --lenient-parameters the run goes on and a
    warning names the value and the closest names; --strict-parameters makes it a one-line error.
    """
    top = system("top", component("A", bindings=binding({"taux": 0.05})),
                 bindings=binding({"Aa.tau": 0.05, "A.tau": 0.2}))
    path = write(folder, ssd(top))
    out = folder / "r.csv"
    code, _, err = cli(["run", str(path), "--step-size", "0.1", "--lenient-parameters", "--start", "A.u=1",
                        "--output-file", str(out), "--no-progress", "--quiet"], capsys)
    assert code == 0, err
    assert re.search(r"warning: .*system\.ssd:\d+: parameter 'taux' matches no variable of Component 'A'; "
                     r"did you mean 'tau'\?", err), err
    assert re.search(r"warning: .*system\.ssd:\d+: Aa\.tau: matches no element; did you mean 'A'\?", err), err
    from orchestration.results import read_csv

    assert read_csv(out)["A.y"][1] == pytest.approx(first_step(0.2), rel=1e-12)  # the value that matched
    code, _, err = cli(["run", str(path), "--step-size", "0.1", "--strict-parameters", "--output-file",
                        str(folder / "s.csv"), "--no-progress"], capsys)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("microraptor: error: "), err
    assert "Aa.tau: matches no element; did you mean 'A'?" in lines[0], lines[0]
    assert not (folder / "s.csv").exists()


# --------------------------------------------------------------------------- hierarchical systems
SUB_CONNECTORS = connectors(("u_in", "input", "Real"), ("y_out", "output", "Real"))


def two_level(factor: float = 2.0, sub_bindings: str = "", top_bindings: str = "") -> str:
    """A -> Sub(B) -> D: A's output times ``factor`` into Sub.u_in, on to B.u; B.y out of Sub.y_out into D.u."""
    sub = system("Sub", component("B"), connection("u_in", "B.u") + connection("B.y", "y_out"),
                 conns=SUB_CONNECTORS, bindings=sub_bindings)
    return system("top", component("A") + sub + component("D"),
                  connection("A.y", "Sub.u_in", linear(factor)) + connection("Sub.y_out", "D.u"),
                  bindings=top_bindings or binding({"A.amp": 1.0}))


def test_5_3_a_nested_system_runs_as_one_execution_equal_to_its_flat_twin(folder: Path) -> None:
    """SSP 1.0 section 5.3: a System "can contain components ... and other systems as elements, connectors as
    an interface to the outside world, and connections".  The nested system runs as one flat execution
    whose numbers equal, bit for bit, those of the same components connected directly.
    """
    nested = ssp.load(write(folder, ssd(two_level()), "nested.ssd"))
    assert [c.name for c in nested.components] == ["A", "Sub.B", "D"] and nested.order == ("A", "Sub.B", "D")
    assert [(c.label, c.via) for c in nested.connections] == [("A.y -> Sub.B.u", ("Sub.u_in",)),
                                                              ("Sub.B.y -> D.u", ("Sub.y_out",))]
    flat_top = system("top", component("A") + component("B") + component("D"),
                      connection("A.y", "B.u", linear(2.0)) + connection("B.y", "D.u"),
                      bindings=binding({"A.amp": 1.0}))
    flat = ssp.load(write(folder, ssd(flat_top), "flat.ssd"))
    a = run(nested, {"A": ["y"], "Sub.B": ["u", "y"], "D": ["u", "y"]})
    b = run(flat, {"A": ["y"], "B": ["u", "y"], "D": ["u", "y"]})
    assert a["A.y"][-1] > 0.1  # a moving signal, not zeros
    for col_a, col_b in (("A.y", "A.y"), ("Sub.B.u", "B.u"), ("Sub.B.y", "B.y"), ("D.u", "D.u"), ("D.y", "D.y")):
        assert a[col_a].tolist() == b[col_b].tolist(), col_a


def test_5_3_2_connections_through_system_connectors_in_either_written_direction(folder: Path) -> None:
    """SSP 1.0 section 5.3.2 (ssd:Connection): connections join the connectors of a system and of its
    elements; "the terms start and end ... do not denote directionality of the data flow" - the kinds do
    (for system to component connections both ends are inputs, or both outputs).  Here the input of the
    nested system goes straight to its output too (a pass-through), and one connection is written end first.
    """
    sub = system("Sub", component("B"),
                 connection("B.u", "u_in") + connection("u_in", "y_out") + connection("B.y", "y_b"),
                 conns=connectors(("u_in", "input", "Real"), ("y_out", "output", "Real"),
                                  ("y_b", "output", "Real")))
    top = system("top", component("A") + sub + component("D") + component("E"),
                 connection("A.y", "Sub.u_in") + connection("D.u", "Sub.y_out") + connection("Sub.y_b", "E.u"),
                 bindings=binding({"A.amp": 1.0}))
    s = ssp.load(write(folder, ssd(top)))
    assert sorted((c.label, c.via) for c in s.connections) == [
        ("A.y -> D.u", ("Sub.u_in", "Sub.y_out")), ("A.y -> Sub.B.u", ("Sub.u_in",)),
        ("Sub.B.y -> E.u", ("Sub.y_b",))]
    r = run(s, {"A": ["y"], "Sub.B": ["u", "y"], "D": ["u"], "E": ["u"]})
    assert r["A.y"][-1] > 0.1
    assert r["Sub.B.u"].tolist() == r["D.u"].tolist() == r["A.y"].tolist()
    assert r["E.u"].tolist() == r["Sub.B.y"].tolist()


def test_5_2_3_bindings_at_every_level_the_higher_level_wins(folder: Path) -> None:
    """SSP 1.0 section 5.2.3: "bindings at a higher hierarchy level take precedence over lower levels", and of
    several bindings at one level "parameter values in ParameterBinding sources appearing at a succeeding
    position ... taking priority"; a system's names are relative to it (inside Sub, ``B.tau``; at the top,
    ``Sub.B.tau``), and a system connector is parametrized by its name.
    """
    sub_conns = connectors(("u_in", "input", "Real"), ("y_out", "output", "Real"), ("tau_sub", "parameter", "Real"))

    def level(comp_b: str, sub_b: str, top_b: str) -> ssp.SystemStructure:
        sub = system("Sub", component("B", bindings=comp_b) + component("C") + component("G", FILTER_TAU),
                     connection("u_in", "B.u") + connection("B.y", "y_out") + connection("tau_sub", "G.tau"),
                     conns=sub_conns, bindings=sub_b)
        top = system("top", sub, bindings=top_b)
        return ssp.load(write(folder, ssd(top)))

    comp_b = binding({"tau": 0.4}) + binding({"tau": 0.3})
    s = level(comp_b, "", "")
    assert bound(s, "Sub.B", "tau") == 0.3  # later binding at one level
    s = level(comp_b, binding({"B.tau": 0.2, "C.tau": 0.25, "tau_sub": 0.35}), "")
    assert (bound(s, "Sub.B", "tau"), bound(s, "Sub.C", "tau"), bound(s, "Sub.G", "tau")) == (0.2, 0.25, 0.35)
    s = level(comp_b, binding({"B.tau": 0.2, "tau_sub": 0.35}), binding({"Sub.B.tau": 0.05, "Sub.tau_sub": 0.15}))
    assert (bound(s, "Sub.B", "tau"), bound(s, "Sub.G", "tau")) == (0.05, 0.15)  # the top level wins
    r = run(s, {"Sub.B": ["y"], "Sub.G": ["y"]}, ("Sub.B.u=1", "Sub.G.u=1"))
    assert r["Sub.B.y"][1] == pytest.approx(first_step(0.05), rel=1e-12)
    assert r["Sub.G.y"][1] == pytest.approx(first_step(0.15), rel=1e-12)


def test_5_2_3_the_standards_own_example_of_hierarchical_names(folder: Path) -> None:
    """SSP 1.0 section 5.2.3, the example: "for a system A containing a system B which contains an exposed
    parameter named SP1 and an element C with a parameter P2, the hierarchical names of the parameters in
    system A are B.SP1 and B.C.P2 ... inside system B ... SP1 and C.P2 ... inside element C is just P2."
    Here SP1 feeds C's ``tau`` and P2 is C's ``thr``; each level's form of the names reaches C.
    """
    def with_bindings(a: str, b: str, c: str) -> ssp.SystemStructure:
        sys_b = system("B", component("C", conns=FILTER_TAU, bindings=c),
                       connection("SP1", "C.tau"), conns=connectors(("SP1", "parameter", "Real")), bindings=b)
        return ssp.load(write(folder, ssd(system("A", sys_b, bindings=a))))

    forms = {"A": binding({"B.SP1": 0.11, "B.C.P2": 0.12}, entry("B.SP1", "B.SP1") + entry("B.C.P2", "B.C.thr")),
             "B": binding({"SP1": 0.21, "C.thr": 0.22}), "C": binding({"thr": 0.32, "tau": 0.31})}
    s = with_bindings("", "", forms["C"])
    assert (bound(s, "B.C", "tau"), bound(s, "B.C", "thr")) == (0.31, 0.32)
    s = with_bindings("", forms["B"], forms["C"])
    assert (bound(s, "B.C", "tau"), bound(s, "B.C", "thr")) == (0.21, 0.22)
    s = with_bindings(forms["A"], forms["B"], forms["C"])
    assert (bound(s, "B.C", "tau"), bound(s, "B.C", "thr")) == (0.11, 0.12)
    assert s.unbound == () and s.warnings == ()


def test_5_3_2_units_and_a_transformation_on_each_connection_of_a_chain(folder: Path) -> None:
    """SSP 1.0 section 5.3.2 (suppressUnitConversion): "the linear transformation is performed in addition to
    any unit conversions" - on each connection between its own two connectors.  A.y [m] -> Sub.u_in [cm]
    (times 100, then 2 x + 1) -> B.u [mm] (times 10, then 0.5 x - 3); the last connection of a second chain
    suppresses its conversion.
    """
    in_mm = connectors(("u", "input", "Real", "mm"), ("y", "output", "Real"))
    sub = system("Sub", component("B", in_mm) + component("C", in_mm),
                 connection("u_in", "B.u", linear(0.5, -3.0))
                 + '<ssd:Connection startConnector="u_in" endElement="C" endConnector="u" '
                   'suppressUnitConversion="true"/>',
                 conns=connectors(("u_in", "input", "Real", "cm")))
    top = system("top", component("A", conns=connectors(("u", "input", "Real"), ("y", "output", "Real", "m")))
                 + sub, connection("A.y", "Sub.u_in", linear(2.0, 1.0)), bindings=binding({"A.amp": 1.0}))
    s = ssp.load(write(folder, ssd(top, UNITS)))
    r = run(s, {"A": ["y"], "Sub.B": ["u"], "Sub.C": ["u"]})
    assert r["A.y"][-1] > 0.1
    for y, bu, cu in zip(r["A.y"], r["Sub.B.u"], r["Sub.C.u"], strict=True):
        cm = 2.0 * (y * 1.0 / 0.01) + 1.0
        assert bu == pytest.approx(0.5 * (cm * 0.01 / 0.001) - 3.0, rel=EXACT, abs=EXACT)
        assert cu == pytest.approx(cm, rel=EXACT)


def test_flat_names_stay_unambiguous_when_element_names_hold_dots(folder: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """SSP 1.0 section 5.2.3 allows a "." in the names of systems and components ("punning": a system B with a
    component C and a component named B.C give one hierarchical name B.C.x, and a value for it "MUST be
    applied to all of them").  Result columns name an element path with each name holding a "." or '"' in
    double quotes, so each column names one variable: ``"B.C".y``, ``B.C.y``, ``"w.1"."x""y".y``.
    """
    odd = system("w.1", component('x"y'), conns="")
    b = system("B", component("C"))
    top = system("top", component("B.C") + b + odd, bindings=binding({"B.C.tau": 0.05, 'w.1.x"y.tau': 0.2}))
    path = write(folder, ssd(top))
    s = ssp.load(path)
    names = [c.name for c in s.components]
    assert names == ['"B.C"', "B.C", '"w.1"."x""y"']
    assert [ssp.split_element_path(n) for n in names] == [("B.C",), ("B", "C"), ("w.1", 'x"y')]
    # punning: the one hierarchical name reaches both variables; the odd names are reached by theirs
    assert bound(s, '"B.C"', "tau") == bound(s, "B.C", "tau") == 0.05 and bound(s, names[2], "tau") == 0.2
    assert ssp.split_column('"w.1"."x""y".y', names) == ('"w.1"."x""y"', "y")
    assert ssp.split_column('"B.C".y', names) == ('"B.C"', "y") and ssp.split_column("B.C.y", names) == ("B.C", "y")
    r = run(s, {n: ["y"] for n in names}, tuple(f"{n}.u=1" for n in names))
    assert r['"B.C".y'][1] == r["B.C.y"][1] == pytest.approx(first_step(0.05), rel=1e-12)
    assert r['"w.1"."x""y".y'][1] == pytest.approx(first_step(0.2), rel=1e-12)
    # the command line takes the same names
    out = folder / "r.parquet"
    code, _, err = cli(["run", str(path), "--step-size", "0.1", "--start", '"w.1"."x""y".u=1', "--record",
                        '"w.1"."x""y".y', "--record", "B.C.y", "--output-file", str(out), "--no-progress",
                        "--quiet"], capsys)
    assert code == 0, err
    from orchestration.results import read_parquet

    got = read_parquet(out)
    assert got.dtype.names == ("time", "B.C.y", '"w.1"."x""y".y')  # in the order of the components
    assert got['"w.1"."x""y".y'][1] == pytest.approx(first_step(0.2), rel=1e-12) and got["B.C.y"][-1] == 0.0


def test_info_and_validate_show_the_hierarchy(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SSP 1.0 section 5.3: the systems, their connectors and their elements, as the SSD nests them."""
    path = write(folder, ssd(two_level()))
    code, out, err = cli(["validate", str(path)], capsys)
    assert code == 0, err
    tree = ["hierarchy:", "  system 'top'", "    component A (Filter.fmu)",
            "    system Sub: input u_in:Real, output y_out:Real", "      component Sub.B (Filter.fmu)",
            "    component D (Filter.fmu)"]
    assert out.splitlines()[:6] == tree, out
    assert "system.ssd: valid (3 components in 2 systems, 2 connections)" in out
    code, out, err = cli(["info", str(path)], capsys)
    assert code == 0, err
    assert "\n".join(tree) in out, out
    assert "  A.y -> Sub.B.u (via Sub.u_in)  [LinearTransformation(factor=2.0, offset=0.0)]" in out
    assert "  Sub.B.y -> D.u (via Sub.y_out)" in out


def test_5_3_2_a_connector_with_two_sources_is_refused(folder: Path) -> None:
    """SSP 1.0 section 5.3.2: data flow must be unambiguous - no two connections flow into one input; a
    system's input connector counts as the input it stands for.
    """
    sub = system("Sub", component("B"), connection("u_in", "B.u"), conns=SUB_CONNECTORS)
    top = system("top", component("A") + component("E") + sub,
                 connection("A.y", "Sub.u_in") + connection("E.y", "Sub.u_in"))
    with pytest.raises(SspError, match=r"system\.ssd:\d+: ssd:Connection E\.y -> Sub\.u_in: connector Sub\.u_in "
                                       r"already has a source \(A\.y -> Sub\.u_in, line \d+\)"):
        ssp.load(write(folder, ssd(top)))


TEMPERATURES = ('<ssd:Units><ssc:Unit name="K"><ssc:BaseUnit K="1"/></ssc:Unit>'
                '<ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit>'
                '<ssc:Unit name="degF"><ssc:BaseUnit K="1" factor="0.5555555555555556" '
                'offset="255.37222222222223"/></ssc:Unit></ssd:Units>')


def test_units_with_an_offset_convert_as_temperatures_do(folder: Path) -> None:
    """``ssc:BaseUnit`` has FMI 2.0's definition (section 2.2.2): a value in the unit is ``factor * v + offset``
    in the base unit.  A.y [degC] -> B.u [K] and -> C.u [degF]: checked against the textbook conversions
    (K = C + 273.15, F = 9/5 C + 32), not against the conversion formula.
    """
    top = system("top", component("A", conns=connectors(("u", "input", "Real"), ("y", "output", "Real", "degC")))
                 + component("B", connectors(("u", "input", "Real", "K"), ("y", "output", "Real")))
                 + component("C", connectors(("u", "input", "Real", "degF"), ("y", "output", "Real"))),
                 connection("A.y", "B.u") + connection("A.y", "C.u"), bindings=binding({"A.amp": 1.0}))
    r = run(ssp.load(write(folder, ssd(top, TEMPERATURES))), {"A": ["y"], "B": ["u"], "C": ["u"]})
    assert r["A.y"][-1] > 0.1
    np.testing.assert_allclose(r["B.u"], r["A.y"] + 273.15, rtol=1e-15, atol=1e-12)
    np.testing.assert_allclose(r["C.u"], 1.8 * r["A.y"] + 32.0, rtol=1e-12, atol=1e-12)


def _without_tau(folder: Path) -> None:
    """``NoTau.fmu``: the filter FMU with its parameter renamed, so that one punned name exists in one FMU only."""
    with zipfile.ZipFile(folder / "Filter.fmu") as src, zipfile.ZipFile(folder / "NoTau.fmu", "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'name="tau"', b'name="tau_s"')
            dst.writestr(info, data)


def test_5_2_3_a_punned_name_is_applied_to_the_variables_that_exist(folder: Path) -> None:
    """SSP 1.0 section 5.2.3: a value for a punned name goes to every variable of that name there is; an
    element whose FMU has no such variable is left alone.  A name no FMU has is refused by the run, naming it."""
    _without_tau(folder)
    other = component("C").replace('source="Filter.fmu"', 'source="NoTau.fmu"')
    top = system("top", component("B.C") + system("B", other), bindings=binding({"B.C.tau": 0.05}))
    s = ssp.load(write(folder, ssd(top)))
    assert bound(s, '"B.C"', "tau") == 0.05 and "tau" not in s.component("B.C").parameters
    top = system("top", component("B.C") + system("B", other), bindings=binding({"B.C.no_such": 0.05}))
    s = ssp.load(write(folder, ssd(top)))  # to the element of the longest name: the run's check names it
    assert "no_such" in s.component('"B.C"').parameters and "no_such" not in s.component("B.C").parameters
    with pytest.raises(SspError, match=r"no_such"):
        run(s, {})


@pytest.mark.parametrize("lacking", ["top", "sub"])
@pytest.mark.parametrize("component_first", [True, False])
def test_5_2_3_a_punned_name_finds_its_variable_in_either_element_in_either_order(
        folder: Path, lacking: str, component_first: bool) -> None:
    """SSP 1.0 section 5.2.3: ``B.C.tau`` names the component ``B.C`` and the component ``C`` of the system
    ``B``; whichever of them lacks ``tau``, and in whichever order the SSD writes them, the value goes to the
    one that has it.  A name neither has goes to the element of the longer name (``"B.C"``), which the run
    then refuses, naming the variable."""
    _without_tau(folder)
    fmu = {"top": "NoTau.fmu" if lacking == "top" else "Filter.fmu",
           "sub": "NoTau.fmu" if lacking == "sub" else "Filter.fmu"}
    top_c = component("B.C").replace('source="Filter.fmu"', f'source="{fmu["top"]}"')
    sub = system("B", component("C").replace('source="Filter.fmu"', f'source="{fmu["sub"]}"'))
    elements = top_c + sub if component_first else sub + top_c
    s = ssp.load(write(folder, ssd(system("top", elements, bindings=binding({"B.C.tau": 0.05})))))
    has, lacks = ('B.C', '"B.C"') if lacking == "top" else ('"B.C"', "B.C")
    assert bound(s, has, "tau") == 0.05 and "tau" not in s.component(lacks).parameters
    s = ssp.load(write(folder, ssd(system("top", elements, bindings=binding({"B.C.no_such": 0.05})))))
    assert "no_such" in s.component('"B.C"').parameters and "no_such" not in s.component("B.C").parameters


def test_5_2_3_a_punned_name_of_a_system_connector_and_a_missing_variable_goes_to_the_connector(
        folder: Path) -> None:
    """SSP 1.0 section 5.2.3: in system ``B``, ``C.tau`` is both a parameter connector of ``B`` (connector
    names may hold a ".") and the variable ``tau`` of its component ``C``, whose FMU has none; the value
    goes through the connector to the ``tau`` it feeds (component ``D``) and not to ``C``."""
    _without_tau(folder)
    no_tau = component("C").replace('source="Filter.fmu"', 'source="NoTau.fmu"')
    sub = system("B", no_tau + component("D", FILTER_TAU),
                 '<ssd:Connection startConnector="C.tau" endElement="D" endConnector="tau"/>',
                 conns=connectors(("C.tau", "parameter", "Real")))
    s = ssp.load(write(folder, ssd(system("top", sub, bindings=binding({"B.C.tau": 0.05})))))
    assert bound(s, "B.D", "tau") == 0.05 and "tau" not in s.component("B.C").parameters


@pytest.mark.parametrize("fault", ["no modelDescription.xml", "malformed XML", "a DOCTYPE", "not a zip"])
def test_5_2_3_a_punned_name_with_an_unreadable_fmu_goes_to_every_element(folder: Path, fault: str) -> None:
    """An FMU that cannot be read cannot say which variables it has: a punned value goes to both elements,
    and the run refuses the unreadable FMU with an error naming it (not a crash of the loader)."""
    bad = folder / "Bad.fmu"
    with zipfile.ZipFile(folder / "Filter.fmu") as src:
        md = src.read("modelDescription.xml")
    if fault == "not a zip":
        bad.write_bytes(b"not a zip archive")
    else:
        with zipfile.ZipFile(bad, "w") as dst:
            if fault == "malformed XML":
                dst.writestr("modelDescription.xml", md[: len(md) // 2])
            elif fault == "a DOCTYPE":
                dst.writestr("modelDescription.xml", md.replace(b"<fmiModelDescription",
                                                                b"<!DOCTYPE x><fmiModelDescription", 1))
            else:
                dst.writestr("other.xml", md)
    sub = system("B", component("C").replace('source="Filter.fmu"', 'source="Bad.fmu"'))
    s = ssp.load(write(folder, ssd(system("top", component("B.C") + sub, bindings=binding({"B.C.tau": 0.05})))))
    assert bound(s, '"B.C"', "tau") == bound(s, "B.C", "tau") == 0.05
    with pytest.raises(SspError, match=r"Bad\.fmu"):
        run(s, {})


def test_5_3_2_a_parameter_value_that_cannot_pass_a_connection_transformation_is_refused(folder: Path) -> None:
    """A String value bound to a Real parameter connector whose connection scales it: the error names the
    parameter set, the parameter, its value and the connector."""
    sub = system("B", component("C", FILTER_TAU),
                 connection("tau_in", "C.tau", linear(2.0)), conns=connectors(("tau_in", "parameter", "Real")))
    s = write(folder, ssd(system("top", sub, bindings=binding({"B.tau_in": "fast"}))))
    with pytest.raises(SspError, match=r"B\.tau_in: the value 'fast' cannot pass the transformation of the "
                                       r"connection from system connector B\.tau_in"):
        ssp.load(s)


def test_a_top_level_value_may_name_a_component_by_its_flat_name(folder: Path) -> None:
    """The names result columns use (``"w.1"."x""y"``, element paths quoted where a name holds a "." or a
    '"') also name a component's variable in the top system's bindings; inside a system, names are
    hierarchical only (SSP 1.0 section 5.2.3), so there the flat form matches nothing."""
    odd = system("w.1", component('x"y'), conns="")
    flat = {'"w.1"."x""y".tau': 0.3}
    s = ssp.load(write(folder, ssd(system("top", odd, bindings=binding(flat)))))
    assert bound(s, '"w.1"."x""y"', "tau") == 0.3
    inner = system("w.1", component('x"y'), conns="", bindings=binding(flat))
    s = ssp.load(write(folder, ssd(system("top", inner))))
    assert "tau" not in s.component('"w.1"."x""y"').parameters
    assert [u.rsplit(": ", 1)[1] for u in s.unbound] == ['"w.1"."x""y".tau']


def test_a_structure_made_without_an_ssd_binds_flat_names(folder: Path) -> None:
    """A :class:`SystemStructure` assembled in code has no SSD hierarchy to resolve names over: a value's
    name is a component's flat name (quoted as in result columns), a dot and the variable."""
    from dataclasses import replace

    from orchestration.ssp import ParameterValue

    s = ssp.load(write(folder, ssd(system("top", component("A") + component("A.b")))))
    s = replace(s, _resolver=None).with_parameters(
        [ParameterValue(n, "Real", v, None, "code") for n, v in (("A.tau", 0.1), ('"A.b".tau', 0.2),
                                                                            ("Z.tau", 0.3))])
    assert bound(s, "A", "tau") == 0.1 and bound(s, '"A.b"', "tau") == 0.2
    assert s.unbound == ("code: Z.tau",)


# --------------------------------------------------------------------------- connections: units, kinds, names
UNIT_KINDS = ('<ssd:Units><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
              '<ssc:Unit name="metre"><ssc:BaseUnit m="1"/></ssc:Unit>'
              '<ssc:Unit name="cm"><ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit>'
              '<ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit>'
              '<ssc:Unit name="K"><ssc:BaseUnit K="1"/></ssc:Unit>'
              '<ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit></ssd:Units>')


def _unit_pair(folder: Path, su: str, du: str, suppress: bool = False) -> ssp.SystemStructure:
    """Src.y [su] -> Dst.u [du], loaded; ``suppress`` sets the connection's suppressUnitConversion."""
    conn = connection("Src.y", "Dst.u")
    if suppress:
        conn = conn.replace("<ssd:Connection ", '<ssd:Connection suppressUnitConversion="true" ')
    top = system("top", component("Src", connectors(("u", "input", "Real"), ("y", "output", "Real", su)))
                 + component("Dst", connectors(("u", "input", "Real", du), ("y", "output", "Real"))), conn)
    return ssp.load(write(folder, ssd(top, UNIT_KINDS)))


@pytest.mark.parametrize(("su", "du"), [("m", "s"), ("s", "m"), ("K", "m"), ("m", "K")])
def test_5_3_2_connectors_of_incompatible_units_are_refused_either_way(folder: Path, su: str, du: str) -> None:
    """SSP 1.0 section 5.3.2 / FMI 2.0 section 2.2.2: a conversion exists only between units of one base unit."""
    with pytest.raises(SspError, match=rf"Src\.y -> Dst\.u: units '{su}' and '{du}' are incompatible"):
        _unit_pair(folder, su, du)


@pytest.mark.parametrize(("su", "du", "value", "expected"),
                         [("m", "metre", 2.5, None), ("cm", "m", 250.0, 2.5), ("m", "cm", 2.5, 250.0),
                          ("K", "degC", 300.0, 300.0 - 273.15), ("degC", "K", 26.85, 26.85 + 273.15)])
def test_5_3_2_unit_conversions_from_the_base_unit_definitions(folder: Path, su: str, du: str, value: float,
                                                                expected: float | None) -> None:
    """Two names of one definition need no conversion (the connection carries none); otherwise the value is
    converted through the base unit, whichever way the factor and offset lie."""
    (c,) = _unit_pair(folder, su, du).connections
    if expected is None:
        assert c.transform is None
    else:
        assert c.transform(value) == pytest.approx(expected, rel=1e-14)


KINDS_REFUSED = {
    "component parameter to component parameter": (
        system("top", component("Aa", FILTER_TAU) + component("Bb", FILTER_TAU), connection("Aa.tau", "Bb.tau")),
        r"Aa\.tau -> Bb\.tau: end connector is of kind 'parameter', not an input$"),
    "system parameter to a component output": (
        system("top", system("Sub", component("Cc", FILTER_TAU), connection("p", "Cc.y"),
                             conns=connectors(("p", "parameter", "Real")))),
        r"p -> Cc\.y: no data can flow between a connector of kind 'parameter' of system 'Sub' and one of kind "
        r"'output'"),
}


@pytest.mark.parametrize("case", list(KINDS_REFUSED))
def test_5_3_2_no_data_flows_where_the_connector_kinds_give_no_direction(folder: Path, case: str) -> None:
    """SSP 1.0 section 5.3.2: data flows from an output (or a system's own input or parameter, seen from
    inside) to an input or parameter; a system's parameter connector may feed its components' parameters,
    nothing else feeds a parameter."""
    top, pattern = KINDS_REFUSED[case]
    with pytest.raises(SspError, match=pattern):
        ssp.load(write(folder, ssd(top)))


def test_5_3_2_an_integer_mapping_on_an_integer_connection(folder: Path) -> None:
    """``ssc:IntegerMappingTransformation`` on a connection of two Integer connectors (SSP 1.0 section 5.3.3)."""
    ints = connectors(("k", "input", "Integer"), ("n", "output", "Integer"))
    top = system("top", component("Aa", ints) + component("Bb", ints), connection(
        "Aa.n", "Bb.k", '<ssc:IntegerMappingTransformation><ssc:MapEntry source="2" target="3"/>'
                        '</ssc:IntegerMappingTransformation>'))
    (c,) = ssp.load(write(folder, ssd(top))).connections
    assert c.transform(2) == 3 and c.transform(5) == 5


@pytest.mark.parametrize(("extra", "pattern"), [
    ("", r"Cc\.y -> Bb\.u: input Bb\.u already has a source \(Aa\.y -> Bb\.u"),
    ("top", r"Cc\.y -> out: connector out already has a source \(Aa\.y -> out"),
])
def test_5_3_2_the_second_source_of_an_input_is_named(folder: Path, extra: str, pattern: str) -> None:
    """SSP 1.0 section 5.3.2: an input has one source; the error names the input by its flat name, a
    connector of the top-level system by its own name."""
    end = "Bb.u" if not extra else "out"
    top = system("top", component("Aa") + component("Bb") + component("Cc"),
                 connection("Aa.y", end) + connection("Cc.y", end),
                 conns=connectors(("out", "output", "Real")) if extra else "")
    with pytest.raises(SspError, match=pattern):
        ssp.load(write(folder, ssd(top)))


def test_a_delay_annotation_marks_a_connection_delayed(folder: Path) -> None:
    """``mr:Delay`` in the project's annotation (``org.microraptor.cosim``) declares an algebraic loop's
    break; an annotation of that type without it, or ``mr:Delay`` under another type, does not."""
    mr = 'xmlns:mr="urn:microraptor:ssp-annotations"'

    def ann(atype: str, body: str) -> str:
        return f'<ssd:Annotations><ssc:Annotation type="{atype}" {mr}>{body}</ssc:Annotation></ssd:Annotations>'
    top = system("top", component("Aa") + component("Bb") + component("Cc") + component("Dd"),
                 connection("Aa.y", "Bb.u", ann("org.microraptor.cosim", "<mr:Delay/>"))
                 + connection("Bb.y", "Cc.u", ann("org.microraptor.cosim", "<mr:Other/>"))
                 + connection("Cc.y", "Dd.u", ann("org.example", "<mr:Delay/>")))
    s = ssp.load(write(folder, ssd(top)))
    assert [c.delayed for c in s.connections] == [True, False, False]


def test_5_3_2_two_parameter_connectors_of_one_system_are_not_connected(folder: Path) -> None:
    """SSP 1.0 section 5.3.2: inside a system its own parameter connectors are sources; two of them give
    no direction for a data flow."""
    sub = system("Sub", component("Cc", FILTER_TAU), connection("p", "q"),
                 conns=connectors(("p", "parameter", "Real"), ("q", "parameter", "Real")))
    with pytest.raises(SspError, match=r"p -> q: no data can flow between a connector of kind 'parameter' of "
                                       r"system 'Sub' and one of kind 'parameter' of system 'Sub'"):
        ssp.load(write(folder, ssd(system("top", sub))))


@pytest.mark.parametrize(("src", "dst"), [("Integer", "Real"), ("Real", "Integer"), ("Boolean", "Integer")])
def test_5_3_2_connectors_of_different_types_are_refused_either_way(folder: Path, src: str, dst: str) -> None:
    top = system("top", component("Aa", connectors(("u", "input", "Real"), ("o", "output", src)))
                 + component("Bb", connectors(("i", "input", dst), ("y", "output", "Real"))),
                 connection("Aa.o", "Bb.i"))
    with pytest.raises(SspError, match=rf"Aa\.o -> Bb\.i: type mismatch {src} -> {dst}"):
        ssp.load(write(folder, ssd(top)))
    # into a connector of the top-level system, which leads nowhere further
    top = system("top", component("Aa", connectors(("u", "input", "Real"), ("o", "output", src))),
                 connection("Aa.o", "out"), conns=connectors(("out", "output", dst)))
    with pytest.raises(SspError, match=rf"Aa\.o -> out: type mismatch {src} -> {dst}$"):
        ssp.load(write(folder, ssd(top)))


def test_5_3_2_unit_conversion_suppressed_or_needing_an_undefined_unit(folder: Path) -> None:
    """``suppressUnitConversion="true"`` connects connectors of any units, as they are; without it a unit
    that ssd:Units does not define is refused, whichever end carries it."""
    (c,) = _unit_pair(folder, "m", "s", suppress=True).connections
    assert c.suppress_unit_conversion and c.transform is None
    for su, du in (("m", "ft"), ("ft", "m")):
        with pytest.raises(SspError, match=rf"units '{su}' and '{du}' differ and are not both defined in ssd:Units"):
            _unit_pair(folder, su, du)


def _untyped(name: str, kind: str) -> str:
    return f'<ssd:Connectors><ssd:Connector name="{name}" kind="{kind}"/></ssd:Connectors>'


BOOLEANS = connectors(("enable", "input", "Boolean"), ("above", "output", "Boolean"))


def test_5_3_3_a_linear_transformation_is_refused_on_a_boolean_flow_through_untyped_connectors(
        folder: Path) -> None:
    """SSP 1.0 section 5.3.3: a LinearTransformation applies to Real connections only.  An untyped system
    connector takes the type of what flows through it: a Boolean into an untyped top-level output, and a
    Boolean carried through two untyped connectors of nested systems, are Boolean connections."""
    top = system("top", component("Aa", BOOLEANS), connection("Aa.above", "out", linear(2.0)),
                 conns=_untyped("out", "output"))
    with pytest.raises(SspError, match=r"Aa\.above -> out: LinearTransformation on a Boolean connection"):
        ssp.load(write(folder, ssd(top)))
    inner = system("Inner", component("Bb", BOOLEANS), connection("y_in", "Bb.enable"),
                   conns=_untyped("y_in", "input"))
    sub = system("Sub", inner, connection("x_in", "Inner.y_in", linear(2.0)), conns=_untyped("x_in", "input"))
    top = system("top", component("Aa", BOOLEANS) + sub, connection("Aa.above", "Sub.x_in"))
    with pytest.raises(SspError, match=r"x_in -> Inner\.y_in: LinearTransformation on a Boolean connection"):
        ssp.load(write(folder, ssd(top)))
