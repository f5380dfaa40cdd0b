/* robofish FMU core (see rf_fmu.h): the checks and messages of the Python-backed FMU, in C. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "rf_fmu.h"
#include "rf_deriv.h"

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

void rf_fmu_fresh(rf_fmu_state *s) {
    if (s->dirty) { MODEL(s)->refresh(&s->m); s->dirty = 0; }
}
#define fresh rf_fmu_fresh

void rf_fmu_start(rf_fmu_state *s, int me) {
    memset(s, 0, sizeof *s);
    s->me = me;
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
    s->mode = RF_INSTANTIATED;
}

void rf_fmu_set_start_time(rf_fmu_state *s, double t_start) { s->t_start = t_start; }

/* ------------------------------------------------------------------------ the state machine */
static const char *const MODE_NAME[RF_NMODES] = {"instantiated", "initialization mode", "step mode", "terminated",
                                                 "error (a failed step or initialisation)", "event mode",
                                                 "continuous-time mode"};

/* ALLOWED[call]: bit m set if the call may be made in mode m (FMI 2.0 tables 3.2.3 and 4.2.4 / FMI 3.0
 * figures of the Model Exchange and co-simulation states, the latter without event mode).  Getters stay open everywhere (reading values is
 * harmless, and a master reads the final values after terminate); terminate is refused only twice. */
#define M(m) (1 << (m))
#define RUNNING (M(RF_STEP_MODE) | M(RF_EVENT_MODE) | M(RF_CT_MODE))
#define ANY (M(RF_INSTANTIATED) | M(RF_INIT_MODE) | RUNNING | M(RF_TERMINATED) | M(RF_ERROR))
static const int ALLOWED[] = {
    [RF_C_SETUP] = M(RF_INSTANTIATED),
    [RF_C_ENTER_INIT] = M(RF_INSTANTIATED),
    [RF_C_EXIT_INIT] = M(RF_INIT_MODE),
    [RF_C_ENTER_STEP] = M(RF_STEP_MODE),
    [RF_C_GET] = ANY,
    [RF_C_SET] = M(RF_INSTANTIATED) | M(RF_INIT_MODE) | RUNNING,
    [RF_C_DO_STEP] = M(RF_STEP_MODE),
    [RF_C_TERMINATE] = M(RF_INSTANTIATED) | M(RF_INIT_MODE) | RUNNING | M(RF_ERROR),
    [RF_C_GET_STATE] = ANY,
    [RF_C_SET_STATE] = ANY,
    [RF_C_ENTER_EVENT] = M(RF_CT_MODE),
    [RF_C_UPDATE_DISCRETE] = M(RF_EVENT_MODE),
    [RF_C_ENTER_CT] = M(RF_EVENT_MODE),
    [RF_C_COMPLETED_STEP] = M(RF_CT_MODE),
    [RF_C_SET_TIME] = M(RF_EVENT_MODE) | M(RF_CT_MODE),
    [RF_C_SET_STATES] = M(RF_CT_MODE),
    [RF_C_GET_DERIVATIVES] = M(RF_EVENT_MODE) | M(RF_CT_MODE) | M(RF_TERMINATED) | M(RF_ERROR),
    [RF_C_GET_STATES] = M(RF_EVENT_MODE) | M(RF_CT_MODE) | M(RF_TERMINATED) | M(RF_ERROR),
    [RF_C_DIRECTIONAL] = M(RF_INIT_MODE) | RUNNING | M(RF_TERMINATED),
};
static const char *const NEEDS[] = {
    [RF_C_SETUP] = "only before initialisation (in instantiated mode)",
    [RF_C_ENTER_INIT] = "only once after instantiate or reset",
    [RF_C_EXIT_INIT] = "not in initialization mode",
    [RF_C_ENTER_STEP] = "only in step mode (this FMU has no event mode)",
    [RF_C_SET] = "a value can only be set before terminate (reset the instance first)",
    [RF_C_DO_STEP] = "not in step mode",
    [RF_C_TERMINATE] = "already terminated",
    [RF_C_ENTER_EVENT] = "only in continuous-time mode",
    [RF_C_UPDATE_DISCRETE] = "only in event mode",
    [RF_C_ENTER_CT] = "only in event mode",
    [RF_C_COMPLETED_STEP] = "only in continuous-time mode",
    [RF_C_SET_TIME] = "only in event or continuous-time mode",
    [RF_C_SET_STATES] = "only in continuous-time mode",
    [RF_C_GET_DERIVATIVES] = "only after initialisation (event or continuous-time mode)",
    [RF_C_GET_STATES] = "only after initialisation (event or continuous-time mode)",
    [RF_C_DIRECTIONAL] = "only from initialization mode on, before a failure",
};

int rf_fmu_may(const rf_fmu_state *s, int call, const char *fn, char *msg) {
    if (s->mode >= 0 && s->mode < RF_NMODES && (ALLOWED[call] & M(s->mode))) return 0;
    if (s->mode == RF_ERROR && s->failed)
        snprintf(msg, RF_MSG, "%s at t = %g s refused: the simulation already failed (%s); reset or free the instance",
                 fn, rf_fmu_time(s), s->failure);
    else
        snprintf(msg, RF_MSG, "%s at t = %g s refused: %s (the instance is %s%s)", fn, rf_fmu_time(s),
                 NEEDS[call] ? NEEDS[call] : "not allowed now", s->mode == RF_INSTANTIATED || s->mode == RF_TERMINATED ? "" : "in ",
                 s->mode >= 0 && s->mode < RF_NMODES ? MODE_NAME[s->mode] : "in no valid state");
    return 1;
}

void rf_fmu_enter_init(rf_fmu_state *s) { s->mode = RF_INIT_MODE; }
void rf_fmu_terminate(rf_fmu_state *s) { s->mode = RF_TERMINATED; }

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

int rf_fmu_get(rf_fmu_state *s, unsigned vr, int integer, double *value, int *status, char *msg) {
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
    case RF_K_STATUS: *value = *status; *status = 0; break;
    case RF_K_STATE: *value = s->m.x[d->index]; break;
    case RF_K_DERIV: {
        double f[RF_DERIV_NF + 1];
        fresh(s);
        rf_f(s->m.t, s->m.x, s->m.y, s->m.par, f);
        *value = f[d->index];
        break;
    }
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
        if (s->mode == RF_CT_MODE) {  /* FMI 2.0 3.2.3, FMI 3.0 3.2: parameters change at events only */
            snprintf(msg, RF_MSG, "parameter %s = %g at t = %g s: a tunable parameter is set in event mode, "
                     "not in continuous-time mode (call enterEventMode first)", d->name, v, t);
            return 1;
        }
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
        if (v > d->max) {  /* beyond it the step tolerances (1e-9 dt) swallow whole communication steps */
            snprintf(msg, RF_MSG, "dt = %g s is above %g s (a communication step shorter than dt is one RK4 step of its own length)",
                     v, d->max);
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
                 d->kind == RF_K_OUTPUT ? "an output" : d->kind == RF_K_LOCAL ? "a local signal" :
                 d->kind == RF_K_STATUS ? "the FMU's status" :
                 d->kind == RF_K_STATE ? "a continuous state (the host sets the states with setContinuousStates)" :
                 d->kind == RF_K_DERIV ? "a state derivative" : "the time");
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
    s->mode = s->me ? RF_EVENT_MODE : RF_STEP_MODE;  /* Model Exchange: the initial event follows */
    /* the sample hits due at the start time, as Simulator.advance_to does first: the held outputs a
     * master reads after initialisation already reflect them (the framework's sampling convention);
     * a block's own FMU (RF_EVENTS_AT_END 0) takes them in the first doStep, on the inputs set for it */
    if (RF_EVENTS_AT_END && MODEL(s)->advance_to(&s->m, s->m.t)) {
        s->failed = 1;
        s->mode = RF_ERROR;
        snprintf(s->failure, RF_MSG, "member 0 diverged at t = %.4f s (at the first sample hits)", s->m.fail_time);
        snprintf(msg, RF_MSG, "initialisation: %s", s->failure);
        return 1;
    }
    return 0;
}

int rf_fmu_do_step(rf_fmu_state *s, double t, double h, char *msg) {
    double t_sim = t - s->t_start, dt = s->m.dt;
    if (!isfinite(t)) {
        snprintf(msg, RF_MSG, "doStep: currentCommunicationPoint %g s is not a finite number (the FMU is at t = %g s)",
                 t, rf_fmu_time(s));
        return 1;
    }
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
    if (h / dt >= RF_MAX_STEPS) {  /* the CLI's limit on a run (robofish.validate.MAX_STEPS) */
        snprintf(msg, RF_MSG, "doStep at t = %g s by %g s at dt = %g s is %.3g RK4 steps, the limit is %.0e "
                 "per doStep (shorten the communication step or raise dt)", t, h, dt, h / dt, RF_MAX_STEPS);
        return 1;
    }
    fresh(s);
    if (h < dt) s->m.dt = h;  /* a communication step shorter than dt is one RK4 step of its own length */
    char cause[RF_MSG];
    int failed = MODEL(s)->advance_to(&s->m, t_sim + h);
    if (failed) MODEL(s)->failure_cause(&s->m, cause, RF_MSG);
    s->m.dt = dt;
    if (failed) {
        s->failed = 1;
        s->mode = RF_ERROR;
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
    memset(&probe, 0, sizeof probe);
    if (bytes && size == sizeof probe) memcpy(&probe, bytes, sizeof probe);  /* its kind of instance is its own */
    probe.model = RF_PORTABLE;
    if (rf_fmu_restore(&probe, bytes, size, msg)) return 1;
    if (rf_fmu_save(&probe, state)) {
        snprintf(msg, RF_MSG, "deserialising an FMU state: out of memory");
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------ a state from outside */
#define BAD(...) do { snprintf(msg, RF_MSG, "setFMUstate: corrupt state: " __VA_ARGS__); return 1; } while (0)

static int terminated_text(const char *text) { return memchr(text, 0, RF_MSG) != NULL; }

int rf_fmu_check_state(const rf_fmu_state *s, char *msg) {
    const rf_model *m = &s->m;
    if (s->mode < 0 || s->mode >= RF_NMODES) BAD("mode %d is not one of 0..%d", s->mode, RF_NMODES - 1);
    if ((s->initialised != 0 && s->initialised != 1) || (s->failed != 0 && s->failed != 1) || (s->me != 0 && s->me != 1) ||
        (s->dirty != 0 && s->dirty != 1) || (m->failed != 0 && m->failed != 1))
        BAD("a flag is neither 0 nor 1");
    if (s->initialised != (s->mode >= RF_STEP_MODE)) BAD("initialised = %d in %s", s->initialised, MODE_NAME[s->mode]);
    if (s->failed != m->failed || (s->mode == RF_ERROR) > s->failed ||
        (s->failed && s->mode != RF_TERMINATED && s->mode != RF_ERROR))
        BAD("failure flags disagree with the mode (%s)", MODE_NAME[s->mode]);
    if (s->me ? s->mode == RF_STEP_MODE : s->mode == RF_EVENT_MODE || s->mode == RF_CT_MODE)
        BAD("%s is no mode of a %s instance", MODE_NAME[s->mode], s->me ? "Model Exchange" : "co-simulation");
    if (!terminated_text(s->refused) || !terminated_text(s->failure)) BAD("a message is not terminated");
    if (s->refused_vr < -1 || s->refused_vr >= RF_NVARS || (s->refused_vr >= 0 && RF_VARS[s->refused_vr].kind != RF_K_INPUT))
        BAD("refused value reference %d is not an input", s->refused_vr);
    if (!isfinite(s->t_start)) BAD("start time %g is not finite", s->t_start);
    if (!(isfinite(m->t) && m->t >= 0)) BAD("time %g s is not a finite number >= 0", m->t);
    if (!s->initialised && m->t != 0) BAD("time %g s before initialisation", m->t);
    if (m->failed && !isfinite(m->fail_time)) BAD("failure time %g is not finite", m->fail_time);
    for (int k = 0; k < 12; k++)
        if (!isfinite(s->pose[k])) BAD("initial pose element %d = %g is not finite", k, s->pose[k]);
    char why[RF_MSG];
    for (int vr = 0; vr < RF_NVARS; vr++) {  /* every value a setter would have refused */
        const rf_var *d = &RF_VARS[vr];
        if (d->kind == RF_K_PARAM && out_of_bounds(s, d, m->par[d->index], why)) BAD("%s", why);
        if (d->kind == RF_K_INPUT && !(isfinite(m->u[d->index]) && m->u[d->index] >= d->min && m->u[d->index] <= d->max))
            BAD("input %s = %g is outside [%g, %g]", d->name, m->u[d->index], d->min, d->max);
        if (d->kind == RF_K_DT && !(isfinite(m->dt) && m->dt >= d->min && m->dt <= d->max))
            BAD("dt = %g s is outside [%g, %g] s", m->dt, d->min, d->max);
    }
    if (!m->failed) {  /* a failed run keeps the non-finite values that stopped it */
        for (int i = 0; i < RF_NX; i++)
            if (!isfinite(m->x[i])) BAD("state x[%d] = %g is not finite", i, m->x[i]);
        for (int i = 0; i < RF_NY; i++)
            if (!isfinite(m->y[i])) BAD("signal y[%d] = %g is not finite", i, m->y[i]);
    }
    for (int k = 0; k < RF_NSAMPLERS; k++) {  /* the sample counters: due times around the state's time */
        int64_t n = m->next_hit[k];
        if (n < 0) BAD("sample index %lld of sampled block %d is negative", (long long)n, k);
        if (k >= RF_NSAMPLE_TABLE || !(RF_SAMPLE_PERIOD[k] > 0)) continue;
        double due = RF_SAMPLE_OFFSET[k] + (double)n * RF_SAMPLE_PERIOD[k];
        if (due < m->t - RF_SAMPLE_PERIOD[k] || due > m->t + 2 * RF_SAMPLE_PERIOD[k] + RF_SAMPLE_OFFSET[k])
            BAD("sample index %lld of sampled block %d is due at t = %g s, far from the state's t = %g s",
                (long long)n, k, due, m->t);
    }
    return 0;
}

int rf_fmu_restore(rf_fmu_state *s, const void *data, size_t size, char *msg) {
    rf_fmu_state tmp;
    if (!data) {
        snprintf(msg, RF_MSG, "setFMUstate: no state given");
        return 1;
    }
    if (size != sizeof tmp) {
        snprintf(msg, RF_MSG, "setFMUstate: %zu bytes is not a state of this FMU (%zu)", size, sizeof tmp);
        return 1;
    }
    memcpy(&tmp, data, sizeof tmp);
    if (tmp.magic != RF_STATE_MAGIC || tmp.size != sizeof tmp || tmp.token != token_hash()) {
        snprintf(msg, RF_MSG, "setFMUstate: not a state of this FMU");
        return 1;
    }
    if (rf_fmu_check_state(&tmp, msg)) return 1;  /* the instance is left as it was */
    if (tmp.me != s->me) {
        snprintf(msg, RF_MSG, "setFMUstate: a state of a %s instance cannot be set into a %s instance",
                 tmp.me ? "Model Exchange" : "co-simulation", s->me ? "Model Exchange" : "co-simulation");
        return 1;
    }
    tmp.model = s->model;  /* a state runs on either build: the instance keeps its own */
    *s = tmp;
    return 0;
}
