"""Each of our built FMUs against hostile inputs and parameters (one fresh process per FMU).

Every Real input is set in turn to NaN, +inf, -inf and 1e300: the next step
must be refused (an error status) with a logged error naming the input, the
outputs must stay finite and unchanged, and once the input is valid again
the FMU must step normally.  Every Real parameter set to NaN, and parameters
outside their declared ranges, must make the initialisation fail with a
message naming the parameter.  The probing process must exit cleanly (no
crash, no hang: it has a time budget).
"""

from __future__ import annotations

import math
from pathlib import Path

import fmpy
import pytest
from reliability_driver import in_fresh_process, probe

BAD_VALUES = [math.nan, math.inf, -math.inf, 1e300]
H = 0.01
BUDGET_S = 120.0
"""Wall time allowed for one FMU's probe (every input and parameter case) before it counts as a hang."""
PARAMS_PER_PROCESS = 40

OUT_OF_RANGE = {
    "Plant": {"h_max": -1.0, "mass.m": -1.0, "environment.rho": 0.0, "engines.T_max": -25.5},
    "Scenario": {"scenario": 7, "seed": -1},
    "Controller": {"mass.m": 0.0, "geometry.S": -1.0},
    "Allocator": {"alpha_balance": 5, "solver_backend": -1, "engines.T_max": 0.0},
}
"""Per FMU, parameters with values outside their declared ranges (min/max, or 'must be > 0')."""


def real_parameters(fmu: Path) -> list[str]:
    md = fmpy.read_model_description(str(fmu))
    return [v.name for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]


@pytest.fixture(scope="module", params=["Plant", "Controller", "Scenario", "Allocator"])
def probed(request: pytest.FixtureRequest, built_fmus: dict[str, Path]) -> tuple[str, dict]:
    name = request.param
    if name not in built_fmus:
        pytest.fail(f"{name}.fmu was not built: fmus/build.py's REGISTRY lists it")
    fmu = built_fmus[name]
    bad_params = {p: math.nan for p in real_parameters(fmu)} | OUT_OF_RANGE[name]
    result, code, err = in_fresh_process(probe, str(fmu), BAD_VALUES, H, {}, BUDGET_S, timeout=BUDGET_S + 60)
    assert code == 0 and result is not None, f"the probe of {name} crashed (exit {code}):\n{err}"
    # Every refused parameter ends its instance in fmi2Fatal, which pythonfmu 0.7.0 handles by
    # tearing the Python instance down inside the call; a few hundred of those in one process
    # were seen to corrupt its heap. So the parameter cases run in batches, a fresh process each.
    items = list(bad_params.items())
    result["params"] = []
    for k in range(0, len(items), PARAMS_PER_PROCESS):
        part, code, err = in_fresh_process(probe, str(fmu), [], H, dict(items[k:k + PARAMS_PER_PROCESS]),
                                           BUDGET_S, timeout=BUDGET_S + 60)
        assert code == 0 and part is not None, f"the probe of {name} crashed (exit {code}):\n{err}"
        result["params"] += part["params"]
    assert len(result["params"]) == len(items)
    return name, result


@pytest.mark.fmu
def test_every_bad_input_is_refused_naming_it_and_the_fmu_recovers(probed: tuple[str, dict]) -> None:
    name, r = probed
    assert len(r["cases"]) == len(r["inputs"]) * len(BAD_VALUES)
    for c in r["cases"]:
        where = f"{name}.{c['input']} = {c['value']}"
        assert c["step_refused"], f"{where}: the step was not refused"
        assert c["named"], f"{where}: no logged error names the input ({c['message']!r})"
        assert c["outputs_finite"] and c["outputs_kept"], f"{where}: the outputs changed or are not finite"
        assert c["recovered"], f"{where}: no normal step once the input was valid again"


@pytest.mark.fmu
def test_every_bad_parameter_fails_initialisation_naming_it(probed: tuple[str, dict]) -> None:
    name, r = probed
    assert r["params"], name
    for p in r["params"]:
        where = f"{name}.{p['parameter']} = {p['value']}"
        assert p["refused"], f"{where}: initialisation accepted it"
        assert p["named"], f"{where}: no logged error names the parameter ({p['message']!r})"


def test_scenario_has_no_inputs_so_only_parameters_are_probed(built_fmus: dict[str, Path]) -> None:
    md = fmpy.read_model_description(str(built_fmus["Scenario"]))
    assert not [v for v in md.modelVariables if v.causality == "input"]
