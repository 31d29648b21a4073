/* The FMI 2.0 co-simulation layer shared by the native twins (in the spirit of Reference-FMUs'
 * src/cosimulation.c): instances, the variable store, the checks on what the host sets, the
 * state machine, FMU state get/set/serialisation and logging.  The laws are the model file's
 * (model.h).  It behaves as the Python FMUs' base class does where FMI leaves a choice:
 *
 * - a Real that is not finite, or beyond its unit's plausible magnitude (inputs) or its
 *   min/max (parameters), is refused with a message naming the variable (and the time, for an
 *   input); the set returns fmi2Warning and keeps the old value, and every fmi2DoStep is refused
 *   with fmi2Discard until a valid value is set again; a refused parameter fails initialisation;
 * - parameters and outputs cannot be set after initialisation (FMI 2.0 section 3.2.3, the state
 *   machine of a co-simulation slave: fixed parameters only before fmi2ExitInitializationMode);
 * - the outputs at the start time are published on entering initialisation mode.
 *
 * The FMU state is the whole instance data (the variables, which the host set, the model's own
 * state, the time and the mode): saved, restored and serialised as one block (section 2.1.8). */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef MODEL_NSTATE_ALLOC
#define MODEL_NSTATE_ALLOC (MODEL_NSTATE > 0 ? MODEL_NSTATE : 1)
#endif

enum { M_INSTANTIATED, M_INIT, M_STEPPING, M_TERMINATED, M_ERROR };

typedef struct {
    double time;
    int mode;
    int faults;                          /* variables whose last set was refused */
    double v[MODEL_NVARS];
    unsigned char set[MODEL_NVARS];
    unsigned char fault[MODEL_NVARS];
    double state[MODEL_NSTATE_ALLOC];
} Data;

typedef struct {
    Data d;
    char name[256];
    int logging;
    fmi2CallbackFunctions cb;
    char message[MESSAGE_SIZE];
} Instance;

#define SERIAL_MAGIC "MRNS0001"

static void logf_(Instance *in, fmi2Status st, const char *cat, const char *fmt, ...) {
    char text[MESSAGE_SIZE + 256];
    va_list ap;
    if (!in->cb.logger) return;
    if (st == fmi2OK && !in->logging) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the text goes as an argument, never as the format: a '%' in it must not reach printf */
    in->cb.logger(in->cb.componentEnvironment, in->name, st, cat, "%s", text);
}

static void start_values(Data *d) {
    memset(d, 0, sizeof *d);
    for (int i = 0; i < MODEL_NVARS; i++) d->v[i] = MODEL_VARS[i].start;
    d->mode = M_INSTANTIATED;
}

static const char *type_name(int t) { return t == VT_REAL ? "Real" : t == VT_INTEGER ? "Integer" : "Boolean"; }

/* The value reference vr of type t, or a logged error. */
static int checked_vr(Instance *in, fmi2ValueReference vr, int t, const char *call) {
    if (vr >= MODEL_NVARS || MODEL_VARS[vr].type != t) {
        logf_(in, fmi2Error, "logStatusError", "%s: %s: valueReference %u is not a %s variable of %s",
              MODEL_IDENTIFIER, call, (unsigned)vr, type_name(t), MODEL_IDENTIFIER);
        return 0;
    }
    return 1;
}

static fmi2Status set_value(Instance *in, fmi2ValueReference vr, double x) {
    const VarInfo *var = &MODEL_VARS[vr];
    Data *d = &in->d;
    const char *why = NULL;
    char bound[64] = "";
    if (var->causality == VC_OUTPUT || var->causality == VC_LOCAL) {
        logf_(in, fmi2Error, "logStatusError", "%s: '%s' is an output and cannot be set", MODEL_IDENTIFIER,
              var->name);
        return fmi2Error;
    }
    if (var->causality == VC_PARAMETER && d->mode != M_INSTANTIATED && d->mode != M_INIT) {
        logf_(in, fmi2Error, "logStatusError", "%s: parameter '%s' cannot be set after initialisation",
              MODEL_IDENTIFIER, var->name);
        return fmi2Error;
    }
    d->set[vr] = 1;
    if (!isfinite(x)) why = "is not finite";
    else if (var->type != VT_BOOLEAN && var->causality == VC_INPUT && fabs(x) > var->max) {
        snprintf(bound, sizeof bound, "exceeds the plausible magnitude %g", var->max);
        why = bound;
    } else if (var->type != VT_BOOLEAN && var->causality == VC_PARAMETER && x < var->min) {
        snprintf(bound, sizeof bound, "is below its minimum %g", var->min);
        why = bound;
    } else if (var->type != VT_BOOLEAN && var->causality == VC_PARAMETER && x > var->max) {
        snprintf(bound, sizeof bound, "is above its maximum %g", var->max);
        why = bound;
    }
    if (why) {
        if (var->causality == VC_INPUT)
            snprintf(in->message, MESSAGE_SIZE, "%s: input '%s' = %g %s at t = %g s", MODEL_IDENTIFIER,
                     var->name, x, why, d->time);
        else
            snprintf(in->message, MESSAGE_SIZE, "%s: parameter '%s' = %g %s", MODEL_IDENTIFIER, var->name, x, why);
        logf_(in, fmi2Error, "logStatusError", "%s", in->message);
        if (!d->fault[vr]) d->faults++;
        d->fault[vr] = 1;
        return fmi2Warning;
    }
    if (d->fault[vr]) d->faults--;  /* a valid value again: the fault is over */
    d->fault[vr] = 0;
    d->v[vr] = x;
    return fmi2OK;
}

/* The first refused variable's message, for a refused step or initialisation. */
static int first_fault(Instance *in, char *out, size_t n) {
    for (int i = 0; i < MODEL_NVARS; i++)
        if (in->d.fault[i]) {
            snprintf(out, n, "%s: %s '%s' was refused (see the earlier message)", MODEL_IDENTIFIER,
                     MODEL_VARS[i].causality == VC_INPUT ? "input" : "parameter", MODEL_VARS[i].name);
            return 1;
        }
    return 0;
}

static int initialize(Instance *in) {
    ModelContext ctx = {in->d.v, in->d.set, in->d.state, in->d.time, in->message};
    char why[MESSAGE_SIZE];
    for (int i = 0; i < MODEL_NVARS; i++)
        if (in->d.fault[i] && MODEL_VARS[i].causality == VC_PARAMETER) {
            first_fault(in, why, sizeof why);
            logf_(in, fmi2Error, "logStatusError", "%s", why);
            return -1;
        }
    in->message[0] = 0;
    if (model_initialize(&ctx) != 0) {
        logf_(in, fmi2Error, "logStatusError", "%s: initialisation failed: %s", MODEL_IDENTIFIER, in->message);
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Instance *in;
    (void)resources;
    (void)visible;
    if (!cb || !cb->logger) return NULL;
    in = (Instance *)calloc(1, sizeof *in);
    if (!in) return NULL;
    in->cb = *cb;
    in->logging = logging;
    snprintf(in->name, sizeof in->name, "%s", name ? name : MODEL_IDENTIFIER);
    if (type != fmi2CoSimulation) {
        logf_(in, fmi2Error, "logStatusError", "%s is a co-simulation FMU: fmi2ModelExchange is not provided",
              MODEL_IDENTIFIER);
        free(in);
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        logf_(in, fmi2Error, "logStatusError", "%s: GUID '%s' is not this FMU's ('%s')", MODEL_IDENTIFIER,
              guid ? guid : "(null)", MODEL_GUID);
        free(in);
        return NULL;
    }
    start_values(&in->d);
    return in;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n;
    (void)cats;
    ((Instance *)c)->logging = on;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) {
    Instance *in = (Instance *)c;
    (void)tolDef;
    (void)tol;
    (void)stopDef;
    (void)stop;
    if (in->d.mode != M_INSTANTIATED) {
        logf_(in, fmi2Error, "logStatusError", "%s: fmi2SetupExperiment after initialisation", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    in->d.time = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (in->d.mode != M_INSTANTIATED) {
        logf_(in, fmi2Error, "logStatusError", "%s: fmi2EnterInitializationMode outside the instantiated state",
              MODEL_IDENTIFIER);
        return fmi2Error;
    }
    in->d.mode = M_INIT;
    /* A trial, where a refusal can still be logged.  A model whose outputs at t0 follow from its
     * parameters alone publishes them, for a master propagating initial values; one whose outputs
     * answer its inputs keeps its start outputs until the initialisation ends (as its Python FMU). */
    if (MODEL_PUBLISH_ON_ENTER) return initialize(in) != 0 ? fmi2Error : fmi2OK;
    {
        double kept[MODEL_NVARS];
        int failed;
        memcpy(kept, in->d.v, sizeof kept);
        failed = initialize(in) != 0;
        for (int i = 0; i < MODEL_NVARS; i++)
            if (MODEL_VARS[i].causality == VC_OUTPUT) in->d.v[i] = kept[i];
        return failed ? fmi2Error : fmi2OK;
    }
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (in->d.mode != M_INIT) {
        logf_(in, fmi2Error, "logStatusError", "%s: fmi2ExitInitializationMode outside Initialization Mode",
              MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (initialize(in) != 0) {
        in->d.mode = M_ERROR;
        return fmi2Error;
    }
    in->d.mode = M_STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->d.mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = (Instance *)c;
    start_values(&in->d);
    return fmi2OK;
}

#define GETTER(FN, T, TYPE, CONV)                                                                     \
    fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t n, T value[]) {              \
        Instance *in = (Instance *)c;                                                                 \
        for (size_t i = 0; i < n; i++) {                                                              \
            if (!checked_vr(in, vr[i], TYPE, #FN)) return fmi2Error;                                  \
            value[i] = CONV(in->d.v[vr[i]]);                                                          \
        }                                                                                             \
        return fmi2OK;                                                                                \
    }
#define AS_REAL(x) (x)
#define AS_INT(x) ((fmi2Integer)(x))
#define AS_BOOL(x) ((x) != 0.0 ? fmi2True : fmi2False)
GETTER(fmi2GetReal, fmi2Real, VT_REAL, AS_REAL)
GETTER(fmi2GetInteger, fmi2Integer, VT_INTEGER, AS_INT)
GETTER(fmi2GetBoolean, fmi2Boolean, VT_BOOLEAN, AS_BOOL)

#define SETTER(FN, T, TYPE, CONV)                                                                     \
    fmi2Status FN(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T value[]) {        \
        Instance *in = (Instance *)c;                                                                 \
        fmi2Status worst = fmi2OK;                                                                    \
        for (size_t i = 0; i < n; i++) {                                                              \
            fmi2Status s;                                                                             \
            if (!checked_vr(in, vr[i], TYPE, #FN)) return fmi2Error;                                  \
            s = set_value(in, vr[i], CONV(value[i]));                                                 \
            if (s == fmi2Error) return s;                                                             \
            if (s > worst) worst = s;                                                                 \
        }                                                                                             \
        return worst;                                                                                 \
    }
#define FROM_BOOL(x) ((x) ? 1.0 : 0.0)
SETTER(fmi2SetReal, fmi2Real, VT_REAL, AS_REAL)
SETTER(fmi2SetInteger, fmi2Integer, VT_INTEGER, (double))
SETTER(fmi2SetBoolean, fmi2Boolean, VT_BOOLEAN, FROM_BOOL)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Instance *in = (Instance *)c;
    (void)value;
    if (n == 0) return fmi2OK;
    logf_(in, fmi2Error, "logStatusError", "%s: valueReference %u is not a String variable (it has none)",
          MODEL_IDENTIFIER, (unsigned)vr[0]);
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    return fmi2GetString(c, vr, n, (fmi2String *)value);
}

/* ------------------------------------------------------------------------------ FMU state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = (Instance *)c;
    Data *d = *state ? (Data *)*state : (Data *)malloc(sizeof(Data));
    if (!d) return fmi2Error;
    *d = in->d;
    *state = d;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    if (!state) return fmi2Error;
    ((Instance *)c)->d = *(Data *)state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

static size_t serial_size(void) { return 8 + sizeof MODEL_GUID + sizeof(uint32_t) + sizeof(Data); }

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c;
    (void)state;
    *size = serial_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    Instance *in = (Instance *)c;
    uint32_t n = (uint32_t)sizeof(Data);
    char *p = (char *)bytes;
    if (!state || size < serial_size()) {
        logf_(in, fmi2Error, "logStatusError", "%s: fmi2SerializeFMUstate needs %zu bytes", MODEL_IDENTIFIER,
              serial_size());
        return fmi2Error;
    }
    memcpy(p, SERIAL_MAGIC, 8);
    memcpy(p + 8, MODEL_GUID, sizeof MODEL_GUID);
    memcpy(p + 8 + sizeof MODEL_GUID, &n, sizeof n);
    memcpy(p + 8 + sizeof MODEL_GUID + sizeof n, state, sizeof(Data));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Instance *in = (Instance *)c;
    const char *p = (const char *)bytes;
    uint32_t n = 0;
    if (size == serial_size()) memcpy(&n, p + 8 + sizeof MODEL_GUID, sizeof n);
    if (size != serial_size() || memcmp(p, SERIAL_MAGIC, 8) != 0 || memcmp(p + 8, MODEL_GUID, sizeof MODEL_GUID) != 0
        || n != sizeof(Data)) {
        logf_(in, fmi2Error, "logStatusError", "%s: the serialised FMU state (%zu bytes) is not one of this FMU's",
              MODEL_IDENTIFIER, size);
        return fmi2Error;
    }
    if (!*state) *state = malloc(sizeof(Data));
    if (!*state) return fmi2Error;
    memcpy(*state, p + 8 + sizeof MODEL_GUID + sizeof n, sizeof(Data));
    return fmi2OK;
}

/* ------------------------------------------------------------------------------ stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *in = (Instance *)c;
    ModelContext ctx = {in->d.v, in->d.set, in->d.state, t, in->message};
    char why[MESSAGE_SIZE];
    (void)noSetPrior;
    if (in->d.mode != M_STEPPING) {
        logf_(in, fmi2Error, "logStatusError", "%s: fmi2DoStep outside step mode", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (in->d.faults && first_fault(in, why, sizeof why)) {
        logf_(in, fmi2Error, "logStatusError", "%s; step refused", why);
        return fmi2Discard;
    }
    if (!(isfinite(h) && h > 0.0)) {
        logf_(in, fmi2Error, "logStatusError", "%s: step size h = %g s at t = %g s must be a positive number",
              MODEL_IDENTIFIER, h, t);
        return fmi2Error;
    }
    in->message[0] = 0;
    in->d.time = t;
    if (model_step(&ctx, t, h) != 0) {
        logf_(in, fmi2Error, "logStatusError", "%s: step at t = %g s (h = %g s) failed: %s", MODEL_IDENTIFIER, t, h,
              in->message);
        return fmi2Discard;
    }
    in->d.time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

static fmi2Status no_such(fmi2Component c, const char *what) {
    logf_((Instance *)c, fmi2Error, "logStatusError", "%s: %s is not provided", MODEL_IDENTIFIER, what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz;
    return no_such(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return no_such(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return no_such(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return no_such(c, "fmi2GetStatus (no asynchronous steps)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *in = (Instance *)c;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->d.time;
        return fmi2OK;
    }
    return no_such(c, "fmi2GetRealStatus of this kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return no_such(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return no_such(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return no_such(c, "fmi2GetStringStatus");
}

/* Model-exchange entry points: declared by fmi2Functions.h, not provided by a co-simulation FMU
 * (tools resolve every symbol of the header, so they exist and refuse). */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return no_such(c, "fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) { (void)e; return no_such(c, "fmi2NewDiscreteStates"); }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return no_such(c, "fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean a, fmi2Boolean *b, fmi2Boolean *d) {
    (void)a; (void)b; (void)d;
    return no_such(c, "fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { (void)t; return no_such(c, "fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    (void)x; (void)n;
    return no_such(c, "fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real x[], size_t n) { (void)x; (void)n; return no_such(c, "fmi2GetDerivatives"); }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real x[], size_t n) {
    (void)x; (void)n;
    return no_such(c, "fmi2GetEventIndicators");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    (void)x; (void)n;
    return no_such(c, "fmi2GetContinuousStates");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    (void)x; (void)n;
    return no_such(c, "fmi2GetNominalsOfContinuousStates");
}
