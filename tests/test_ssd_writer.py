"""The libcosim-subset SSD generator: the closed loop from the signal tables, schema-valid, fully wired."""

from __future__ import annotations

from pathlib import Path

from lxml import etree

from microraptor import signals
from orchestration import ssd_writer as w
from orchestration import ssp

SOURCES = {n: f"resources/{n}.fmu" for n in w.CLOSED_LOOP_ORDER}


def test_closed_loop_ssd_validates_and_loads(tmp_path: Path) -> None:
    spec = w.closed_loop_ssd("example1", SOURCES, parameter_sets={"Scenario": "resources/example1.ssv"})
    w.write_ssv("example1", {"scenario": 1, "disturbance_on": False, "seed": 7}, tmp_path / "resources" /
                "example1.ssv")
    path = w.write_ssd(spec, tmp_path / "SystemStructure.ssd")  # schema-validated inside
    s = ssp.load(path, check_sources=False)  # and every structural check passes
    assert s.order == w.CLOSED_LOOP_ORDER
    assert s.default_experiment.base_step_size == 0.01 and s.default_experiment.stop_time == 280.0
    assert s.component("Scenario").parameters["scenario"].value == 1
    inputs = {(c.name, k.name) for c in s.components for k in c.connectors if k.kind == "input"}
    wired = {(c.end_element, c.end_connector) for c in s.connections}
    assert inputs == wired  # every input has exactly one source (the loader refuses two)
    n_inputs = (len(signals.CONTROLLER_INPUTS) + len(signals.ALLOCATOR_INPUTS) + len(signals.PLANT_INPUTS))
    assert len(s.connections) == n_inputs
    # the double meeting: stage-1 commands feed the controller, the controller's moments feed stage 2
    labels = {c.label for c in s.connections}
    assert "Allocator.alpha_c -> Controller.alpha_c" in labels and "Controller.l_c -> Allocator.l_c" in labels
    assert "Scenario.fan_on -> Plant.fan_on" in labels and "Allocator.T_L_cmd -> Plant.T_L_cmd" in labels


def test_libcosim_subset(tmp_path: Path) -> None:
    path = w.write_ssd(w.closed_loop_ssd("x", SOURCES), tmp_path / "x.ssd")
    text = path.read_text()
    root = etree.fromstring(path.read_bytes())
    nsmap = root.nsmap
    assert nsmap["ssd"] == ssp.NS["ssd"] and nsmap["ssc"] == ssp.NS["ssc"] and nsmap["osp"] == ssp.NS["osp"]
    assert "<ssd:Component " in text and "<ssd:Connection " in text and "<ssc:Real" in text
    assert "<osp:FixedStepAlgorithm baseStepSize=\"0.01\"/>" in text
    assert root.find("ssd:System/ssd:Elements/ssd:System", ssp.NS) is None  # flat
    for conn in root.iterfind(".//ssd:Connector", ssp.NS):
        typed = [c for c in conn if etree.QName(c).localname in ("Real", "Integer", "Boolean", "String")]
        assert len(typed) == 1, conn.get("name")  # a type on every connector
    for comp in root.iterfind(".//ssd:Component", ssp.NS):
        assert len(comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", ssp.NS)) <= 1
