/*
 * fmu_host: a minimal native FMI 2.0 co-simulation host.
 *
 * It stands for the C/C++ tools (OMSimulator, libcosim's cosim, Simulink's
 * FMU block, ...) that users drop the project's FMUs into: it links no
 * Python, loads the FMU's shared library with dlopen, and runs the standard
 * calling sequence
 *
 *     fmi2Instantiate, fmi2SetupExperiment, fmi2EnterInitializationMode,
 *     fmi2Set* (start values), fmi2ExitInitializationMode,
 *     N x (fmi2Set* inputs, fmi2DoStep, fmi2Get* outputs),
 *     fmi2Terminate, fmi2FreeInstance
 *
 * printing the outputs as CSV on stdout (the first row after initialisation,
 * then one row after every step) and every FMU log message on stderr.
 *
 * Usage: fmu_host PLAN
 *
 * PLAN is a text file of whitespace-separated records:
 *
 *     library   PATH            the FMU's binaries/<platform>/<id>.so
 *     guid      GUID
 *     resources URI             file:// URI of the unzipped resources/ folder
 *     instance  NAME
 *     logging   0|1             loggingOn of fmi2Instantiate (default 1)
 *     step      H               communication step size [s]
 *     steps     N
 *     start     TYPE VR VALUE   set in initialisation mode (TYPE: R, I or B)
 *     output    TYPE VR NAME    a CSV column, in order
 *     input     TYPE VR         an input column of the rows below, in order
 *     row       V1 V2 ...       inputs set before step k (the k-th row); the last
 *                               row is held when there are fewer rows than steps
 *
 * Exit status: 0 on success; 2 for a bad plan or a library that does not load;
 * 3 when fmi2Instantiate returns NULL; 4 when an FMI call returns fmi2Error or
 * fmi2Fatal (the call and time are named on stderr).  fmi2Warning and
 * fmi2Discard are reported on stderr but do not stop the run.
 */

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VARS 512
#define MAX_TOKEN 4096

typedef struct {
    char type;            /* 'R', 'I' or 'B' */
    fmi2ValueReference vr;
    double value;         /* start value (start records only) */
    char name[256];       /* column name (output records only) */
} Var;

typedef struct {
    char library[MAX_TOKEN];
    char guid[MAX_TOKEN];
    char resources[MAX_TOKEN];
    char instance[2048];  /* the rest of its line: any name a host may pass, spaces included */
    int logging;
    double step;
    long steps;
    Var starts[MAX_VARS];
    int n_starts;
    Var outputs[MAX_VARS];
    int n_outputs;
    Var inputs[MAX_VARS];
    int n_inputs;
    double *rows;         /* n_rows x n_inputs */
    long n_rows;
    long cap_rows;
} Plan;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    /* As FMI 2.0 says and as native tools do: the message is a printf format. */
    va_list args;
    (void)env;
    fprintf(stderr, "[FMU log] status=%d instance=%s category=%s: ", (int)status,
            instance ? instance : "?", category ? category : "");
    va_start(args, message);
    if (message) vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
    fflush(stderr);
}

static int fail(const char *what)
{
    fprintf(stderr, "fmu_host: %s\n", what);
    return 2;
}

static int read_var(FILE *f, Var *v, int with_value, int with_name)
{
    char type[16];
    unsigned int vr;
    if (fscanf(f, "%15s %u", type, &vr) != 2) return 0;
    if (type[0] != 'R' && type[0] != 'I' && type[0] != 'B') return 0;
    v->type = type[0];
    v->vr = vr;
    if (with_value && fscanf(f, "%lf", &v->value) != 1) return 0;
    if (with_name && fscanf(f, "%255s", v->name) != 1) return 0;
    return 1;
}

static int read_rest_of_line(FILE *f, char *out, size_t size)
{
    size_t n;
    if (fgetc(f) != ' ' || !fgets(out, (int)size, f)) return 0;
    n = strlen(out);
    if (n && out[n - 1] == '\n') out[--n] = '\0';
    return n > 0;
}

static int read_plan(const char *path, Plan *p)
{
    char key[64];
    FILE *f = fopen(path, "r");
    if (!f) return fail("cannot open the plan file");
    memset(p, 0, sizeof(*p));
    p->logging = 1;
    strcpy(p->instance, "native");
    while (fscanf(f, "%63s", key) == 1) {
        int ok = 1;
        if (!strcmp(key, "library")) ok = fscanf(f, "%4095s", p->library) == 1;
        else if (!strcmp(key, "guid")) ok = fscanf(f, "%4095s", p->guid) == 1;
        else if (!strcmp(key, "resources")) ok = fscanf(f, "%4095s", p->resources) == 1;
        else if (!strcmp(key, "instance")) ok = read_rest_of_line(f, p->instance, sizeof p->instance);
        else if (!strcmp(key, "logging")) ok = fscanf(f, "%d", &p->logging) == 1;
        else if (!strcmp(key, "step")) ok = fscanf(f, "%lf", &p->step) == 1;
        else if (!strcmp(key, "steps")) ok = fscanf(f, "%ld", &p->steps) == 1;
        else if (!strcmp(key, "start"))
            ok = p->n_starts < MAX_VARS && read_var(f, &p->starts[p->n_starts++], 1, 0);
        else if (!strcmp(key, "output"))
            ok = p->n_outputs < MAX_VARS && read_var(f, &p->outputs[p->n_outputs++], 0, 1);
        else if (!strcmp(key, "input"))
            ok = p->n_rows == 0 && p->n_inputs < MAX_VARS && read_var(f, &p->inputs[p->n_inputs++], 0, 0);
        else if (!strcmp(key, "row")) {
            if (p->n_rows == p->cap_rows) {
                p->cap_rows = p->cap_rows ? 2 * p->cap_rows : 1024;
                p->rows = realloc(p->rows, sizeof(double) * (size_t)(p->cap_rows * (p->n_inputs + 1)));
                if (!p->rows) { fclose(f); return fail("out of memory"); }
            }
            for (int i = 0; ok && i < p->n_inputs; i++)
                ok = fscanf(f, "%lf", &p->rows[p->n_rows * p->n_inputs + i]) == 1;
            p->n_rows++;
        } else ok = 0;
        if (!ok) {
            fprintf(stderr, "fmu_host: bad plan record '%s'\n", key);
            fclose(f);
            return 2;
        }
    }
    fclose(f);
    if (!p->library[0] || !p->guid[0] || !p->resources[0] || p->step <= 0.0 || p->steps < 0)
        return fail("the plan needs library, guid, resources, step > 0 and steps >= 0");
    return 0;
}

/* The FMI functions the host calls, looked up by name with dlsym. */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2GetRealTYPE *getReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2DoStepTYPE *doStep;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *freeInstance;
} Api;

static int load_api(void *lib, Api *a)
{
#define SYM(field, name)                                                   \
    do {                                                                   \
        *(void **)(&a->field) = dlsym(lib, name);                          \
        if (!a->field) {                                                   \
            fprintf(stderr, "fmu_host: symbol %s not found\n", name);     \
            return 2;                                                      \
        }                                                                  \
    } while (0)
    SYM(instantiate, "fmi2Instantiate");
    SYM(setupExperiment, "fmi2SetupExperiment");
    SYM(enterInitializationMode, "fmi2EnterInitializationMode");
    SYM(exitInitializationMode, "fmi2ExitInitializationMode");
    SYM(setReal, "fmi2SetReal");
    SYM(setInteger, "fmi2SetInteger");
    SYM(setBoolean, "fmi2SetBoolean");
    SYM(getReal, "fmi2GetReal");
    SYM(getInteger, "fmi2GetInteger");
    SYM(getBoolean, "fmi2GetBoolean");
    SYM(doStep, "fmi2DoStep");
    SYM(terminate, "fmi2Terminate");
    SYM(freeInstance, "fmi2FreeInstance");
#undef SYM
    return 0;
}

static int check(fmi2Status s, const char *call, double t)
{
    if (s == fmi2OK) return 0;
    fprintf(stderr, "fmu_host: %s returned status %d at t = %.17g\n", call, (int)s, t);
    fflush(stderr);
    return s >= fmi2Error;
}

/* Set one value of a Var with the typed setter. */
static fmi2Status set_one(const Api *a, fmi2Component c, const Var *v, double value)
{
    if (v->type == 'R') return a->setReal(c, &v->vr, 1, &value);
    fmi2Integer i = (fmi2Integer)value;
    if (v->type == 'I') return a->setInteger(c, &v->vr, 1, &i);
    fmi2Boolean b = value != 0.0 ? fmi2True : fmi2False;
    return a->setBoolean(c, &v->vr, 1, &b);
}

static int print_row(const Api *a, fmi2Component c, const Plan *p, double t)
{
    printf("%.17g", t);
    for (int i = 0; i < p->n_outputs; i++) {
        const Var *v = &p->outputs[i];
        fmi2Status s;
        if (v->type == 'R') {
            fmi2Real x = 0.0;
            s = a->getReal(c, &v->vr, 1, &x);
            printf(",%.17g", x);
        } else if (v->type == 'I') {
            fmi2Integer x = 0;
            s = a->getInteger(c, &v->vr, 1, &x);
            printf(",%d", (int)x);
        } else {
            fmi2Boolean x = 0;
            s = a->getBoolean(c, &v->vr, 1, &x);
            printf(",%d", x ? 1 : 0);
        }
        if (check(s, "fmi2Get*", t)) return 1;
    }
    printf("\n");
    return 0;
}

int main(int argc, char **argv)
{
    Plan *p;
    Api api;
    int rc;
    if (argc != 2) {
        fprintf(stderr, "usage: fmu_host PLAN\n");
        return 2;
    }
    p = calloc(1, sizeof(Plan));
    if (!p) return fail("out of memory");
    if ((rc = read_plan(argv[1], p)) != 0) return rc;

    void *lib = dlopen(p->library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmu_host: dlopen failed: %s\n", dlerror());
        return 2;
    }
    if ((rc = load_api(lib, &api)) != 0) return rc;

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = api.instantiate(p->instance, fmi2CoSimulation, p->guid, p->resources, &cb,
                                      fmi2False, p->logging ? fmi2True : fmi2False);
    if (!c) {
        fprintf(stderr, "fmu_host: fmi2Instantiate returned NULL\n");
        return 3;
    }

    double t = 0.0;
    int bad = check(api.setupExperiment(c, fmi2False, 0.0, t, fmi2False, 0.0), "fmi2SetupExperiment", t);
    if (!bad) bad = check(api.enterInitializationMode(c), "fmi2EnterInitializationMode", t);
    for (int i = 0; !bad && i < p->n_starts; i++)
        bad = check(set_one(&api, c, &p->starts[i], p->starts[i].value), "fmi2Set* (start)", t);
    if (!bad) bad = check(api.exitInitializationMode(c), "fmi2ExitInitializationMode", t);

    if (!bad) {
        printf("time");
        for (int i = 0; i < p->n_outputs; i++) printf(",%s", p->outputs[i].name);
        printf("\n");
        bad = print_row(&api, c, p, t);
    }
    for (long k = 0; !bad && k < p->steps; k++) {
        if (p->n_rows > 0) {
            const double *row = &p->rows[(k < p->n_rows ? k : p->n_rows - 1) * p->n_inputs];
            for (int i = 0; !bad && i < p->n_inputs; i++)
                bad = check(set_one(&api, c, &p->inputs[i], row[i]), "fmi2Set* (input)", t);
        }
        if (bad) break;
        /* Time as an integer count of steps times h, never accumulated. */
        t = (double)k * p->step;
        bad = check(api.doStep(c, t, p->step, fmi2True), "fmi2DoStep", t);
        t = (double)(k + 1) * p->step;
        if (!bad) bad = print_row(&api, c, p, t);
    }
    fflush(stdout);
    if (!bad) bad = check(api.terminate(c), "fmi2Terminate", t);
    api.freeInstance(c);
    free(p->rows);
    free(p);
    /* The library is not dlclose'd: pythonfmu keeps a thread and the interpreter alive. */
    return bad ? 4 : 0;
}
