/* What a model file gives the shared FMI 2.0 co-simulation layer (fmi2_cs.c), and what it gets.
 *
 * The layer keeps every variable of the model description in one array of doubles indexed by
 * value reference (Integer and Boolean values as exact doubles), checks what the host sets, and
 * implements the FMI calls; a model file holds the laws only: how the outputs and the model's own
 * state follow from the parameters and inputs at initialisation and over one step.  The build
 * writes <model>_table.h (the variables, read from the Python FMU's model description) and the C
 * that CasADi generates from the core's expressions; the model file joins them. */
#ifndef MICRORAPTOR_MODEL_H
#define MICRORAPTOR_MODEL_H

#include <stddef.h>

enum { VT_REAL, VT_INTEGER, VT_BOOLEAN };
enum { VC_PARAMETER, VC_INPUT, VC_OUTPUT, VC_LOCAL };

typedef struct {
    const char *name;
    int type, causality;
    double start;
    double min, max;  /* the admitted range (parameters: min/max of the model description; inputs:
                         their unit's plausible magnitude); +-HUGE_VAL where none */
} VarInfo;

/* What the model's functions see of an instance. */
typedef struct {
    double *v;                 /* every variable by value reference */
    const unsigned char *set;  /* 1 where the host has set the variable */
    double *state;             /* the model's own state (MODEL_NSTATE doubles), saved with the FMU state */
    double time;               /* the current communication point (s) */
    char *message;             /* a refusal's reason, MESSAGE_SIZE bytes */
} ModelContext;

#define MESSAGE_SIZE 1024

/* Defined by the model file (with its table: MODEL_IDENTIFIER, MODEL_GUID, MODEL_NVARS,
 * MODEL_VARS, MODEL_NSTATE).  Each returns 0, or -1 with the reason in ctx->message. */
int model_initialize(ModelContext *ctx);
int model_step(ModelContext *ctx, double t, double h);

#endif
