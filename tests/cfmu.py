"""Build small FMI 2.0 Co-Simulation FMUs from C with gcc (not pythonfmu), for the master's tests.

``Filter``: a first-order low-pass ``y' = (u_eff - y) / tau`` with
``u_eff = k * u + amp * sin(t)`` (``t`` the communication point), advanced per
step with the exact exponential ``y += (1 - exp(-h / tau)) (u_eff - y)``.
Variables of all four FMI types:

- Real: ``u`` (input), ``y`` (output), ``tau``, ``y0``, ``amp``, ``thr``, ``fail_at`` (parameters);
- Integer: ``k`` (parameter, gain), ``n`` (output, steps taken);
- Boolean: ``enable`` (input; false freezes ``y``), ``above`` (output, ``y > thr``);
- String: ``label`` (parameter), ``tag`` (output, a copy of ``label``).

``fail_at >= 0`` makes ``fmi2DoStep`` return ``fmi2Error`` (with a logged
message) once ``t >= fail_at``.  The ``Euler`` variant has the same variables
under another model identifier and GUID but integrates with 8 explicit-Euler
substeps, so a swapped FMU gives different (close) numbers.

``Strict``: checks its communication points strictly and answers ``fmi2DoStep`` with the
status its parameters choose, for the master's conformance tests.

Checks (each a refused step: ``fmi2Error`` with a logged message naming the times):

- with ``grid_ns > 0``, every step must start where the last one ended (at first, the start
  time of ``fmi2SetupExperiment``) and end, in floating point, exactly on the next point of
  its grid ``t0 + k grid_ns * 1e-9`` (each point the double nearest to that decimal time, as
  ``(double)ns / 1e9`` is), or on the stop time where that comes first;
- a step that ends past the stop time given to ``fmi2SetupExperiment`` is refused whatever
  ``grid_ns`` is (FMI 2.0 section 2.1.6).

From the communication point ``t >= at`` on, ``mode`` (:data:`STRICT_MODES`) chooses the status
of fmi2DoStep.  Variables: ``u`` (Real input, vr 0), ``t_end`` (Real output, vr 1: where its
last step ended), ``tol`` (Real output, vr 2: the tolerance of fmi2SetupExperiment, -1 when
not defined), ``at`` (Real parameter, vr 3), ``y`` (Real output, vr 4: the sum of ``u`` over its
steps), ``mode``, ``grid_ns`` (Integer parameters, vr 0, 1), ``n`` (Integer output, vr 2: steps
taken), ``trace`` (String parameter: a file that gets one line ``<instance> <call>`` for
``cancel``, ``terminate`` and ``free``).
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy

C_SOURCE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct {
    double u, y, tau, y0, amp, thr, fail_at;
    int k, n, enable, above;
    char label[256];
    const fmi2CallbackFunctions *cb;
    char name[128];
} Inst;

static void say(Inst *m, fmi2Status s, const char *msg) {
    if (m->cb && m->cb->logger) m->cb->logger(m->cb->componentEnvironment, m->name, s, "log", "%s", msg);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    if (type != fmi2CoSimulation || strcmp(guid, MODEL_GUID) != 0) return NULL;
    Inst *m = (Inst *)calloc(1, sizeof(Inst));
    m->tau = 0.5; m->y0 = 0.0; m->amp = 0.0; m->thr = 0.5; m->fail_at = -1.0;
    m->k = 1; m->enable = 1;
    strcpy(m->label, "filter");
    m->cb = cb;
    strncpy(m->name, name, sizeof(m->name) - 1);
    return m;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c; m->y = m->y0; m->above = m->y > m->thr; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c; m->y = m->y0; m->above = m->y > m->thr;
    if (!(m->tau > 0)) { say(m, fmi2Error, "tau must be > 0"); return fmi2Error; }
    return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->u; break; case 1: v[i] = m->y; break; case 2: v[i] = m->tau; break;
        case 3: v[i] = m->y0; break; case 4: v[i] = m->amp; break; case 5: v[i] = m->thr; break;
        case 6: v[i] = m->fail_at; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: m->u = v[i]; break; case 2: m->tau = v[i]; break; case 3: m->y0 = v[i]; break;
        case 4: m->amp = v[i]; break; case 5: m->thr = v[i]; break; case 6: m->fail_at = v[i]; break;
        default: say(m, fmi2Error, "variable cannot be set"); return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->k; break; case 1: v[i] = m->n; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] == 0) m->k = v[i]; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->enable; break; case 1: v[i] = m->above; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] == 0) m->enable = v[i] != 0; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] == 0 || vr[i] == 1) v[i] = m->label; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) return fmi2Error;
        strncpy(m->label, v[i] ? v[i] : "", sizeof(m->label) - 1);
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst *m = (Inst *)c;
    if (m->fail_at >= 0 && t >= m->fail_at) {
        char msg[128]; snprintf(msg, sizeof msg, "injected failure at t = %g", t);
        say(m, fmi2Error, msg); return fmi2Error; }
    double ue = m->k * m->u + m->amp * sin(t);
    if (m->enable) {
#ifdef EULER
        double hs = h / 8.0;
        for (int i = 0; i < 8; i++) m->y += hs / m->tau * (ue - m->y);
#else
        m->y += (1.0 - exp(-h / m->tau)) * (ue - m->y);
#endif
    }
    m->n += 1;
    m->above = m->y > m->thr;
    return fmi2OK;
}

#define STUB(sig) sig { return fmi2Error; }
STUB(fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s))
STUB(fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n))
STUB(fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n))
STUB(fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s))
STUB(fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
     const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real r[]))
STUB(fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
     const fmi2Integer o[], const fmi2Real v[]))
STUB(fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
     const fmi2Integer o[], fmi2Real v[]))
STUB(fmi2Status fmi2CancelStep(fmi2Component c))
STUB(fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
STUB(fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v))
STUB(fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
STUB(fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v))
STUB(fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v))
"""

MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{ident}" guid="{guid}" generationTool="gcc test build"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"
        initial="calculated">
      <Real/></ScalarVariable>
    <ScalarVariable name="tau" valueReference="2" causality="parameter" variability="fixed" initial="exact">
      <Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="3" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="amp" valueReference="4" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="thr" valueReference="5" causality="parameter" variability="fixed" initial="exact">
      <Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="6" causality="parameter" variability="fixed"
        initial="exact"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed" initial="exact">
      <Integer start="1"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="1" causality="output" variability="discrete"
        initial="calculated">
      <Integer/></ScalarVariable>
    <ScalarVariable name="enable" valueReference="0" causality="input" variability="discrete">
      <Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="above" valueReference="1" causality="output" variability="discrete"
        initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="label" valueReference="0" causality="parameter" variability="fixed" initial="exact">
      <String start="filter"/></ScalarVariable>
    <ScalarVariable name="tag" valueReference="1" causality="output" variability="discrete"
        initial="calculated"><String/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="13" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="4"/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="11" dependencies="4 6"/>
      <Unknown index="13" dependencies="12"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

VARIANTS = {
    "exact": ("Filter", "{8c4e810f-3df3-4a00-8276-176fa3c9f000}", []),
    "euler": ("EulerFilter", "{8c4e810f-3df3-4a00-8276-176fa3c9f001}", ["-DEULER"]),
}

# connector declarations of the Filter FMUs, for SSDs in the tests: (name, kind, type)
CONNECTORS = (
    ("u", "input", "Real"), ("enable", "input", "Boolean"),
    ("y", "output", "Real"), ("n", "output", "Integer"), ("above", "output", "Boolean"),
    ("tag", "output", "String"),
    ("tau", "parameter", "Real"), ("k", "parameter", "Integer"), ("label", "parameter", "String"),
)


def have_gcc() -> bool:
    return shutil.which("gcc") is not None


def build_filter_fmu(out_dir: Path, variant: str = "exact") -> Path:
    """Compile the Filter FMU (``variant`` ``"exact"`` or ``"euler"``) into ``out_dir``; return its path."""
    ident, guid, flags = VARIANTS[variant]
    work = out_dir / f"_{ident}_build"
    (work / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
    src = work / "model.c"
    src.write_text(C_SOURCE)
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = work / "binaries" / "linux64" / f"{ident}.so"
    subprocess.run(
        ["gcc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f'-DMODEL_GUID="{guid}"', *flags,
         f"-I{headers}", str(src), "-o", str(lib), "-lm"],
        check=True, capture_output=True, text=True,
    )
    (work / "modelDescription.xml").write_text(MODEL_DESCRIPTION.format(ident=ident, guid=guid))
    fmu = out_dir / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(work / "modelDescription.xml", "modelDescription.xml")
        zf.write(lib, f"binaries/linux64/{ident}.so")
    return fmu


# --------------------------------------------------------------------------- Strict
STRICT_MODES = {
    "none": 0,
    "terminate": 1,  # fmi2Discard, fmi2GetBooleanStatus(fmi2Terminated) true, last successful time t
    "discard": 2,  # fmi2Discard, fmi2Terminated false
    "warning": 3,  # fmi2Warning (the step is taken)
    "pending": 4,  # fmi2Pending (an asynchronous step)
    "shorten": 5,  # a step that would pass `at`: computed up to `at`, fmi2Discard, fmi2Terminated true
    "hang": 6,  # the step from `at` never returns (a hung FMU)
}

STRICT_GUID = "{3a0c5d8e-61f2-4b7a-9c3d-5e2f1a4b6c70}"

STRICT_SOURCE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"

typedef struct {
    double u, t_end, tol, at, stop, y, last_ok;
    int mode, grid_ns, n, stop_defined, terminated;
    long long t0_ns;
    char trace[1024];
    const fmi2CallbackFunctions *cb;
    char name[128];
} Inst;

static void say(Inst *m, fmi2Status s, const char *msg) {
    if (m->cb && m->cb->logger) m->cb->logger(m->cb->componentEnvironment, m->name, s, "log", "%s", msg);
}
static void trace(Inst *m, const char *what) {
    if (!m->trace[0]) return;
    FILE *f = fopen(m->trace, "a");
    if (f) { fprintf(f, "%s %s\n", m->name, what); fclose(f); }
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    if (type != fmi2CoSimulation || strcmp(guid, MODEL_GUID) != 0) return NULL;
    Inst *m = (Inst *)calloc(1, sizeof(Inst));
    m->at = 1e300; m->tol = -1.0;
    m->cb = cb;
    strncpy(m->name, name, sizeof(m->name) - 1);
    return m;
}
void fmi2FreeInstance(fmi2Component c) { Inst *m = (Inst *)c; if (!m) return; trace(m, "free"); free(m); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) {
    Inst *m = (Inst *)c;
    m->tol = td ? tol : -1.0; m->t_end = t0; m->t0_ns = llround(t0 * 1e9);
    m->stop_defined = sd; m->stop = t1;
    return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { trace((Inst *)c, "terminate"); return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->u; break; case 1: v[i] = m->t_end; break; case 2: v[i] = m->tol; break;
        case 3: v[i] = m->at; break; case 4: v[i] = m->y; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: m->u = v[i]; break; case 3: m->at = v[i]; break;
        default: say(m, fmi2Error, "variable cannot be set"); return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->mode; break; case 1: v[i] = m->grid_ns; break; case 2: v[i] = m->n; break;
        default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: m->mode = v[i]; break; case 1: m->grid_ns = v[i]; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] == 0) v[i] = m->trace; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) return fmi2Error;
        strncpy(m->trace, v[i] ? v[i] : "", sizeof(m->trace) - 1);
    }
    return fmi2OK;
}

static fmi2Status refuse(Inst *m, const char *what, double t, double h, double want) {
    char msg[256];
    snprintf(msg, sizeof msg, "step %.17g s + %.17g s: %s %.17g s", t, h, what, want);
    say(m, fmi2Error, msg);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst *m = (Inst *)c;
    double end = t + h;
    if (m->stop_defined && end > m->stop) return refuse(m, "ends past the stop time", t, h, m->stop);
    if (m->grid_ns > 0) {
        if (t != m->t_end) return refuse(m, "does not start where the last step ended,", t, h, m->t_end);
        double want = (double)(m->t0_ns + (long long)(m->n + 1) * m->grid_ns) / 1e9;
        if (m->stop_defined && want > m->stop) want = m->stop;
        if (end != want) return refuse(m, "does not end on the next grid point", t, h, want);
    }
    if (t >= m->at) {
        char msg[160];
        switch (m->mode) {
        case 1: m->terminated = 1; m->last_ok = t;
            snprintf(msg, sizeof msg, "the model ends at t = %g s", t); say(m, fmi2OK, msg);
            return fmi2Discard;
        case 2: snprintf(msg, sizeof msg, "step from t = %g s discarded", t); say(m, fmi2Warning, msg);
            return fmi2Discard;
        case 4: return fmi2Pending;
        case 6: for (;;) sleep(1);
        default: break;
        }
    }
    if (m->mode == 5 && end > m->at) {
        m->y += m->u * (m->at - t); m->t_end = m->at; m->n += 1;
        m->terminated = 1; m->last_ok = m->at;
        return fmi2Discard;
    }
    m->y += m->u * h;
    m->t_end = end;
    m->n += 1;
    if (m->mode == 3 && t >= m->at) {
        char msg[160]; snprintf(msg, sizeof msg, "injected warning at t = %g", t); say(m, fmi2Warning, msg);
        return fmi2Warning;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    Inst *m = (Inst *)c;
    if (k != fmi2Terminated) return fmi2Discard;
    *v = m->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Inst *m = (Inst *)c;
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = m->terminated ? m->last_ok : m->t_end;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { trace((Inst *)c, "cancel"); return fmi2OK; }

#define STUB(sig) sig { return fmi2Error; }
STUB(fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s))
STUB(fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n))
STUB(fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n))
STUB(fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s))
STUB(fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
     const fmi2ValueReference b[], size_t nb, const fmi2Real dv[], fmi2Real r[]))
STUB(fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
     const fmi2Integer o[], const fmi2Real v[]))
STUB(fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
     const fmi2Integer o[], fmi2Real v[]))
STUB(fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
STUB(fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
STUB(fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v))
"""

STRICT_MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{ident}" guid="{guid}" generationTool="gcc test build"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="{variable}"
      canRunAsynchronuously="true"/>
  <DefaultExperiment startTime="0" stopTime="1" tolerance="{tolerance}" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="t_end" valueReference="1" causality="output" variability="continuous"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="tol" valueReference="2" causality="output" variability="continuous"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="at" valueReference="3" causality="parameter" variability="fixed" initial="exact">
      <Real start="1e300"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="0" causality="parameter" variability="fixed" initial="exact">
      <Integer start="0"/></ScalarVariable>
    <ScalarVariable name="grid_ns" valueReference="1" causality="parameter" variability="fixed"
        initial="exact"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="2" causality="output" variability="discrete"
        initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="trace" valueReference="0" causality="parameter" variability="fixed"
        initial="exact"><String start=""/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="8" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

STRICT_TOLERANCE = 1e-7
"""The tolerance of the Strict FMU's DefaultExperiment."""

# connector declarations of the Strict FMU, for SSDs in the tests: (name, kind, type)
STRICT_CONNECTORS = (
    ("u", "input", "Real"), ("t_end", "output", "Real"), ("tol", "output", "Real"), ("y", "output", "Real"),
    ("n", "output", "Integer"), ("at", "parameter", "Real"), ("mode", "parameter", "Integer"),
    ("grid_ns", "parameter", "Integer"), ("trace", "parameter", "String"),
)


def build_strict_fmu(out_dir: Path, *, variable_steps: bool = True) -> Path:
    """Compile the Strict FMU into ``out_dir``; return its path.

    ``variable_steps=False`` declares ``canHandleVariableCommunicationStepSize="false"`` (model
    identifier ``FixedStrict``); the code is the same.
    """
    ident = "Strict" if variable_steps else "FixedStrict"
    work = out_dir / f"_{ident}_build"
    (work / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
    (work / "model.c").write_text(STRICT_SOURCE)
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = work / "binaries" / "linux64" / f"{ident}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f'-DMODEL_GUID="{STRICT_GUID}"',
                    f"-I{headers}", str(work / "model.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    (work / "modelDescription.xml").write_text(STRICT_MODEL_DESCRIPTION.format(
        ident=ident, guid=STRICT_GUID, variable=str(variable_steps).lower(), tolerance=STRICT_TOLERANCE))
    fmu = out_dir / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(work / "modelDescription.xml", "modelDescription.xml")
        zf.write(lib, f"binaries/linux64/{ident}.so")
    return fmu
