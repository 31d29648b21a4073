"""A fault-injecting FMI 2.0 Co-Simulation FMU compiled from C with gcc, for the reliability tests.

``Faulty`` integrates ``y' = rate * y + u`` (explicit Euler over each step,
``y(0) = y0``) and has a direct feed-through output ``yf = u + y`` (declared in
``ModelStructure``: ``yf`` depends on ``u``).  From the communication point
``t >= fault_at`` on, it injects the fault chosen by the Integer parameter
``fault`` (:data:`FAULTS`), always with a logged message that names the
variable where there is one.  With ``trace`` set to a file name, it appends one
line ``<instance> <call>`` for each lifecycle call (``instantiate``,
``exit_init``, ``terminate``, ``free``; ``instantiate`` is written at
``fmi2EnterInitializationMode``, once ``trace`` is known) so a test can check that every
instance was terminated and freed.

Variables (value references):

- Real: ``u`` (0, input), ``y`` (1, output), ``yf`` (2, output), ``fault_at`` (3),
  ``rate`` (4), ``y0`` (5) (parameters);
- Integer: ``fault`` (0, parameter), ``n`` (1, output: steps taken);
- String: ``trace`` (0, parameter).
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import fmpy

FAULTS = {
    "none": 0,
    "step_error": 1,  # fmi2DoStep returns fmi2Error
    "step_discard": 2,  # fmi2DoStep returns fmi2Discard
    "step_fatal": 3,  # fmi2DoStep returns fmi2Fatal
    "nan_output": 4,  # y becomes NaN (fmi2DoStep returns fmi2OK)
    "get_error": 5,  # fmi2GetReal returns fmi2Error for y
    "set_error": 6,  # fmi2SetReal refuses u
    "init_error": 7,  # fmi2ExitInitializationMode returns fmi2Error
    "step_warning": 9,  # fmi2DoStep returns fmi2Warning (the run goes on)
}

GUID = "{5e1f6a2b-7c3d-4e8f-9a0b-1c2d3e4f5a6b}"
IDENT = "Faulty"

C_SOURCE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct {
    double u, y, yf, fault_at, rate, y0, t;
    int fault, n;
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
static int due(Inst *m, int kind) { return m->fault == kind && m->fault_at >= 0 && m->t >= m->fault_at; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    if (type != fmi2CoSimulation || strcmp(guid, MODEL_GUID) != 0) return NULL;
    size_t ln = strlen(name);
    if (ln >= 5 && strcmp(name + ln - 5, "_null") == 0) {  /* injected: no instance for *_null names */
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "log", "%s",
                                         "injected: fmi2Instantiate returns NULL");
        return NULL; }
    Inst *m = (Inst *)calloc(1, sizeof(Inst));
    m->fault_at = -1.0;
    m->cb = cb;
    strncpy(m->name, name, sizeof(m->name) - 1);
    return m;
}
void fmi2FreeInstance(fmi2Component c) { Inst *m = (Inst *)c; if (!m) return; trace(m, "free"); free(m); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                               fmi2Real t1) { ((Inst *)c)->t = t0; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c; m->y = m->y0; m->yf = m->u + m->y;
    trace(m, "instantiate");
    return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *m = (Inst *)c; m->y = m->y0; m->yf = m->u + m->y;
    trace(m, "exit_init");
    if (m->fault == 7) {
        say(m, fmi2Error, "injected: parameter rate rejected at initialisation"); return fmi2Error; }
    return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { trace((Inst *)c, "terminate"); return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 1 && due(m, 5)) {
            char msg[128];
            snprintf(msg, sizeof msg, "injected: variable y cannot be computed at t = %g", m->t);
            say(m, fmi2Error, msg); return fmi2Error; }
        switch (vr[i]) {
        case 0: v[i] = m->u; break; case 1: v[i] = m->y; break; case 2: v[i] = m->u + m->y; break;
        case 3: v[i] = m->fault_at; break; case 4: v[i] = m->rate; break; case 5: v[i] = m->y0; break;
        default: return fmi2Error; } }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0 && due(m, 6)) {
            char msg[128]; snprintf(msg, sizeof msg, "injected: input u = %g refused at t = %g", v[i], m->t);
            say(m, fmi2Error, msg); return fmi2Error; }
        switch (vr[i]) {
        case 0: m->u = v[i]; break; case 3: m->fault_at = v[i]; break; case 4: m->rate = v[i]; break;
        case 5: m->y0 = v[i]; break;
        default: say(m, fmi2Error, "variable cannot be set"); return fmi2Error; } }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) switch (vr[i]) {
        case 0: v[i] = m->fault; break; case 1: v[i] = m->n; break; default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t i = 0; i < n; i++) { if (vr[i] == 0) m->fault = v[i]; else return fmi2Error; }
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

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst *m = (Inst *)c;
    char msg[160];
    m->t = t;
    if (due(m, 1) || due(m, 2) || due(m, 3)) {
        static const char *what[] = {"", "Error", "Discard", "Fatal"};
        snprintf(msg, sizeof msg, "injected fmi2%s in fmi2DoStep at t = %g", what[m->fault], t);
        say(m, m->fault == 1 ? fmi2Error : m->fault == 2 ? fmi2Discard : fmi2Fatal, msg);
        return m->fault == 1 ? fmi2Error : m->fault == 2 ? fmi2Discard : fmi2Fatal;
    }
    m->y += h * (m->rate * m->y + m->u);
    m->n += 1;
    m->t = t + h;
    if (due(m, 4)) { m->y = NAN; snprintf(msg, sizeof msg, "injected: y is NaN from t = %g", t + h);
        say(m, fmi2Warning, msg); }
    if (due(m, 9)) { snprintf(msg, sizeof msg, "injected warning at t = %g", t); say(m, fmi2Warning, msg);
        return fmi2Warning; }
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
<fmiModelDescription fmiVersion="2.0" modelName="Faulty" guid="{guid}" generationTool="gcc test build"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Faulty" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="yf" valueReference="2" causality="output" variability="continuous"
        initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="fault_at" valueReference="3" causality="parameter" variability="fixed"
        initial="exact"><Real start="-1"/></ScalarVariable>
    <ScalarVariable name="rate" valueReference="4" causality="parameter" variability="fixed"
        initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="5" causality="parameter" variability="fixed"
        initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fault" valueReference="0" causality="parameter" variability="fixed"
        initial="exact"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="1" causality="output" variability="discrete"
        initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="trace" valueReference="0" causality="parameter" variability="fixed"
        initial="exact"><String start=""/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies="1"/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="6"/>
      <Unknown index="3" dependencies="1 6"/>
      <Unknown index="8" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

# connector declarations for SSDs in the tests: (name, kind, type)
CONNECTORS = (
    ("u", "input", "Real"), ("y", "output", "Real"), ("yf", "output", "Real"), ("n", "output", "Integer"),
    ("fault", "parameter", "Integer"), ("fault_at", "parameter", "Real"), ("rate", "parameter", "Real"),
    ("trace", "parameter", "String"),
)


def build_faulty_fmu(out_dir: Path) -> Path:
    """Compile the Faulty FMU into ``out_dir``; return its path.

    Besides :data:`FAULTS`, ``fmi2Instantiate`` returns NULL for an instance name
    ending in ``_null`` (a failure before any parameter can be set).
    """
    work = out_dir / "_Faulty_build"
    (work / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
    (work / "model.c").write_text(C_SOURCE)
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = work / "binaries" / "linux64" / f"{IDENT}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-fvisibility=hidden", f'-DMODEL_GUID="{GUID}"',
                    f"-I{headers}", str(work / "model.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    (work / "modelDescription.xml").write_text(MODEL_DESCRIPTION.format(guid=GUID))
    fmu = out_dir / f"{IDENT}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(work / "modelDescription.xml", "modelDescription.xml")
        zf.write(lib, f"binaries/linux64/{IDENT}.so")
    return fmu
