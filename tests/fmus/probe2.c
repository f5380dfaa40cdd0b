/* Probe: a small FMI 2.0 co-simulation FMU of the tests' own (tests/c_fmus.py builds it).
 * Integer, Boolean and Real ports, a requested stop, and a log of every doStep call. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum { VR_FAIL_AT = 10 };
enum { VR_COUNTER, VR_FLAG, VR_LEVEL, VR_X, VR_Y, VR_STOP_AT, VR_TIME, N_VR };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double time, stop_at, fail_at, x;
    int counter, level, flag, terminated, started;
} Probe;

static void say(Probe *p, fmi2Status status, const char *fmt, double t) {
    char text[256];
    snprintf(text, sizeof text, fmt, t);
    if (p->cb.logger) p->cb.logger(p->cb.componentEnvironment, p->name, status, "logAll", text);  /* no format arguments */
}

static double y_of(const Probe *p) { return p->x + p->level + (p->flag ? 100.0 : 0.0); }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation || strcmp(guid, "{robofish-test-probe-2}") != 0) return NULL;
    Probe *p = calloc(1, sizeof(Probe));
    p->cb = *cb;
    snprintf(p->name, sizeof p->name, "%s", name ? name : "probe");
    p->stop_at = 1e9; p->fail_at = 1e9; p->x = 2.5; p->level = 7;
    return p;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    ((Probe *)c)->time = start;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { ((Probe *)c)->started = 1; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Probe *p = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case VR_X: v[i] = p->x; break;
        case VR_Y: v[i] = y_of(p); break;
        case VR_STOP_AT: v[i] = p->stop_at; break;
        case VR_FAIL_AT: v[i] = p->fail_at; break;
        case VR_TIME: v[i] = p->time; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Probe *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_X) p->x = v[i];
        else if (vr[i] == VR_STOP_AT && !p->started) p->stop_at = v[i];
        else if (vr[i] == VR_FAIL_AT) p->fail_at = v[i];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Probe *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_COUNTER) v[i] = p->counter;
        else if (vr[i] == VR_LEVEL) v[i] = p->level;
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_LEVEL) return fmi2Error;
        ((Probe *)c)->level = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_FLAG) return fmi2Error;
        v[i] = ((Probe *)c)->flag;
    }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_FLAG) return fmi2Error;
        ((Probe *)c)->flag = v[i] != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Probe *p = c;
    const char *log = getenv("PROBE_LOG");
    if (log) {
        FILE *f = fopen(log, "a");
        if (f) { fprintf(f, "%s %.17g %.17g\n", p->name, t, h); fclose(f); }
    }
    if (p->terminated) { say(p, fmi2Error, "doStep after the stop it asked for (t = %g s)", t); return fmi2Error; }
    if (fabs(t - p->time) > 1e-9) { say(p, fmi2Error, "doStep from the wrong time %g s", t); return fmi2Error; }
    if (t >= p->fail_at - 1e-9) { say(p, fmi2Error, "Probe: deliberate error at t = %g s", t); return fmi2Error; }
    if (t + h > p->stop_at + 1e-9) {
        p->terminated = 1;
        say(p, fmi2Discard, "Probe asks to stop at t = %g s", t);
        return fmi2Discard;
    }
    p->time = t + h;
    p->counter++;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    if (s != fmi2Terminated) return fmi2Discard;
    *v = ((Probe *)c)->terminated;
    return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Probe *)c)->time;
    return fmi2OK;
}
