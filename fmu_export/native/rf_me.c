/* robofish FMU core, Model Exchange and derivatives (see rf_fmu.h): the host integrates the
 * continuous states with the derivatives of the generated right-hand side (rf_deriv.c: rf_f); the
 * sampled blocks are time events whose updates run exactly as the co-simulation's sample hits do
 * (rf_model.c's own rf_advance_to at the event time, which takes the hits due and integrates
 * nothing).  The quaternion is not renormalised here: its kinematics keep |q| = 1 and the host's
 * integrator owns the states (the co-simulation renormalises after each RK4 step, as the simulator). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "rf_fmu.h"
#include "rf_deriv.h"

#define MODEL(s) (&RF_MODELS[(s)->model])

void rf_fmu_enter_event(rf_fmu_state *s) { s->mode = RF_EVENT_MODE; }
void rf_fmu_enter_ct(rf_fmu_state *s) { s->mode = RF_CT_MODE; }

int rf_fmu_set_time(rf_fmu_state *s, double t, char *msg) {
    if (!isfinite(t)) {
        snprintf(msg, RF_MSG, "setTime: %g s is not a finite number (the FMU is at t = %g s)", t, rf_fmu_time(s));
        return 1;
    }
    s->m.t = t - s->t_start;
    s->dirty = 1;
    return 0;
}

static int count_ok(size_t n, const char *fn, char *msg) {
    if (n == (size_t)RF_NCS) return 0;
    snprintf(msg, RF_MSG, "%s: %zu values, but the FMU has %d continuous states", fn, n, RF_NCS);
    return 1;
}

int rf_fmu_set_states(rf_fmu_state *s, const double *x, size_t n, char *msg) {
    if (count_ok(n, "setContinuousStates", msg)) return 1;
    for (int k = 0; k < RF_NCS; k++)
        if (!isfinite(x[k])) {
            snprintf(msg, RF_MSG, "setContinuousStates at t = %g s: state %d (%s) = %g is not a finite number",
                     rf_fmu_time(s), k, RF_STATE_NAME[k], x[k]);
            return 1;
        }
    for (int k = 0; k < RF_NCS; k++) s->m.x[RF_CS_INDEX[k]] = x[k];
    s->dirty = 1;
    return 0;
}

int rf_fmu_get_states(const rf_fmu_state *s, double *x, size_t n, char *msg) {
    if (count_ok(n, "getContinuousStates", msg)) return 1;
    for (int k = 0; k < RF_NCS; k++) x[k] = s->m.x[RF_CS_INDEX[k]];
    return 0;
}

int rf_fmu_get_derivatives(rf_fmu_state *s, double *dx, size_t n, char *msg) {
    double f[RF_DERIV_NF + 1];
    if (count_ok(n, "getDerivatives", msg)) return 1;
    rf_fmu_fresh(s);
    rf_f(s->m.t, s->m.x, s->m.y, s->m.par, f);
    for (int k = 0; k < RF_NCS; k++) {
        if (!isfinite(f[k])) {
            snprintf(msg, RF_MSG, "getDerivatives at t = %g s: der(%s) = %g is not finite (the state diverged)",
                     rf_fmu_time(s), RF_STATE_NAME[k], f[k]);
            return 1;
        }
        dx[k] = f[k];
    }
    return 0;
}

int rf_fmu_nominals(double *x, size_t n, char *msg) {
    if (count_ok(n, "getNominalsOfContinuousStates", msg)) return 1;
    for (int k = 0; k < RF_NCS; k++) x[k] = 1.0;  /* states in SI units of order one */
    return 0;
}

/* the next sample hit, as rf_model.c's rf_next_event computes it (model time) */
static double next_hit(const rf_fmu_state *s) {
    double next = INFINITY;
    for (int k = 0; k < RF_NSAMPLE_TABLE && k < RF_NSAMPLERS; k++) {
        const double tk = RF_SAMPLE_OFFSET[k] + (double)s->m.next_hit[k] * RF_SAMPLE_PERIOD[k];
        if (tk < next) next = tk;
    }
    return next;
}

int rf_fmu_update_discrete(rf_fmu_state *s, int *next_defined, double *next, char *msg) {
    rf_fmu_fresh(s);  /* the updates read the signals at the host's time and states */
    if (MODEL(s)->advance_to(&s->m, s->m.t)) {
        s->failed = 1;
        s->mode = RF_ERROR;
        snprintf(s->failure, RF_MSG, "member 0 diverged at t = %.4f s (at a sample hit)", rf_fmu_time(s));
        snprintf(msg, RF_MSG, "updateDiscreteStates: %s", s->failure);
        return 1;
    }
    const double tn = next_hit(s);
    *next_defined = isfinite(tn);
    *next = isfinite(tn) ? s->t_start + tn : 0.0;
    return 0;
}

int rf_fmu_completed_step(rf_fmu_state *s, char *msg) {
    for (int k = 0; k < RF_NCS; k++)
        if (!isfinite(s->m.x[RF_CS_INDEX[k]])) {
            s->failed = s->m.failed = 1;
            s->m.fail_time = s->m.t;
            s->mode = RF_ERROR;
            snprintf(s->failure, RF_MSG, "member 0 diverged at t = %.4f s (%s = %g)", rf_fmu_time(s),
                     RF_STATE_NAME[k], s->m.x[RF_CS_INDEX[k]]);
            snprintf(msg, RF_MSG, "completedIntegratorStep: %s", s->failure);
            return 1;
        }
    return 0;
}

/* ------------------------------------------------------------------------ derivatives */
static int lookup(const unsigned *vr, size_t n, const int *table, int limit, int *out, const char *fn,
                  const char *what, char *msg) {
    for (size_t i = 0; i < n; i++) {
        const int k = vr[i] < (unsigned)RF_NVARS ? table[vr[i]] : -1;
        if (k < 0 || k >= limit) {
            if (vr[i] < (unsigned)RF_NVARS)
                snprintf(msg, RF_MSG, "%s: %s (value reference %u) is not %s", fn, RF_VARS[vr[i]].name, vr[i], what);
            else
                snprintf(msg, RF_MSG, "%s: no variable has value reference %u", fn, vr[i]);
            return 1;
        }
        out[i] = k;
    }
    return 0;
}

int rf_fmu_derivative(rf_fmu_state *s, const unsigned *unknowns, size_t nu, const unsigned *knowns, size_t nk,
                      const double *seed, double *out, int adjoint, const char *fn, char *msg) {
    int rows[RF_DERIV_NF + 1], cols[RF_DERIV_NV + 1];
    double in[RF_DERIV_NV + RF_DERIV_NF + 1] = {0}, res[RF_DERIV_NV + RF_DERIV_NF + 1];
    if (nu > (size_t)RF_DERIV_NF || nk > (size_t)RF_DERIV_NV) {
        snprintf(msg, RF_MSG, "%s: %zu unknowns and %zu knowns, but the FMU has %d and %d", fn, nu, nk,
                 RF_DERIV_NF, RF_DERIV_NV);
        return 1;
    }
    if (lookup(unknowns, nu, RF_VAR_ROW, RF_DERIV_NF, rows, fn,
               "an unknown (a state derivative or an output)", msg) ||
        lookup(knowns, nk, RF_VAR_COLUMN, RF_DERIV_NV, cols, fn,
               "a known (a continuous state, an input or a parameter)", msg))
        return 1;
    for (size_t i = 0; i < (adjoint ? nu : nk); i++)
        if (!isfinite(seed[i])) {
            snprintf(msg, RF_MSG, "%s at t = %g s: seed %zu = %g is not a finite number", fn, rf_fmu_time(s), i, seed[i]);
            return 1;
        }
    rf_fmu_fresh(s);  /* the signals hold the inputs as set */
    if (adjoint) {
        for (size_t j = 0; j < nu; j++) in[rows[j]] += seed[j];
        rf_vjp(s->m.t, s->m.x, s->m.y, s->m.par, in, res);
        for (size_t i = 0; i < nk; i++) out[i] = res[cols[i]];
    } else {
        for (size_t i = 0; i < nk; i++) in[cols[i]] += seed[i];
        rf_jvp(s->m.t, s->m.x, s->m.y, s->m.par, in, res);
        for (size_t j = 0; j < nu; j++) out[j] = res[rows[j]];
    }
    return 0;
}
