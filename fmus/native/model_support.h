/* What the model files share, beside the table and the generated laws they are compiled with:
 * calling a generated function, refusing what a generated check finds violated, and storing the
 * outputs.  Included by a model file after its table (N_OUTPUTS, OUTPUT_VRS, MODEL_VARS). */
#ifndef MICRORAPTOR_MODEL_SUPPORT_H
#define MICRORAPTOR_MODEL_SUPPORT_H

#include <math.h>
#include <stdio.h>
#include <string.h>

/* Calls the generated function `f` (sizes F_SZ_*) on the arguments given, its results in the
 * array outs_ and its real work array work_ of the caller; a failure returns -1 from the caller. */
#define CALL(f, F, ...)                                                   \
    do {                                                                  \
        const double *arg_[F##_SZ_ARG + 1] = {__VA_ARGS__};               \
        double *res_[F##_SZ_RES + 1];                                     \
        casadi_int iw_[F##_SZ_IW + 1];                                    \
        memcpy(res_, outs_, sizeof outs_);                                \
        if (f(arg_, res_, iw_, work_, 0) != 0) return fail(ctx, #f);      \
    } while (0)

/* Runs the generated check function `f` (sizes F_SZ_*, n checks) on `data` and refuses with the
 * message of the first one violated (MESSAGES, ABOUT of the table): -1 from the caller. */
#define REFUSE_VIOLATED(f, F, data, n, MESSAGES, ABOUT)                                   \
    do {                                                                                  \
        double violated_[n], work_[F##_SZ_W + 1];                                         \
        double *outs_[1] = {violated_};                                                   \
        CALL(f, F, data);                                                                 \
        if (refuse_violated(ctx, violated_, n, MESSAGES, ABOUT) != 0) return -1;          \
    } while (0)

static inline int fail(ModelContext *ctx, const char *what) {
    snprintf(ctx->message, MESSAGE_SIZE, "the generated function %s failed", what);
    return -1;
}

/* The first of n checks found violated (nonzero), refused with its message (a printf format
 * showing the variable `about`, or none where about < 0); 0 where none is. */
static inline int refuse_violated(ModelContext *ctx, const double *violated, int n, const char *const *messages,
                                  const int *about) {
    for (int i = 0; i < n; i++)
        if (violated[i] != 0.0) {
            snprintf(ctx->message, MESSAGE_SIZE, messages[i], about[i] >= 0 ? ctx->v[about[i]] : 0.0);
            return -1;
        }
    return 0;
}

/* One caller at a time, across the instances (and threads) of the process, of a generated function
 * that keeps working memory in static slots of the library (CasADi's generated nlpsol, inside the
 * trim: its slot checkout is neither thread-safe nor more than one deep).  A spin on an atomic
 * flag, yielding: such calls are rare (initialisation) and short. */
#if defined(_WIN32)
#include <windows.h>
#define STATIC_MEMORY_LOCK(flag) while (InterlockedExchange(&(flag), 1)) Sleep(0)
#define STATIC_MEMORY_UNLOCK(flag) InterlockedExchange(&(flag), 0)
typedef volatile LONG static_memory_flag;
#else
#include <sched.h>
#define STATIC_MEMORY_LOCK(flag) while (__atomic_exchange_n(&(flag), 1, __ATOMIC_ACQUIRE)) sched_yield()
#define STATIC_MEMORY_UNLOCK(flag) __atomic_store_n(&(flag), 0, __ATOMIC_RELEASE)
typedef int static_memory_flag;
#endif

/* The outputs y (OUTPUT_VRS order) into the variables, refused where one is not finite. */
static inline int store_outputs(ModelContext *ctx, const double *y) {
    for (int i = 0; i < N_OUTPUTS; i++) {
        if (!isfinite(y[i])) {
            snprintf(ctx->message, MESSAGE_SIZE, "output '%s' = %g is not finite at t = %g s",
                     MODEL_VARS[OUTPUT_VRS[i]].name, y[i], ctx->time);
            return -1;
        }
        ctx->v[OUTPUT_VRS[i]] = y[i];
    }
    return 0;
}

#endif
