/* The native Scenario: the reference paths, the Eq. 22 disturbance and the fan schedule.
 * scenario_step and scenario_checks are CasADi's C of microraptor.scenario's own expressions
 * (scenario_outputs, hold_index, data_checks); the only law written here is where the held
 * factors come from: draws 3k, 3k+1, 3k+2 of SplitMix64 seeded with `seed` (the C form of
 * microraptor/splitmix64.py), k the hold index the expressions give. */
#include <math.h>
#include <stdio.h>

#include "model_support.h"
#include "splitmix64.h"

#define N_DATA ((int)(sizeof DATA_VRS / sizeof DATA_VRS[0]))

static void pack_data(const double *v, double *data) {
    for (int i = 0; i < N_DATA; i++) data[i] = v[DATA_VRS[i]];
}

/* y at time t (the outputs, in OUTPUT_VRS order) from the variables v. */
static void outputs_at(ModelContext *ctx, double t) {
    double data[N_DATA], choice[3], u[3] = {0.0, 0.0, 0.0}, y[N_OUTPUTS], k = 0.0;
    const double *arg[SCENARIO_STEP_SZ_ARG];
    double *res[SCENARIO_STEP_SZ_RES], w[SCENARIO_STEP_SZ_W + 1];
    casadi_int iw[SCENARIO_STEP_SZ_IW + 1];
    const double *v = ctx->v;
    uint64_t seed = (uint64_t)(int64_t)v[VR_seed];
    pack_data(v, data);
    choice[0] = v[VR_scenario];
    choice[1] = v[VR_disturbance_on];
    choice[2] = v[VR_fan_schedule];
    arg[0] = &t; arg[1] = u; arg[2] = choice; arg[3] = data;
    res[0] = y; res[1] = &k;
    scenario_step(arg, res, iw, w, 0);  /* first for k, the hold interval of t */
    for (int i = 0; i < 3; i++) u[i] = splitmix64_uniform(seed, 3 * (uint64_t)k + (uint64_t)i);
    scenario_step(arg, res, iw, w, 0);
    for (int i = 0; i < N_OUTPUTS; i++) ctx->v[OUTPUT_VRS[i]] = y[i];
}

int model_initialize(ModelContext *ctx) {
    double data[N_DATA];
    pack_data(ctx->v, data);
    REFUSE_VIOLATED(scenario_checks, SCENARIO_CHECKS, data, N_CHECKS, CHECK_MESSAGES, CHECK_ABOUT);
    if (!isfinite(ctx->time)) {
        snprintf(ctx->message, MESSAGE_SIZE, "scenario time t = %g is not finite", ctx->time);
        return -1;
    }
    outputs_at(ctx, ctx->time);
    return 0;
}

int model_step(ModelContext *ctx, double t, double h) {
    outputs_at(ctx, t + h);
    return 0;
}
