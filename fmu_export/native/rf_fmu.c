/* robofish FMU core (see rf_fmu.h): the checks and messages of the Python-backed FMU, in C. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "rf_fmu.h"

#define RF_STATE_MAGIC 0x726f626f66697368ULL  /* "robofish" */
#define DEG (3.14159265358979323846 / 180.0)

static uint64_t token_hash(void) {  /* FNV-1a of the token: a state of another FMU is refused */
    uint64_t h = 1469598103934665603ULL;
    for (const char *c = RF_TOKEN; *c; c++) h = (h ^ (unsigned char)*c) * 1099511628211ULL;
    return h;
}

double rf_fmu_time(const rf_fmu_state *s) { return s->t_start + s->m.t; }

const char *rf_fmu_model_name(const rf_fmu_state *s) { return RF_MODELS[s->model].name; }

#define MODEL(s) (&RF_MODELS[(s)->model])

static void fresh(rf_fmu_state *s) {
    if (s->dirty) { MODEL(s)->refresh(&s->m); s->dirty = 0; }
}

void rf_fmu_start(rf_fmu_state *s) {
    memset(s, 0, sizeof *s);
    s->magic = RF_STATE_MAGIC;
    s->size = sizeof *s;
    s->token = token_hash();
    s->model = rf_model_pick();
    MODEL(s)->init(&s->m);
    for (int k = 0; k < 12; k++) s->pose[k] = RF_POSE_START[k];
    for (int i = 0; i < RF_NU; i++)  /* the FMU's start values: the default experiment's commands */
        s->m.u[i] = RF_INPUT_START[i];
    MODEL(s)->refresh(&s->m);
    s->refused_vr = -1;
}

void rf_fmu_set_start_time(rf_fmu_state *s, double t_start) { s->t_start = t_start; }

/* The variable of value reference vr, if it exists and has the type the call is for. */
static const rf_var *lookup(unsigned vr, int integer, char *msg) {
    if (vr >= (unsigned)RF_NVARS) {
        snprintf(msg, RF_MSG, "no variable has value reference %u", vr);
        return NULL;
    }
    const rf_var *d = &RF_VARS[vr];
    if (d->integer != integer) {
        snprintf(msg, RF_MSG, "%s is %s variable", d->name, d->integer ? "an Integer" : "a Real");
        return NULL;
    }
    return d;
}

int rf_fmu_get(rf_fmu_state *s, unsigned vr, int integer, double *value, char *msg) {
    const rf_var *d = lookup(vr, integer, msg);
    if (!d) return 1;
    switch (d->kind) {
    case RF_K_INPUT: *value = s->m.u[d->index]; break;
    case RF_K_OUTPUT: fresh(s); *value = s->m.y[d->index] * d->scale; break;
    case RF_K_LOCAL: fresh(s); *value = s->m.y[d->index]; break;
    case RF_K_PARAM: *value = s->m.par[d->index]; break;
    case RF_K_POSE: *value = s->pose[d->index]; break;
    case RF_K_DT: *value = s->m.dt; break;
    case RF_K_SEED: *value = (double)s->m.seed; break;
    default: *value = rf_fmu_time(s); break;
    }
    return 0;
}

static int fixed_refused(const rf_fmu_state *s, const rf_var *d, char *msg) {
    if (!s->initialised) return 0;
    snprintf(msg, RF_MSG, "%s is a fixed parameter: set it before initialisation (t = %g s)", d->name, rf_fmu_time(s));
    return 1;
}

static int out_of_bounds(const rf_fmu_state *s, const rf_var *d, double v, char *msg) {
    const char *u = strcmp(d->unit, "") && strcmp(d->unit, "1") ? d->unit : "";
    if (!isfinite(v)) {
        snprintf(msg, RF_MSG, "parameter %s = %g at t = %g s: %s: value must be finite, got %g", d->name, v,
                 rf_fmu_time(s), d->name, v);
        return 1;
    }
    if (v < d->min) {
        snprintf(msg, RF_MSG, "parameter %s = %g at t = %g s: %s = %g is below its lower bound %g%s%s", d->name, v,
                 rf_fmu_time(s), d->name, v, d->min, *u ? " " : "", u);
        return 1;
    }
    if (v > d->max) {
        snprintf(msg, RF_MSG, "parameter %s = %g at t = %g s: %s = %g is above its upper bound %g%s%s", d->name, v,
                 rf_fmu_time(s), d->name, v, d->max, *u ? " " : "", u);
        return 1;
    }
    if (d->nchoices) {
        for (int k = 0; k < d->nchoices; k++)
            if (v == d->choices[k]) return 0;
        int n = snprintf(msg, RF_MSG, "parameter %s = %g at t = %g s: %s = %g is not one of", d->name, v,
                         rf_fmu_time(s), d->name, v);
        for (int k = 0; k < d->nchoices && n < RF_MSG; k++)
            n += snprintf(msg + n, RF_MSG - n, "%s %g", k ? "," : "", d->choices[k]);
        return 1;
    }
    return 0;
}

int rf_fmu_set(rf_fmu_state *s, unsigned vr, int integer, double v, char *msg) {
    const rf_var *d = lookup(vr, integer, msg);
    if (!d) return 1;
    double t = rf_fmu_time(s);
    switch (d->kind) {
    case RF_K_INPUT:
        if (!isfinite(v))
            snprintf(msg, RF_MSG, "input %s = %g at t = %g s is not a finite number", d->name, v, t);
        else if (v < d->min || v > d->max)
            snprintf(msg, RF_MSG, "input %s = %g %s at t = %g s is outside [%g, %g] %s", d->name, v, d->unit, t,
                     d->min, d->max, d->unit);
        else {
            s->m.u[d->index] = v;
            s->dirty = 1;
            if (s->refused_vr == (int)vr) s->refused_vr = -1;
            return 0;
        }
        s->refused_vr = (int)vr;  /* the host meant the next step to run on this value */
        snprintf(s->refused, RF_MSG, "%s", msg);
        return 1;
    case RF_K_PARAM:
        if ((d->fixed && fixed_refused(s, d, msg)) || out_of_bounds(s, d, v, msg)) return 1;
        s->m.par[d->index] = v;
        s->dirty = 1;
        return 0;
    case RF_K_POSE:
        if (fixed_refused(s, d, msg)) return 1;
        if (!isfinite(v)) {
            snprintf(msg, RF_MSG, "%s = %g is not a finite number", d->name, v);
            return 1;
        }
        s->pose[d->index] = v;
        return 0;
    case RF_K_DT:
        if (fixed_refused(s, d, msg)) return 1;
        if (!(v >= d->min && isfinite(v))) {  /* a smaller step would make every doStep practically endless */
            snprintf(msg, RF_MSG, "dt = %g s is below %g s", v, d->min);
            return 1;
        }
        s->m.dt = v;
        return 0;
    case RF_K_SEED:
        if (fixed_refused(s, d, msg)) return 1;
        if (!(v >= 0)) {
            snprintf(msg, RF_MSG, "seed = %g must be >= 0", v);
            return 1;
        }
        s->m.seed = (uint64_t)v;
        return 0;
    default:
        snprintf(msg, RF_MSG, "%s is %s: it cannot be set", d->name,
                 d->kind == RF_K_OUTPUT ? "an output" : d->kind == RF_K_LOCAL ? "a local signal" : "the time");
        return 1;
    }
}

/* The initial pose keys that differ from their start go onto the rigid body's state, as
 * robofish.pose.apply_pose does (Z-Y-X Euler angles in deg, rates in deg/s). */
static void apply_pose(rf_fmu_state *s) {
    const int *o = RF_POSE_OFFSET;
    int changed[12], any_angle = 0;
    if (o[0] < 0) return;
    for (int k = 0; k < 12; k++) changed[k] = s->pose[k] != RF_POSE_START[k];
    double *x = s->m.x;
    for (int i = 0; i < 3; i++) {
        if (changed[i]) x[o[0] + i] = s->pose[i];
        if (changed[6 + i]) x[o[2] + i] = s->pose[6 + i];
        if (changed[9 + i]) x[o[3] + i] = s->pose[9 + i] * DEG;
        any_angle |= changed[3 + i];
    }
    if (any_angle) {
        double r = (changed[3] ? s->pose[3] : 0.0) * DEG / 2, p = (changed[4] ? s->pose[4] : 0.0) * DEG / 2,
               y = (changed[5] ? s->pose[5] : 0.0) * DEG / 2;
        double cr = cos(r), sr = sin(r), cp = cos(p), sp = sin(p), cy = cos(y), sy = sin(y);
        double q[4] = {cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                       cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy};
        double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (int i = 0; i < 4; i++) x[o[1] + i] = q[i] / n;
    }
}

int rf_fmu_exit_init(rf_fmu_state *s, char *msg) {
    apply_pose(s);
    MODEL(s)->refresh(&s->m);
    s->dirty = 0;
    s->initialised = 1;
    /* the sample hits due at the start time, as Simulator.advance_to does first: the held outputs a
     * master reads after initialisation already reflect them (the framework's sampling convention);
     * a block's own FMU (RF_EVENTS_AT_END 0) takes them in the first doStep, on the inputs set for it */
    if (RF_EVENTS_AT_END && MODEL(s)->advance_to(&s->m, s->m.t)) {
        s->failed = 1;
        snprintf(s->failure, RF_MSG, "member 0 diverged at t = %.4f s (at the first sample hits)", s->m.fail_time);
        snprintf(msg, RF_MSG, "initialisation: %s", s->failure);
        return 1;
    }
    return 0;
}

int rf_fmu_do_step(rf_fmu_state *s, double t, double h, char *msg) {
    double t_sim = t - s->t_start;
    if (s->refused_vr >= 0) {
        snprintf(msg, RF_MSG, "doStep at t = %g s refused: %s has a refused value (%s)", t,
                 RF_VARS[s->refused_vr].name, s->refused);
        return 1;
    }
    if (s->failed) {
        snprintf(msg, RF_MSG, "doStep at t = %g s refused: the simulation already failed (%s)", t, s->failure);
        return 1;
    }
    if (!s->initialised) {
        snprintf(msg, RF_MSG, "doStep at t = %g s before initialisation", t);
        return 1;
    }
    if (!(h > 0 && isfinite(h))) {
        snprintf(msg, RF_MSG, "doStep at t = %g s: step size %g must be positive", t, h);
        return 1;
    }
    if (fabs(t_sim - s->m.t) > 1e-9 * fmax(1.0, fabs(t_sim))) {
        snprintf(msg, RF_MSG, "doStep at t = %g s, but the FMU is at t = %g s", t, rf_fmu_time(s));
        return 1;
    }
    fresh(s);
    if (MODEL(s)->advance_to(&s->m, t_sim + h)) {
        char cause[RF_MSG];
        s->failed = 1;
        MODEL(s)->failure_cause(&s->m, cause, RF_MSG);
        snprintf(s->failure, RF_MSG, "member 0 diverged at t = %.4f s (first non-finite value in %s)",
                 s->m.fail_time, cause);
        snprintf(msg, RF_MSG, "doStep from t = %g s by %g s: %s", t, h, s->failure);
        return 1;
    }
    return 0;
}

int rf_fmu_save(const rf_fmu_state *s, void **state) {
    if (!*state && !(*state = malloc(sizeof *s))) return 1;
    memcpy(*state, s, sizeof *s);
    return 0;
}

int rf_fmu_deserialize(const void *bytes, size_t size, void **state, char *msg) {
    rf_fmu_state probe;
    probe.model = RF_PORTABLE;
    if (rf_fmu_restore(&probe, bytes, size, msg)) return 1;
    if (rf_fmu_save(&probe, state)) {
        snprintf(msg, RF_MSG, "deserialising an FMU state: out of memory");
        return 1;
    }
    return 0;
}

int rf_fmu_restore(rf_fmu_state *s, const void *data, size_t size, char *msg) {
    rf_fmu_state tmp;
    if (size != sizeof tmp) {
        snprintf(msg, RF_MSG, "setFMUstate: %zu bytes is not a state of this FMU (%zu)", size, sizeof tmp);
        return 1;
    }
    memcpy(&tmp, data, sizeof tmp);
    if (tmp.magic != RF_STATE_MAGIC || tmp.size != sizeof tmp || tmp.token != token_hash()) {
        snprintf(msg, RF_MSG, "setFMUstate: not a state of this FMU");
        return 1;
    }
    tmp.model = s->model;  /* a state runs on either build: the instance keeps its own */
    *s = tmp;
    return 0;
}
