/* Probe: a small FMI 3.0 co-simulation FMU of the tests' own (tests/c_fmus.py builds it).
 * Int32, Boolean and Float64 ports, an array input A and output B of n elements (n a structural
 * parameter), a stop requested through doStep's terminateSimulation, and a log of every doStep. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

enum { VR_FAIL_AT = 10 };
enum { VR_COUNTER, VR_FLAG, VR_LEVEL, VR_X, VR_Y, VR_STOP_AT, VR_TIME, VR_N, VR_A, VR_B };
#define N_MAX 8

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    double time, stop_at, fail_at, x, a[N_MAX];
    int counter, level, flag, terminated, started;
    size_t n;
} Probe;

static void say(Probe *p, fmi3Status status, const char *fmt, double t) {
    char text[256];
    snprintf(text, sizeof text, fmt, t);
    if (p->log) p->log(p->env, status, "logAll", text);
}

static double y_of(const Probe *p) { return p->x + p->level + (p->flag ? 100.0 : 0.0); }

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventMode, fmi3Boolean earlyReturn,
                                         const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update) {
    if (strcmp(token, "{robofish-test-probe-3}") != 0) return NULL;
    Probe *p = calloc(1, sizeof(Probe));
    p->env = env; p->log = log;
    p->stop_at = 1e9; p->fail_at = 1e9; p->x = 2.5; p->level = 7; p->n = 3;
    for (size_t i = 0; i < N_MAX; i++) p->a[i] = (double)(i + 1);
    return p;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
    Probe *p = c;
    p->time = start;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { ((Probe *)c)->started = 1; return fmi3OK; }
fmi3Status fmi3EnterStepMode(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    Probe *p = c;
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_A || vr[i] == VR_B) {
            double sum = 0.0;
            for (size_t j = 0; j < p->n; j++) {
                if (k >= nv) return fmi3Error;
                sum += p->a[j];
                v[k++] = vr[i] == VR_A ? p->a[j] : sum;
            }
            continue;
        }
        if (k >= nv) return fmi3Error;
        switch (vr[i]) {
        case VR_X: v[k++] = p->x; break;
        case VR_Y: v[k++] = y_of(p); break;
        case VR_STOP_AT: v[k++] = p->stop_at; break;
        case VR_FAIL_AT: v[k++] = p->fail_at; break;
        case VR_TIME: v[k++] = p->time; break;
        default: return fmi3Error;
        }
    }
    return k == nv ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[], size_t nv) {
    Probe *p = c;
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_A) {
            for (size_t j = 0; j < p->n; j++) {
                if (k >= nv) return fmi3Error;
                p->a[j] = v[k++];
            }
        } else if (k < nv && vr[i] == VR_X) p->x = v[k++];
        else if (k < nv && vr[i] == VR_STOP_AT && !p->started) p->stop_at = v[k++];
        else if (k < nv && vr[i] == VR_FAIL_AT) p->fail_at = v[k++];
        else return fmi3Error;
    }
    return k == nv ? fmi3OK : fmi3Error;
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
    Probe *p = c;
    if (nv != nvr) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_COUNTER) v[i] = p->counter;
        else if (vr[i] == VR_LEVEL) v[i] = p->level;
        else return fmi3Error;
    }
    return fmi3OK;
}
fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 v[], size_t nv) {
    if (nv != nvr) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_LEVEL) return fmi3Error;
        ((Probe *)c)->level = v[i];
    }
    return fmi3OK;
}
fmi3Status fmi3GetUInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 v[], size_t nv) {
    if (nvr != 1 || nv != 1 || vr[0] != VR_N) return fmi3Error;
    v[0] = ((Probe *)c)->n;
    return fmi3OK;
}
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    if (nv != nvr) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_FLAG) return fmi3Error;
        v[i] = ((Probe *)c)->flag;
    }
    return fmi3OK;
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[], size_t nv) {
    if (nv != nvr) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_FLAG) return fmi3Error;
        ((Probe *)c)->flag = v[i] != fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    Probe *p = c;
    const char *log = getenv("PROBE_LOG");
    if (log) {
        FILE *f = fopen(log, "a");
        if (f) { fprintf(f, "probe3 %.17g %.17g\n", t, h); fclose(f); }
    }
    *event = fmi3False; *early = fmi3False; *terminate = fmi3False; *last = p->time;
    if (p->terminated) { say(p, fmi3Error, "doStep after the stop it asked for (t = %g s)", t); return fmi3Error; }
    if (fabs(t - p->time) > 1e-9) { say(p, fmi3Error, "doStep from the wrong time %g s", t); return fmi3Error; }
    if (t >= p->fail_at - 1e-9) { say(p, fmi3Error, "Probe: deliberate error at t = %g s", t); return fmi3Error; }
    if (t + h > p->stop_at + 1e-9) {  /* FMI 3: the step is done, and the FMU asks the master to stop */
        p->terminated = 1;
        say(p, fmi3OK, "Probe asks to stop at t = %g s", t + h);
    }
    p->time = t + h;
    p->counter++;
    *terminate = p->terminated;
    *last = p->time;
    return fmi3OK;
}
