/* The native Plant: the 6-DOF plant over one communication step, and its state at t0.
 * plant_step_1, plant_outputs, trim, plant_attitude and vehicle_checks are CasADi's C of the
 * core's own expressions (microraptor.plant, .trim, .params, .frames); this file only joins
 * them as the Python Plant FMU does: the initial state from the parameters (trimmed, or the
 * given attitude with the effectors at their commands), inputs the host never set holding the
 * trim, and a step of ceil(h / h_max) equal substeps. */
#include <string.h>

#include "model_support.h"

#define N_PARAMS ((int)(sizeof PARAM_VRS / sizeof PARAM_VRS[0]))
#define Z_SIZE (NX + NA + NU + ND + 1 + N_PARAMS)

static static_memory_flag trim_in_use = 0;

static void pack_params(const double *v, double *p) {
    for (int i = 0; i < N_PARAMS; i++) p[i] = v[PARAM_VRS[i]];
}

static int publish(ModelContext *ctx) {
    double y[N_OUTPUTS], work_[PLANT_OUTPUTS_SZ_W + 1];
    double *outs_[1] = {y};
    CALL(plant_outputs, PLANT_OUTPUTS, ctx->state, ctx->state + NX);
    return store_outputs(ctx, y);
}

static int check_vehicle(ModelContext *ctx, const double *p) {
    REFUSE_VIOLATED(vehicle_checks, VEHICLE_CHECKS, p, N_CHECKS, CHECK_MESSAGES, CHECK_ABOUT);
    return 0;
}

/* The trim (x, a, commands, theta, residual, excess) at the velocity, position and fan choice;
 * its SQP starts keep their memory in static slots of the library: one caller at a time. */
static int trimmed(ModelContext *ctx, const double *vel, const double *pos, const double *fan, const double *p,
                   double *x, double *a, double *cmds, double *diag) {
    double work_[TRIM_SZ_W + 1];
    double *outs_[6] = {x, a, cmds, diag, diag + 1, diag + 2};
    CALL(trim, TRIM, vel, pos, fan, p);
    return 0;
}

int model_initialize(ModelContext *ctx) {
    double p[N_PARAMS], *x = ctx->state, *a = ctx->state + NX, *v = ctx->v;
    const double pos[3] = {v[VR_x0], v[VR_y0], v[VR_z0]}, vel[3] = {v[VR_vx0], v[VR_vy0], v[VR_vz0]};
    pack_params(v, p);
    if (check_vehicle(ctx, p) != 0) return -1;
    if (v[VR_trim_initial] != 0.0) {
        double cmds[NU], diag[3], fan = v[VR_trim_fan_on] != 0.0 ? 1.0 : 0.0;  /* diag: theta, residual, excess */
        int failed;
        STATIC_MEMORY_LOCK(trim_in_use);
        failed = trimmed(ctx, vel, pos, &fan, p, x, a, cmds, diag);
        STATIC_MEMORY_UNLOCK(trim_in_use);
        if (failed) return -1;
        if (!(diag[1] <= TRIM_RESIDUAL_LIMIT && diag[2] <= TRIM_EXCESS_LIMIT)) {
            snprintf(ctx->message, MESSAGE_SIZE,
                     "no trim found at v_ned = (%g, %g, %g) m/s within the limits of attitude and effectors "
                     "(residual %.3g, beyond them by %.3g)", vel[0], vel[1], vel[2], diag[1], diag[2]);
            return -1;
        }
        for (int i = 0; i < NU - 1; i++)  /* inputs the host never set hold the trim */
            if (!ctx->set[CMD_VRS[i]]) v[CMD_VRS[i]] = cmds[i];
        if (!ctx->set[VR_fan_on]) v[VR_fan_on] = fan;
    } else {
        const double euler[3] = {v[VR_phi0], v[VR_theta0], v[VR_psi0]};
        double work_[PLANT_ATTITUDE_SZ_W + 1];
        double *outs_[1] = {x + 6};
        CALL(plant_attitude, PLANT_ATTITUDE, euler);
        memcpy(x, pos, sizeof pos);
        memcpy(x + 3, vel, sizeof vel);
        for (int i = 0; i < NA; i++) a[i] = i < 6 ? v[CMD_VRS[i]] : 0.0;
    }
    x[10] = v[VR_p0];
    x[11] = v[VR_q0];
    x[12] = v[VR_r0];
    return publish(ctx);
}

int model_step(ModelContext *ctx, double t, double h) {
    double z[Z_SIZE], xay[NX + NA + N_OUTPUTS], work_[PLANT_STEP_1_SZ_W + 1];
    double *outs_[1] = {xay}, *v = ctx->v;
    int n = (int)ceil(h / v[VR_h_max] - 1e-9), k = 0;
    (void)t;
    if (n < 1) n = 1;
    memcpy(z, ctx->state, (NX + NA) * sizeof(double));
    for (int i = 0; i < NU - 1; i++) z[NX + NA + i] = v[CMD_VRS[i]];
    z[NX + NA + NU - 1] = v[VR_fan_on] != 0.0 ? 1.0 : 0.0;
    for (int i = 0; i < ND; i++) z[NX + NA + NU + i] = v[DIST_VRS[i]];
    z[NX + NA + NU + ND] = h / n;
    pack_params(v, z + NX + NA + NU + ND + 1);
    for (k = 0; k < n; k++) {
        CALL(plant_step_1, PLANT_STEP_1, z);
        memcpy(z, xay, (NX + NA) * sizeof(double));
    }
    memcpy(ctx->state, xay, (NX + NA) * sizeof(double));
    ctx->time = t + h;
    return store_outputs(ctx, xay + NX + NA);
}
