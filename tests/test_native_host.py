"""The FMUs in a native co-simulation host: a C program that loads them with dlopen, no Python of its own.

The host's environment is made by the ``export`` lines of the runtime
contract written into every FMU's documentation, so what the documentation
tells users is what is tested.  Checked here:

* every FMU the project builds gives, in the C host, the outputs it gives
  under fmpy on the same inputs, to round-off, for 1,000 steps, and the host
  process exits cleanly (the CasADi-using FMUs used to crash it at exit);
* the CasADi pattern that crashed native hosts (a ``casadi.Function`` built in
  ``__init__``, a module-level cache, ``%`` in log messages) runs 1,000 steps;
* a host whose Python lacks a package fails in ``fmi2Instantiate`` with a
  logged message naming that package;
* the one-line environment check of the documentation passes in the
  documented environment and fails without it.
"""

from __future__ import annotations

import functools
import gc
import math
import shutil
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest
from native_host.native import (
    compile_host,
    contract_lines,
    documented_environment,
    excitation,
    fmu_documentation,
    run_environment_check,
    run_fmpy,
    run_native,
)
from wrappers import load_wrapper, wrapper_class

from fmus.build import REGISTRY, RUNTIME_CONTRACT, FmuSource, build_id, build_one

ROOT = Path(__file__).resolve().parent.parent
PROBE_SOURCE = Path(__file__).with_name("native_host") / "microraptor_casadi_probe.py"
PROBE = FmuSource("CasadiProbe", PROBE_SOURCE, "CasADi probe (tests only)")


@functools.cache
def probe_class() -> type:
    """The probe's slave class in-process, loaded as the FMU loads it."""
    return load_wrapper(PROBE)


def percent_message() -> str:
    return sys.modules[probe_class().__module__].PERCENT_MESSAGE
if str(PROBE_SOURCE.parent) not in sys.path:  # the probe wrapper, importable in-process like the others
    sys.path.insert(0, str(PROBE_SOURCE.parent))
DOCS = ROOT / "docs" / "using-fmus-in-other-tools.md"
BUILT = [s.name for s in REGISTRY if s.script.exists()]

N_STEPS = 1000  # the issue asks for at least 1,000 steps of the CasADi-using FMUs
H = 0.01  # s, the project's control step
ROUND_OFF = 1e-12  # same code, same interpreter, same inputs: agreement to round-off
SEGFAULT = -11  # returncode of a process killed by SIGSEGV


@pytest.fixture(scope="session")
def native_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return compile_host(tmp_path_factory.mktemp("native_host"))


@pytest.fixture(scope="session")
def native_env() -> dict[str, str]:
    """The environment a user makes with the documented exports, using this test run's Python."""
    return documented_environment(RUNTIME_CONTRACT, Path(sys.executable).parent)


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The CasADi probe FMU, built with the project's build step and base class."""
    src = tmp_path_factory.mktemp("probe_src") / PROBE_SOURCE.name
    shutil.copy(PROBE_SOURCE, src)
    return build_one(FmuSource(PROBE.name, src, PROBE.summary),
                     tmp_path_factory.mktemp("probe_fmu"), build_id())


def _assert_clean_exit(run, what: str) -> None:
    assert run.returncode != SEGFAULT, f"{what}: the native host crashed (SIGSEGV)\n{run.log[-3000:]}"
    assert run.returncode == 0, f"{what}: native host exit status {run.returncode}\n{run.log[-3000:]}"
    assert "status=3" not in run.log and "status=4" not in run.log, f"{what}: errors logged\n{run.log}"


# ---------------------------------------------------------------------------- every built FMU
@pytest.mark.fmu
@pytest.mark.parametrize("name", BUILT)
def test_fmu_in_native_host_matches_fmpy(name, built_fmus, native_host, native_env, tmp_path):
    fmu = built_fmus[name]
    from fmpy import read_model_description

    inputs, rows = excitation(read_model_description(str(fmu)), N_STEPS, H)
    native = run_native(native_host, fmu, tmp_path, native_env, N_STEPS, H, inputs, rows)
    _assert_clean_exit(native, name)
    ref = run_fmpy(fmu, N_STEPS, H, inputs, rows)
    assert native.columns == ref.columns
    assert native.table.shape == (N_STEPS + 1, len(ref.columns))
    assert np.all(np.isfinite(ref.table))
    # Solver wall-clock diagnostics (the allocator's *_solve_time) measure the machine, not the model.
    same = [i for i, c in enumerate(ref.columns) if not c.endswith("_solve_time")]
    assert len(same) >= len(ref.columns) - 2
    np.testing.assert_allclose(native.table[:, same], ref.table[:, same], rtol=ROUND_OFF, atol=ROUND_OFF)
    # The run did something: some output moved (a frozen FMU would also "agree").
    assert np.ptp(ref.table[:, 1:], axis=0).max() > 0.0


def test_native_host_without_preload_fails_as_documented(built_fmus, native_host, native_env, tmp_path):
    """Without LD_PRELOAD the FMU's library does not load: the symptom the documentation names."""
    env = {k: v for k, v in native_env.items() if k != "LD_PRELOAD"}
    run = run_native(native_host, built_fmus[BUILT[0]], tmp_path, env, 1, H)
    assert run.returncode == 2
    assert "undefined symbol" in run.log and "_Py_NoneStruct" in run.log


# ---------------------------------------------------------------------------- the CasADi crash
def test_casadi_probe_runs_1000_native_steps(probe_fmu, native_host, native_env, tmp_path):
    u = np.array([[0.8 * math.sin(0.3 * k * H) + 0.1 * k * H] for k in range(N_STEPS)])
    run = run_native(native_host, probe_fmu, tmp_path, native_env, N_STEPS, H, ["u"], u, ["y"])
    _assert_clean_exit(run, "CasadiProbe")
    y = run.table[1:, 1]
    np.testing.assert_allclose(y, 2 * np.sin(u[:, 0]) + u[:, 0] ** 2, rtol=ROUND_OFF, atol=ROUND_OFF)
    # A message with printf conversions reaches the native logger intact (it used to crash it).
    assert run.log.count(f"category=logAll: {percent_message()}\n") == N_STEPS // 100


def test_casadi_probe_native_matches_fmpy(probe_fmu, native_host, native_env, tmp_path):
    u = np.linspace(-1.0, 1.0, 50)[:, None]
    run = run_native(native_host, probe_fmu, tmp_path, native_env, 50, H, ["u"], u)
    _assert_clean_exit(run, "CasadiProbe")
    np.testing.assert_allclose(run.table, run_fmpy(probe_fmu, 50, H, ["u"], u).table,
                               rtol=ROUND_OFF, atol=ROUND_OFF)


def test_log_escapes_printf_conversions():
    """pythonfmu passes the message as the logger's format: every '%' must arrive doubled."""
    slave = probe_class()(instance_name="inproc")
    slave.log(percent_message())
    sent = slave.log_queue[-1].msg
    assert sent.replace("%%", "").count("%") == 0
    assert sent.replace("%%", "%") == percent_message()


@pytest.mark.parametrize("name", BUILT)
def test_instance_is_freed_without_the_cycle_collector(name):
    """fmi2FreeInstance drops the last reference: the instance (and its CasADi objects) must go at once."""
    cls = wrapper_class(name)
    gc.disable()
    try:
        slave = cls(instance_name="inproc")
        ref = weakref.ref(slave)
        del slave
        assert ref() is None, f"{name}: the instance is kept alive by a reference cycle"
    finally:
        gc.enable()


# ---------------------------------------------------------------------------- wrong environment
_BLOCKER = """\
import sys


class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == {pkg!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None


sys.meta_path.insert(0, _Block())
"""


@pytest.mark.fmu
@pytest.mark.parametrize("pkg", ["numpy", "casadi"])
@pytest.mark.parametrize("logging", [True, False])
def test_missing_package_fails_instantiate_naming_it(pkg, logging, built_fmus, native_host, native_env,
                                                     tmp_path):
    """A host Python without ``pkg`` (blocked by a sitecustomize): fmi2Instantiate fails and says so."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_BLOCKER.format(pkg=pkg))
    env = dict(native_env, PYTHONPATH=f"{site}:{native_env['PYTHONPATH']}")
    run = run_native(native_host, built_fmus[BUILT[0]], tmp_path, env, 1, H, logging=logging)
    assert run.returncode == 3, run.log  # fmi2Instantiate returned NULL: no crash, no later failure
    expected = f"cannot import required package(s): {pkg} (ModuleNotFoundError"
    assert expected in run.log
    if logging:  # through the FMI logger at fmi2Fatal ...
        logged = run.log.split("[FMU log] status=4", 1)
        assert len(logged) == 2 and expected in logged[1]
    else:  # ... and on stderr for hosts that instantiate with loggingOn = false
        assert "[FMU log]" not in run.log


# ---------------------------------------------------------------------------- the documentation
def test_documented_check_passes_in_documented_environment(native_env):
    run = run_environment_check(RUNTIME_CONTRACT, native_env)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("FMU environment ok: Python")


def test_documented_check_fails_without_preload(native_env):
    env = {k: v for k, v in native_env.items() if k != "LD_PRELOAD"}
    run = run_environment_check(RUNTIME_CONTRACT, env)
    assert run.returncode != 0 and "LD_PRELOAD" in run.stderr


@pytest.mark.fmu
@pytest.mark.parametrize("name", BUILT)
def test_fmu_documentation_carries_the_runtime_contract(name, built_fmus):
    doc = fmu_documentation(built_fmus[name])
    exports, check = contract_lines(RUNTIME_CONTRACT)
    assert "Using this FMU in other tools" in doc
    for line in [*exports, check]:
        assert line in doc


def test_readme_section_matches_the_fmu_documentation():
    text = DOCS.read_text()
    exports, check = contract_lines(RUNTIME_CONTRACT)
    assert text.startswith("## Using the FMUs in other tools")
    for line in [*exports, check]:
        assert line in text, f"{DOCS.name} differs from the FMUs' runtime contract: {line}"
