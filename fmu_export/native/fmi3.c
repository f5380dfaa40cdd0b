/* FMI 3.0 face of the robofish FMU core (rf_fmu.c, rf_me.c): co-simulation and Model Exchange, as the
 * FMU declares them (RF_INTERFACES).  Generic: no model in here. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"
#include "rf_fmu.h"

#define LIVE 0x6669736833ULL  /* marks a live instance: a freed or foreign pointer is refused, not used */

typedef struct {
    uint64_t live;
    rf_fmu_state s;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    char name[128];
    int logging;
    int status;  /* fmu_status */
} Instance;

static fmi3Status refuse(Instance *in, const char *msg) {
    char text[RF_MSG + 140];
    snprintf(text, sizeof text, "%s: %s", in->name, msg);
    in->status = 3;
    if (in->logger) in->logger(in->env, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

/* Every entry point starts with this: a NULL (or freed) instance gets fmi3Error, not a crash. */
#define INSTANCE(c) Instance *in = (Instance *)(c); if (!in || in->live != LIVE) return fmi3Error
/* ... and the calls whose order the standard prescribes check the instance's mode. */
#define MAY(call, fn) do { char why_[RF_MSG]; if (rf_fmu_may(&in->s, call, fn, why_)) return refuse(in, why_); } while (0)
/* Model Exchange calls on a co-simulation instance are refused by name */
#define ME_ONLY(fn) do { if (!in->s.me) return refuse(in, fn ": this is a co-simulation instance (no Model Exchange calls)"); } while (0)
#define NEED(cond, fn, what) do { if (!(cond)) return refuse(in, fn ": " what " is NULL"); } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)n; (void)cats;
    INSTANCE(c);
    in->logging = on;
    return fmi3OK;
}

static Instance *instantiate(fmi3String name, fmi3String token, fmi3Boolean logging, fmi3InstanceEnvironment env,
                             fmi3LogMessageCallback logger, int me) {
    if (!(RF_INTERFACES & (me ? RF_ME : RF_CS))) {
        if (logger) logger(env, fmi3Error, "logStatusError", me ? "this FMU supports co-simulation only"
                                                                : "this FMU supports Model Exchange only");
        return NULL;
    }
    if (!token || strcmp(token, RF_TOKEN)) {
        if (logger) logger(env, fmi3Error, "logStatusError", "the instantiation token does not match this FMU's modelDescription.xml");
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->live = LIVE;
    in->env = env;
    in->logger = logger;
    in->logging = logging;
    snprintf(in->name, sizeof in->name, "%s", name ? name : "robofish");
    rf_fmu_start(&in->s, me);
    if (in->logger && in->logging) in->logger(env, fmi3OK, "logModel", rf_fmu_model_name(&in->s));
    return in;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean event_mode, fmi3Boolean early_return,
                                         const fmi3ValueReference required[], size_t n_required,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                         fmi3IntermediateUpdateCallback update) {
    (void)resources; (void)visible; (void)event_mode; (void)early_return; (void)required; (void)n_required;
    (void)update;
    return instantiate(name, token, logging, env, logger, 0);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger) {
    (void)resources; (void)visible;
    return instantiate(name, token, logging, env, logger, 1);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                               fmi3LogMessageCallback logger, fmi3ClockUpdateCallback clock,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)name; (void)token; (void)resources; (void)visible; (void)logging; (void)clock; (void)lock; (void)unlock;
    if (logger) logger(env, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = c;
    if (!in || in->live != LIVE) return;
    in->live = 0;
    free(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tol_defined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stop_defined, fmi3Float64 stop) {
    (void)tol_defined; (void)tol;
    INSTANCE(c);
    MAY(RF_C_ENTER_INIT, "fmi3EnterInitializationMode");
    if (!isfinite(start) || (stop_defined && !(stop >= start)))
        return refuse(in, "fmi3EnterInitializationMode: the start time must be finite and the stop time (if defined) >= start");
    rf_fmu_set_start_time(&in->s, start);
    rf_fmu_enter_init(&in->s);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    INSTANCE(c);
    MAY(RF_C_EXIT_INIT, "fmi3ExitInitializationMode");
    char msg[RF_MSG];
    return rf_fmu_exit_init(&in->s, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    INSTANCE(c);
    MAY(RF_C_ENTER_STEP, "fmi3EnterStepMode");
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    INSTANCE(c);
    MAY(RF_C_TERMINATE, "fmi3Terminate");
    rf_fmu_terminate(&in->s);
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    INSTANCE(c);
    rf_fmu_start(&in->s, in->s.me);
    return fmi3OK;
}

/* ------------------------------------------------------------------------------ values */
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    INSTANCE(c);
    MAY(RF_C_GET, "fmi3GetFloat64");
    NEED(!n || (vr && v), "fmi3GetFloat64", "the value reference or value array");
    char msg[RF_MSG];
    if (nv < n) return refuse(in, "getFloat64: fewer values than value references");
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_get(&in->s, vr[i], 0, &v[i], &in->status, msg)) return refuse(in, msg);
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    INSTANCE(c);
    MAY(RF_C_SET, "fmi3SetFloat64");
    NEED(!n || (vr && v), "fmi3SetFloat64", "the value reference or value array");
    char msg[RF_MSG];
    if (nv < n) return refuse(in, "setFloat64: fewer values than value references");
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_set(&in->s, vr[i], 0, v[i], msg)) return refuse(in, msg);
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[], size_t nv) {
    INSTANCE(c);
    MAY(RF_C_GET, "fmi3GetInt32");
    NEED(!n || (vr && v), "fmi3GetInt32", "the value reference or value array");
    char msg[RF_MSG];
    double x;
    if (nv < n) return refuse(in, "getInt32: fewer values than value references");
    for (size_t i = 0; i < n; i++) {
        if (rf_fmu_get(&in->s, vr[i], 1, &x, &in->status, msg)) return refuse(in, msg);
        v[i] = (fmi3Int32)x;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 v[], size_t nv) {
    INSTANCE(c);
    MAY(RF_C_SET, "fmi3SetInt32");
    NEED(!n || (vr && v), "fmi3SetInt32", "the value reference or value array");
    char msg[RF_MSG];
    if (nv < n) return refuse(in, "setInt32: fewer values than value references");
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_set(&in->s, vr[i], 1, (double)v[i], msg)) return refuse(in, msg);
    return fmi3OK;
}

/* Types this FMU has no variables of: only an empty call succeeds. */
#define NO_VARIABLES(fn, T, cv)                                                                              \
    fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t n, cv T v[], size_t nv) {            \
        (void)vr; (void)v; (void)nv;                                                                         \
        INSTANCE(c);                                                                                         \
        return n ? refuse(in, #fn ": this FMU has no variables of this type") : fmi3OK;                       \
    }
NO_VARIABLES(fmi3GetFloat32, fmi3Float32, )
NO_VARIABLES(fmi3GetInt8, fmi3Int8, )
NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, )
NO_VARIABLES(fmi3GetInt16, fmi3Int16, )
NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, )
NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, )
NO_VARIABLES(fmi3GetInt64, fmi3Int64, )
NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, )
NO_VARIABLES(fmi3GetBoolean, fmi3Boolean, )
NO_VARIABLES(fmi3GetString, fmi3String, )
NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
NO_VARIABLES(fmi3SetBoolean, fmi3Boolean, const)
NO_VARIABLES(fmi3SetString, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[], fmi3Binary v[],
                         size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    INSTANCE(c);
    return n ? refuse(in, "getBinary: this FMU has no Binary variables") : fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    INSTANCE(c);
    return n ? refuse(in, "setBinary: this FMU has no Binary variables") : fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock v[]) {
    (void)vr; (void)v;
    INSTANCE(c);
    return n ? refuse(in, "getClock: this FMU has no clocks") : fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[]) {
    (void)vr; (void)v;
    INSTANCE(c);
    return n ? refuse(in, "setClock: this FMU has no clocks") : fmi3OK;
}

/* ------------------------------------------------------------------------------- state */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    INSTANCE(c);
    MAY(RF_C_GET_STATE, "fmi3GetFMUState");
    NEED(state, "fmi3GetFMUState", "the state pointer");
    return rf_fmu_save(&in->s, state) ? refuse(in, "getFMUState: out of memory") : fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    INSTANCE(c);
    MAY(RF_C_SET_STATE, "fmi3SetFMUState");
    char msg[RF_MSG];
    if (!state) return refuse(in, "setFMUState: no state given");
    return rf_fmu_restore(&in->s, state, sizeof(rf_fmu_state), msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    INSTANCE(c);
    if (!state) return fmi3OK;
    free(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    (void)state;
    INSTANCE(c);
    NEED(size, "fmi3SerializedFMUStateSize", "the size pointer");
    *size = sizeof(rf_fmu_state);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    INSTANCE(c);
    if (!state || !bytes) return refuse(in, "serializeFMUState: no state or no buffer given");
    if (size < sizeof(rf_fmu_state)) return refuse(in, "serializeFMUState: the buffer is too small");
    memcpy(bytes, state, sizeof(rf_fmu_state));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    INSTANCE(c);
    NEED(bytes && state, "fmi3DeserializeFMUState", "the byte array or the state pointer");
    char msg[RF_MSG];
    return rf_fmu_deserialize(bytes, size, state, msg) ? refuse(in, msg) : fmi3OK;
}

/* ------------------------------------------------------------------------ co-simulation */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set_prior, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    INSTANCE(c);
    char msg[RF_MSG];
    (void)no_set_prior;
    if (rf_fmu_may(&in->s, RF_C_DO_STEP, "fmi3DoStep", msg)) {
        if (event) *event = fmi3False;
        if (terminate) *terminate = fmi3False;
        if (early) *early = fmi3False;
        if (last) *last = rf_fmu_time(&in->s);
        return refuse(in, msg);
    }
    int bad = rf_fmu_do_step(&in->s, t, h, msg);
    if (event) *event = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (early) *early = fmi3False;
    if (last) *last = rf_fmu_time(&in->s);
    return bad ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 orders[],
                                    fmi3Float64 v[], size_t nv) {
    (void)vr; (void)orders; (void)v; (void)nv;
    INSTANCE(c);
    return n ? refuse(in, "getOutputDerivatives is not provided (maxOutputDerivativeOrder=0)") : fmi3OK;
}

/* Calls of other interface types and optional capabilities this FMU does not declare. */
#define NOT_PROVIDED(fn, ...)                                                                                \
    fmi3Status fn(fmi3Instance c, __VA_ARGS__) { INSTANCE(c); return refuse(in, #fn " is not provided by this FMU"); }
#define NOT_PROVIDED0(fn) \
    fmi3Status fn(fmi3Instance c) { INSTANCE(c); return refuse(in, #fn " is not provided by this FMU"); }
NOT_PROVIDED(fmi3GetNumberOfVariableDependencies, fmi3ValueReference vr, size_t *n)
NOT_PROVIDED(fmi3GetVariableDependencies, fmi3ValueReference d, size_t ed[], fmi3ValueReference i[], size_t ei[],
             fmi3DependencyKind k[], size_t n)
NOT_PROVIDED0(fmi3EnterConfigurationMode)
NOT_PROVIDED0(fmi3ExitConfigurationMode)
NOT_PROVIDED(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[], fmi3IntervalQualifier q[])
NOT_PROVIDED(fmi3GetIntervalFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c_[], fmi3UInt64 r[],
             fmi3IntervalQualifier q[])
NOT_PROVIDED(fmi3GetShiftDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
NOT_PROVIDED(fmi3GetShiftFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c_[], fmi3UInt64 r[])
NOT_PROVIDED(fmi3SetIntervalDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[])
NOT_PROVIDED(fmi3SetIntervalFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c_[],
             const fmi3UInt64 r[])
NOT_PROVIDED(fmi3SetShiftDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[])
NOT_PROVIDED(fmi3SetShiftFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c_[], const fmi3UInt64 r[])
NOT_PROVIDED0(fmi3EvaluateDiscreteStates)
NOT_PROVIDED(fmi3ActivateModelPartition, fmi3ValueReference vr, fmi3Float64 t)

/* -------------------------------------------------------------------------- derivatives */
static fmi3Status derivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[],
                             size_t nk, const fmi3Float64 seed[], size_t ns, fmi3Float64 out[], size_t nr,
                             int adjoint, const char *fn) {
    INSTANCE(c);
    MAY(RF_C_DIRECTIONAL, fn);
    char msg[RF_MSG];
    if ((!nu || u) == 0 || (!nk || k) == 0 || (ns && !seed) || (nr && !out)) {
        snprintf(msg, RF_MSG, "%s: a reference or value array is NULL", fn);
        return refuse(in, msg);
    }
    if (ns != (adjoint ? nu : nk) || nr != (adjoint ? nk : nu)) {  /* every variable is a scalar */
        snprintf(msg, RF_MSG, "%s: %zu seeds and %zu sensitivities for %zu unknowns and %zu knowns", fn, ns, nr, nu, nk);
        return refuse(in, msg);
    }
    return rf_fmu_derivative(&in->s, u, nu, k, nk, seed, out, adjoint, fn, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sensitivity[], size_t nr) {
    return derivative(c, u, nu, k, nk, seed, ns, sensitivity, nr, 0, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sensitivity[], size_t nr) {
    return derivative(c, u, nu, k, nk, seed, ns, sensitivity, nr, 1, "fmi3GetAdjointDerivative");
}

/* ----------------------------------------------------------------------- Model Exchange */
fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    INSTANCE(c);
    ME_ONLY("fmi3EnterEventMode");
    MAY(RF_C_ENTER_EVENT, "fmi3EnterEventMode");
    rf_fmu_enter_event(&in->s);
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *need_update, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_defined, fmi3Float64 *next) {
    INSTANCE(c);
    ME_ONLY("fmi3UpdateDiscreteStates");
    MAY(RF_C_UPDATE_DISCRETE, "fmi3UpdateDiscreteStates");
    NEED(need_update && terminate && nominals_changed && values_changed && next_defined && next,
         "fmi3UpdateDiscreteStates", "an output pointer");
    char msg[RF_MSG];
    int defined = 0;
    double tn = 0.0;
    *need_update = *nominals_changed = *values_changed = *next_defined = fmi3False;
    *terminate = fmi3False;
    *next = 0.0;
    if (rf_fmu_update_discrete(&in->s, &defined, &tn, msg)) {
        *terminate = fmi3True;
        return refuse(in, msg);
    }
    *next_defined = defined ? fmi3True : fmi3False;  /* the hits due now all ran: no event iteration */
    *next = tn;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    INSTANCE(c);
    ME_ONLY("fmi3EnterContinuousTimeMode");
    MAY(RF_C_ENTER_CT, "fmi3EnterContinuousTimeMode");
    rf_fmu_enter_ct(&in->s);
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_set_prior, fmi3Boolean *enter_event,
                                       fmi3Boolean *terminate) {
    (void)no_set_prior;
    INSTANCE(c);
    ME_ONLY("fmi3CompletedIntegratorStep");
    MAY(RF_C_COMPLETED_STEP, "fmi3CompletedIntegratorStep");
    NEED(enter_event && terminate, "fmi3CompletedIntegratorStep", "an output pointer");
    char msg[RF_MSG];
    *enter_event = fmi3False;  /* no step events: the sampled blocks are time events */
    *terminate = fmi3False;
    if (rf_fmu_completed_step(&in->s, msg)) {
        *terminate = fmi3True;
        return refuse(in, msg);
    }
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
    INSTANCE(c);
    ME_ONLY("fmi3SetTime");
    MAY(RF_C_SET_TIME, "fmi3SetTime");
    char msg[RF_MSG];
    return rf_fmu_set_time(&in->s, t, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi3SetContinuousStates");
    MAY(RF_C_SET_STATES, "fmi3SetContinuousStates");
    NEED(x || !n, "fmi3SetContinuousStates", "the state array");
    char msg[RF_MSG];
    return rf_fmu_set_states(&in->s, x, n, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi3GetContinuousStateDerivatives");
    MAY(RF_C_GET_DERIVATIVES, "fmi3GetContinuousStateDerivatives");
    NEED(dx || !n, "fmi3GetContinuousStateDerivatives", "the derivative array");
    char msg[RF_MSG];
    return rf_fmu_get_derivatives(&in->s, dx, n, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n) {
    (void)z;
    INSTANCE(c);
    ME_ONLY("fmi3GetEventIndicators");
    return n ? refuse(in, "fmi3GetEventIndicators: this FMU has no event indicators") : fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi3GetContinuousStates");
    MAY(RF_C_GET_STATES, "fmi3GetContinuousStates");
    NEED(x || !n, "fmi3GetContinuousStates", "the state array");
    char msg[RF_MSG];
    return rf_fmu_get_states(&in->s, x, n, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi3GetNominalsOfContinuousStates");
    NEED(x || !n, "fmi3GetNominalsOfContinuousStates", "the nominal array");
    char msg[RF_MSG];
    return rf_fmu_nominals(x, n, msg) ? refuse(in, msg) : fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    INSTANCE(c);
    NEED(n, "fmi3GetNumberOfEventIndicators", "the count pointer");
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    INSTANCE(c);
    NEED(n, "fmi3GetNumberOfContinuousStates", "the count pointer");
    *n = in->s.me ? (size_t)RF_NCS : 0;
    return fmi3OK;
}
