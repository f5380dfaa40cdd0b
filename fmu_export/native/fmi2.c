/* FMI 2.0 face of the robofish FMU core (rf_fmu.c, rf_me.c): co-simulation and Model Exchange, as the
 * FMU declares them (RF_INTERFACES).  Generic: no model in here. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "rf_fmu.h"

#define LIVE 0x6669736832ULL  /* marks a live instance: a freed or foreign pointer is refused, not used */

typedef struct {
    uint64_t live;
    rf_fmu_state s;
    fmi2CallbackFunctions cb;
    char name[128];
    int logging;
    int status;  /* fmu_status */
} Instance;

static void say(Instance *in, fmi2Status status, const char *category, const char *text) {
    char esc[2 * RF_MSG + 2];  /* the logger takes a format: a '%' in the text must be doubled */
    size_t n = 0;
    for (const char *c = text; *c && n < sizeof esc - 2; c++) {
        if (*c == '%') esc[n++] = '%';
        esc[n++] = *c;
    }
    esc[n] = 0;
    if (in && in->cb.logger && (status >= fmi2Error || in->logging))
        in->cb.logger(in->cb.componentEnvironment, in->name, status, category, esc);
}

static fmi2Status refuse(Instance *in, const char *msg) {
    char text[RF_MSG + 140];
    in->status = 3;
    snprintf(text, sizeof text, "%s: %s", in->name, msg);
    say(in, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

/* Every entry point starts with this: a NULL (or freed) instance gets fmi2Error, not a crash. */
#define INSTANCE(c) Instance *in = (Instance *)(c); if (!in || in->live != LIVE) return fmi2Error
/* ... and the calls whose order the standard prescribes check the instance's mode. */
#define MAY(call, fn) do { char why_[RF_MSG]; if (rf_fmu_may(&in->s, call, fn, why_)) return refuse(in, why_); } while (0)
/* Model Exchange calls on a co-simulation instance are refused by name */
#define ME_ONLY(fn) do { if (!in->s.me) return refuse(in, fn ": this is a co-simulation instance (no Model Exchange calls)"); } while (0)
/* pointer arguments the call needs */
#define NEED(cond, fn, what) do { if (!(cond)) return refuse(in, fn ": " what " is NULL"); } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    INSTANCE(c);
    in->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible;
    Instance tmp = {0};
    if (cb) tmp.cb = *cb;
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : "robofish");
    if ((type != fmi2CoSimulation && type != fmi2ModelExchange) ||
        !(RF_INTERFACES & (type == fmi2ModelExchange ? RF_ME : RF_CS))) {
        say(&tmp, fmi2Error, "logStatusError", RF_INTERFACES == RF_CS ? "this FMU supports co-simulation only" :
            RF_INTERFACES == RF_ME ? "this FMU supports Model Exchange only" : "fmi2Type is neither fmi2ModelExchange nor fmi2CoSimulation");
        return NULL;
    }
    if (!guid || strcmp(guid, RF_TOKEN)) {
        say(&tmp, fmi2Error, "logStatusError", "the GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    *in = tmp;
    in->live = LIVE;
    in->logging = logging;
    rf_fmu_start(&in->s, type == fmi2ModelExchange);
    say(in, fmi2OK, "logModel", rf_fmu_model_name(&in->s));
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = c;
    if (!in || in->live != LIVE) return;
    in->live = 0;
    free(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined;
    INSTANCE(c);
    MAY(RF_C_SETUP, "fmi2SetupExperiment");
    if (!isfinite(start) || (stop_defined && !(stop >= start)))
        return refuse(in, "fmi2SetupExperiment: the start time must be finite and the stop time (if defined) >= start");
    rf_fmu_set_start_time(&in->s, start);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c);
    MAY(RF_C_ENTER_INIT, "fmi2EnterInitializationMode");
    rf_fmu_enter_init(&in->s);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c);
    MAY(RF_C_EXIT_INIT, "fmi2ExitInitializationMode");
    char msg[RF_MSG];
    return rf_fmu_exit_init(&in->s, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c);
    MAY(RF_C_TERMINATE, "fmi2Terminate");
    rf_fmu_terminate(&in->s);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c);
    rf_fmu_start(&in->s, in->s.me);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------ values */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    INSTANCE(c);
    MAY(RF_C_GET, "fmi2GetReal");
    NEED(!n || (vr && v), "fmi2GetReal", "the value reference or value array");
    char msg[RF_MSG];
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_get(&in->s, vr[i], 0, &v[i], &in->status, msg)) return refuse(in, msg);
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    INSTANCE(c);
    MAY(RF_C_GET, "fmi2GetInteger");
    NEED(!n || (vr && v), "fmi2GetInteger", "the value reference or value array");
    char msg[RF_MSG];
    double x;
    for (size_t i = 0; i < n; i++) {
        if (rf_fmu_get(&in->s, vr[i], 1, &x, &in->status, msg)) return refuse(in, msg);
        v[i] = (fmi2Integer)x;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)v; (void)vr;
    INSTANCE(c);
    return n ? refuse(in, "this FMU has no Boolean variables") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)v; (void)vr;
    INSTANCE(c);
    return n ? refuse(in, "this FMU has no String variables") : fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    INSTANCE(c);
    MAY(RF_C_SET, "fmi2SetReal");
    NEED(!n || (vr && v), "fmi2SetReal", "the value reference or value array");
    char msg[RF_MSG];
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_set(&in->s, vr[i], 0, v[i], msg)) return refuse(in, msg);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    INSTANCE(c);
    MAY(RF_C_SET, "fmi2SetInteger");
    NEED(!n || (vr && v), "fmi2SetInteger", "the value reference or value array");
    char msg[RF_MSG];
    for (size_t i = 0; i < n; i++)
        if (rf_fmu_set(&in->s, vr[i], 1, (double)v[i], msg)) return refuse(in, msg);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)v; (void)vr;
    INSTANCE(c);
    return n ? refuse(in, "this FMU has no Boolean variables") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)v; (void)vr;
    INSTANCE(c);
    return n ? refuse(in, "this FMU has no String variables") : fmi2OK;
}

/* ------------------------------------------------------------------------------- state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    INSTANCE(c);
    MAY(RF_C_GET_STATE, "fmi2GetFMUstate");
    NEED(state, "fmi2GetFMUstate", "the state pointer");
    return rf_fmu_save(&in->s, state) ? refuse(in, "getFMUstate: out of memory") : fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    INSTANCE(c);
    MAY(RF_C_SET_STATE, "fmi2SetFMUstate");
    char msg[RF_MSG];
    if (!state) return refuse(in, "setFMUstate: no state given");
    return rf_fmu_restore(&in->s, state, sizeof(rf_fmu_state), msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    INSTANCE(c);
    if (!state) return fmi2OK;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)state;
    INSTANCE(c);
    NEED(size, "fmi2SerializedFMUstateSize", "the size pointer");
    *size = sizeof(rf_fmu_state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    INSTANCE(c);
    if (!state || !bytes) return refuse(in, "serializeFMUstate: no state or no buffer given");
    if (size < sizeof(rf_fmu_state)) return refuse(in, "serializeFMUstate: the buffer is too small");
    memcpy(bytes, state, sizeof(rf_fmu_state));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    INSTANCE(c);
    NEED(bytes && state, "fmi2DeSerializeFMUstate", "the byte array or the state pointer");
    char msg[RF_MSG];
    return rf_fmu_deserialize(bytes, size, state, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknowns[], size_t nu,
                                        const fmi2ValueReference knowns[], size_t nk, const fmi2Real seed[],
                                        fmi2Real out[]) {
    INSTANCE(c);
    MAY(RF_C_DIRECTIONAL, "fmi2GetDirectionalDerivative");
    NEED((!nu || (unknowns && out)) && (!nk || (knowns && seed)), "fmi2GetDirectionalDerivative",
         "a reference or value array");
    char msg[RF_MSG];
    return rf_fmu_derivative(&in->s, unknowns, nu, knowns, nk, seed, out, 0, "fmi2GetDirectionalDerivative", msg)
               ? refuse(in, msg) : fmi2OK;
}

/* ----------------------------------------------------------------------- Model Exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    INSTANCE(c);
    ME_ONLY("fmi2EnterEventMode");
    MAY(RF_C_ENTER_EVENT, "fmi2EnterEventMode");
    rf_fmu_enter_event(&in->s);
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    INSTANCE(c);
    ME_ONLY("fmi2NewDiscreteStates");
    MAY(RF_C_UPDATE_DISCRETE, "fmi2NewDiscreteStates");
    NEED(info, "fmi2NewDiscreteStates", "the event info");
    char msg[RF_MSG];
    int defined = 0;
    double next = 0.0;
    memset(info, 0, sizeof *info);
    if (rf_fmu_update_discrete(&in->s, &defined, &next, msg)) {
        info->terminateSimulation = fmi2True;
        return refuse(in, msg);
    }
    info->newDiscreteStatesNeeded = fmi2False;  /* the hits due now all ran: no event iteration */
    info->nextEventTimeDefined = defined ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    INSTANCE(c);
    ME_ONLY("fmi2EnterContinuousTimeMode");
    MAY(RF_C_ENTER_CT, "fmi2EnterContinuousTimeMode");
    rf_fmu_enter_ct(&in->s);
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set_prior, fmi2Boolean *enter_event,
                                       fmi2Boolean *terminate) {
    (void)no_set_prior;
    INSTANCE(c);
    ME_ONLY("fmi2CompletedIntegratorStep");
    MAY(RF_C_COMPLETED_STEP, "fmi2CompletedIntegratorStep");
    NEED(enter_event && terminate, "fmi2CompletedIntegratorStep", "an output pointer");
    char msg[RF_MSG];
    *enter_event = fmi2False;  /* no step events: the sampled blocks are time events */
    *terminate = fmi2False;
    if (rf_fmu_completed_step(&in->s, msg)) {
        *terminate = fmi2True;
        return refuse(in, msg);
    }
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    INSTANCE(c);
    ME_ONLY("fmi2SetTime");
    MAY(RF_C_SET_TIME, "fmi2SetTime");
    char msg[RF_MSG];
    return rf_fmu_set_time(&in->s, t, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi2SetContinuousStates");
    MAY(RF_C_SET_STATES, "fmi2SetContinuousStates");
    NEED(x || !n, "fmi2SetContinuousStates", "the state array");
    char msg[RF_MSG];
    return rf_fmu_set_states(&in->s, x, n, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi2GetDerivatives");
    MAY(RF_C_GET_DERIVATIVES, "fmi2GetDerivatives");
    NEED(dx || !n, "fmi2GetDerivatives", "the derivative array");
    char msg[RF_MSG];
    return rf_fmu_get_derivatives(&in->s, dx, n, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    (void)z;
    INSTANCE(c);
    ME_ONLY("fmi2GetEventIndicators");
    return n ? refuse(in, "fmi2GetEventIndicators: this FMU has no event indicators (numberOfEventIndicators=0)") : fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi2GetContinuousStates");
    MAY(RF_C_GET_STATES, "fmi2GetContinuousStates");
    NEED(x || !n, "fmi2GetContinuousStates", "the state array");
    char msg[RF_MSG];
    return rf_fmu_get_states(&in->s, x, n, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    INSTANCE(c);
    ME_ONLY("fmi2GetNominalsOfContinuousStates");
    NEED(x || !n, "fmi2GetNominalsOfContinuousStates", "the nominal array");
    char msg[RF_MSG];
    return rf_fmu_nominals(x, n, msg) ? refuse(in, msg) : fmi2OK;
}

/* ------------------------------------------------------------------------ co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)vr; (void)order; (void)v;
    INSTANCE(c);
    return n ? refuse(in, "setRealInputDerivatives: inputs are held constant over a step (canInterpolateInputs=false)")
             : fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr; (void)order; (void)v;
    INSTANCE(c);
    return n ? refuse(in, "getRealOutputDerivatives is not provided (maxOutputDerivativeOrder=0)") : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    INSTANCE(c);
    MAY(RF_C_DO_STEP, "fmi2DoStep");
    char msg[RF_MSG];
    (void)no_set_prior;
    return rf_fmu_do_step(&in->s, t, h, msg) ? refuse(in, msg) : fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { INSTANCE(c); return refuse(in, "cancelStep: steps are not asynchronous"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s; (void)v;
    INSTANCE(c);
    return refuse(in, "getStatus: steps are not asynchronous");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    INSTANCE(c);
    NEED(v, "fmi2GetRealStatus", "the value pointer");
    if (s == fmi2LastSuccessfulTime) {
        *v = rf_fmu_time(&in->s);
        return fmi2OK;
    }
    return refuse(in, "getRealStatus: only fmi2LastSuccessfulTime is provided");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v;
    INSTANCE(c);
    return refuse(in, "getIntegerStatus: not provided");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    INSTANCE(c);
    NEED(v, "fmi2GetBooleanStatus", "the value pointer");
    if (s == fmi2Terminated) {
        *v = in->s.failed;
        return fmi2OK;
    }
    return refuse(in, "getBooleanStatus: only fmi2Terminated is provided");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v;
    INSTANCE(c);
    return refuse(in, "getStringStatus: not provided");
}
