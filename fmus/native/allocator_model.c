/* The native Allocator: the two-stage allocation, one cycle a communication step.
 * allocation_stage1, allocation_stage2, allocation_checks and vehicle_checks are CasADi's C of the
 * core's own expressions (microraptor.allocation.cycle, .config, .params); this file only joins
 * them as the Python Allocator FMU does: the model state is the cycle's memory; the outputs at t0
 * answer the initial inputs (a cycle at ALLOCATOR_INIT_STEP, then the memory is cleared); a step
 * runs both stages on the inputs at t with the communication step as the control period.
 *
 * The generated solvers keep their working memory in static slots of this library, so the two
 * halves of a cycle run under one lock: instances in threads of one process take turns. */
#include <string.h>
#include <time.h>

#include "model_support.h"

#define N_TUNING ((int)(sizeof TUNING_VRS / sizeof TUNING_VRS[0]))
#define N_PARAMS ((int)(sizeof PARAM_VRS / sizeof PARAM_VRS[0]))
#define N_INPUTS1 ((int)(sizeof STAGE1_INPUT_VRS / sizeof STAGE1_INPUT_VRS[0]))

static static_memory_flag solvers_in_use = 0;

static void pack(const double *v, const int *vrs, int n, double *out) {
    for (int i = 0; i < n; i++) out[i] = v[vrs[i]];
}

static double seconds(void) { return (double)clock() / CLOCKS_PER_SEC; }

/* Both halves on the inputs with control period dt: the outputs y, and the memory after. */
static int halves(ModelContext *ctx, double dt, double *o1, double *o2, double *t1, double *t2) {
    double tuning[N_TUNING], p[N_PARAMS], in1[N_INPUTS1 + 1], moments[3], memory[N_MEMORY];
    const double *v = ctx->v;
    pack(v, TUNING_VRS, N_TUNING, tuning);
    pack(v, PARAM_VRS, N_PARAMS, p);
    pack(v, STAGE1_INPUT_VRS, N_INPUTS1, in1);
    in1[N_INPUTS1] = dt;
    pack(v, MOMENT_VRS, 3, moments);
    {
        double work_[ALLOCATION_STAGE1_SZ_W + 1], t0 = seconds();
        double *outs_[2] = {o1, memory};
        CALL(allocation_stage1, ALLOCATION_STAGE1, ctx->state, in1, tuning, p);
        *t1 = seconds() - t0;
    }
    {
        double work_[ALLOCATION_STAGE2_SZ_W + 1], t0 = seconds();
        double *outs_[2] = {o2, ctx->state};
        CALL(allocation_stage2, ALLOCATION_STAGE2, memory, moments, tuning, p);
        *t2 = seconds() - t0;
    }
    return 0;
}

static int run_cycle(ModelContext *ctx, double dt) {
    double o1[N_STAGE1_OUTPUTS], o2[N_STAGE2_OUTPUTS], t1, t2, y[N_OUTPUTS], force = 0.0, moment = 0.0;
    double mask = 0.0;
    int failed;
    STATIC_MEMORY_LOCK(solvers_in_use);
    failed = halves(ctx, dt, o1, o2, &t1, &t2);
    STATIC_MEMORY_UNLOCK(solvers_in_use);
    if (failed) return -1;
    for (int i = 0; i < 6; i++) {
        double miss = fabs(o2[O2_ACHIEVED + i] - o2[O2_DEMAND + i]);
        if (i < 3) force = fmax(force, miss); else moment = fmax(moment, miss);
    }
    for (int i = 0; i < 8; i++) if (o2[O2_SATURATED + i] > 0.5) mask += (double)(1 << i);
    /* the Allocator's outputs in the order of OUTPUT_VRS (microraptor.ports.allocator.allocator_outputs) */
    memcpy(y, o1 + O1_COMMAND, 6 * sizeof(double));
    memcpy(y + 6, o2 + O2_COMMANDS, 8 * sizeof(double));
    y[14] = o1[O1_SUCCESS]; y[15] = o1[O1_FALLBACK]; y[16] = o1[O1_ITERATIONS]; y[17] = t1;
    y[18] = o2[O2_SUCCESS]; y[19] = o2[O2_FALLBACK]; y[20] = o2[O2_ITERATIONS]; y[21] = t2;
    y[22] = o2[O2_FAN_ACTIVE]; y[23] = mask;
    memcpy(y + 24, o2 + O2_ACHIEVED, 6 * sizeof(double));
    y[30] = force; y[31] = moment;
    return store_outputs(ctx, y);
}

static int check_parameters(ModelContext *ctx) {
    double c[N_TUNING], p[N_PARAMS];
    pack(ctx->v, TUNING_VRS, N_TUNING, c);
    pack(ctx->v, PARAM_VRS, N_PARAMS, p);
    if (ctx->v[VR_solver_backend] == 1.0) {
        snprintf(ctx->message, MESSAGE_SIZE, "solver_backend = 1 (SLSQP) is the Python Allocator's: the native "
                 "Allocator runs the compiled CasADi cycle (solver_backend 0, or 2: the same solver)");
        return -1;
    }
    REFUSE_VIOLATED(allocation_checks, ALLOCATION_CHECKS, c, N_TUNING_CHECKS, TUNING_CHECK_MESSAGES,
                    TUNING_CHECK_ABOUT);
    REFUSE_VIOLATED(vehicle_checks, VEHICLE_CHECKS, p, N_CHECKS, CHECK_MESSAGES, CHECK_ABOUT);
    return 0;
}

int model_initialize(ModelContext *ctx) {
    if (check_parameters(ctx) != 0) return -1;
    memset(ctx->state, 0, N_MEMORY * sizeof(double));
    if (run_cycle(ctx, ALLOCATOR_INIT_STEP) != 0) return -1;  /* t0 answers the inputs */
    memset(ctx->state, 0, N_MEMORY * sizeof(double));  /* the first step starts from no memory */
    return 0;
}

int model_step(ModelContext *ctx, double t, double h) {
    ctx->time = t + h;  /* the outputs' time */
    return run_cycle(ctx, h);
}
