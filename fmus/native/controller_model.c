/* The native Controller: the four NDI loops, one cycle a communication step.
 * controller_cycle, controller_checks and vehicle_checks are CasADi's C of the core's own
 * expressions (microraptor.ndi, .ndi_config, .params); this file only joins them as the Python
 * Controller FMU does: the model state is the cycle's memory and the control period; the outputs
 * at t0 answer the initial inputs (a cycle at the default period, then the memory is cleared); a
 * step runs one cycle on the inputs at t with the communication step as the period, kept where it
 * is within CONTROLLER_DT_REL of the period in use. */
#include <string.h>

#include "model_support.h"

#define N_TUNING ((int)(sizeof TUNING_VRS / sizeof TUNING_VRS[0]))
#define N_PARAMS ((int)(sizeof PARAM_VRS / sizeof PARAM_VRS[0]))
#define N_INPUTS ((int)(sizeof INPUT_VRS / sizeof INPUT_VRS[0]))
#define Z_SIZE (N_MEMORY + N_INPUTS + 1 + N_TUNING + N_PARAMS)
#define DT (ctx->state[N_MEMORY])

/* The tuning in to_flat order: the FMU's parameters, and the defaults of those it has not. */
static void pack_tuning(const double *v, double *c) {
    for (int i = 0; i < N_TUNING; i++) c[i] = TUNING_VRS[i] >= 0 ? v[TUNING_VRS[i]] : TUNING_DEFAULTS[i];
}

static void pack_params(const double *v, double *p) {
    for (int i = 0; i < N_PARAMS; i++) p[i] = v[PARAM_VRS[i]];
}

/* One cycle of period DT on the inputs: the outputs, and the memory after. */
static int run_cycle(ModelContext *ctx) {
    double z[Z_SIZE], y[N_OUTPUTS + N_MEMORY], work_[CONTROLLER_CYCLE_SZ_W + 1];
    double *outs_[1] = {y}, *v = ctx->v;
    memcpy(z, ctx->state, N_MEMORY * sizeof(double));
    for (int i = 0; i < N_INPUTS; i++) z[N_MEMORY + i] = v[INPUT_VRS[i]];
    z[N_MEMORY + N_INPUTS] = DT;
    pack_tuning(v, z + N_MEMORY + N_INPUTS + 1);
    pack_params(v, z + N_MEMORY + N_INPUTS + 1 + N_TUNING);
    CALL(controller_cycle, CONTROLLER_CYCLE, z);
    memcpy(ctx->state, y + N_OUTPUTS, N_MEMORY * sizeof(double));
    return store_outputs(ctx, y);
}

static int check_parameters(ModelContext *ctx) {
    double c[N_TUNING], p[N_PARAMS];
    pack_tuning(ctx->v, c);
    pack_params(ctx->v, p);
    REFUSE_VIOLATED(controller_checks, CONTROLLER_CHECKS, c, N_TUNING_CHECKS, TUNING_CHECK_MESSAGES,
                    TUNING_CHECK_ABOUT);
    REFUSE_VIOLATED(vehicle_checks, VEHICLE_CHECKS, p, N_CHECKS, CHECK_MESSAGES, CHECK_ABOUT);
    return 0;
}

int model_initialize(ModelContext *ctx) {
    if (check_parameters(ctx) != 0) return -1;
    memset(ctx->state, 0, N_MEMORY * sizeof(double));
    DT = DEFAULT_DT;
    if (run_cycle(ctx) != 0) return -1;
    memset(ctx->state, 0, N_MEMORY * sizeof(double));  /* the first step starts from no memory */
    return 0;
}

int model_step(ModelContext *ctx, double t, double h) {
    if (!(fabs(DT - h) <= CONTROLLER_DT_REL * fmax(fabs(DT), fabs(h)))) DT = h;
    ctx->time = t + h;  /* the outputs' time */
    return run_cycle(ctx);
}
