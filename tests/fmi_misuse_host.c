/* A C host that misuses an FMI 2.0 or 3.0 co-simulation FMU on purpose (compiled and run by
 * tests/test_fmu_misuse.py).  Each case runs in a forked child under an alarm, so a crash or a hang
 * of the FMU is a failed case, not a dead host:
 *
 *     fmi_misuse_host FMI BINARY TOKEN VR_X VR_F VR_DT CASE...
 *
 * prints one line per case, "CASE: ok", "CASE: FAIL <why>" or "CASE: CRASH <signal>", then the last
 * message the FMU logged.  Exit status 0 if every case passed. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

static void *lib;
static const char *token;
static char resources2[4200], resources3[4200];  /* the FMU's resources folder: FMI 2 URI, FMI 3 path */
static unsigned VR_X, VR_F, VR_DT;  /* value references of the output X, the input f and dt */
static char last[2048];  /* the FMU's last logged message */
static char why[4096];   /* why the running case failed */

#define FAIL(...) do { snprintf(why, sizeof why, __VA_ARGS__); return 1; } while (0)
#define EXPECT(cond, ...) do { if (!(cond)) FAIL(__VA_ARGS__); } while (0)
/* an Error status and a logged message containing text */
#define REFUSED(status, err, text) do { last[0] = 0; int s_ = (status); \
    EXPECT(s_ == (err), "%s returned %d, not Error (%d)", #status, s_, (err)); \
    EXPECT(strstr(last, text), "%s: message '%s' lacks '%s'", #status, last, text); } while (0)
#define OK(status) do { int s_ = (status); EXPECT(s_ == 0, "%s returned %d (last message: %s)", #status, s_, last); } while (0)

static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "the binary has no %s\n", name); exit(3); }
    return f;
}
#define F(name) ((name##TYPE *)sym(#name))

static long rss_kib(void) {
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f || fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    if (f) fclose(f);
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

/* ================================================================================== FMI 2 */
static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat, fmi2String msg, ...) {
    (void)env; (void)name; (void)status; (void)cat;
    va_list ap;
    va_start(ap, msg);
    vsnprintf(last, sizeof last, msg, ap);
    va_end(ap);
}
static const fmi2CallbackFunctions CB2 = {logger2, calloc, free, NULL, NULL};

static fmi2Component new2(void) {
    fmi2Component c = F(fmi2Instantiate)("misuse", fmi2CoSimulation, token, resources2, &CB2, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "instantiate failed: %s\n", last); exit(3); }
    return c;
}

static fmi2Component running2(void) {  /* instantiated, initialised, in step mode at t = 0 */
    fmi2Component c = new2();
    if (F(fmi2SetupExperiment)(c, fmi2False, 0, 0.0, fmi2False, 0) || F(fmi2EnterInitializationMode)(c) ||
        F(fmi2ExitInitializationMode)(c)) { fprintf(stderr, "initialisation failed: %s\n", last); exit(3); }
    return c;
}

static double get2(fmi2Component c, unsigned vr) {
    double v = NAN;
    F(fmi2GetReal)(c, &vr, 1, &v);
    return v;
}

static int steps2(fmi2Component c, double *t, int n) {
    for (int k = 0; k < n; k++, *t += 0.01)
        if (F(fmi2DoStep)(c, *t, 0.01, fmi2True)) FAIL("doStep at t = %g failed: %s", *t, last);
    return 0;
}

/* The plain use, for FMUs of any kind (the Python-backed one in a host without Python too). */
static int swim2(void) {
    fmi2Component c = running2();
    double t = 0, x0 = get2(c, VR_X);
    if (steps2(c, &t, 100)) return 1;
    double x = get2(c, VR_X);
    EXPECT(isfinite(x) && x != x0, "X went from %g to %g in 1 s", x0, x);
    printf("  X = %.6f at t = 1 s\n", x);
    OK(F(fmi2Terminate)(c));
    F(fmi2FreeInstance)(c);
    return 0;
}

static int null_instance2(void) {
    fmi2ValueReference vr = VR_X;
    double v;
    int i;
    fmi2FMUstate st = NULL;
    size_t n;
    char b[8];
    EXPECT(F(fmi2DoStep)(NULL, 0, 0.01, fmi2True) == fmi2Error, "doStep(NULL)");
    EXPECT(F(fmi2GetReal)(NULL, &vr, 1, &v) == fmi2Error, "getReal(NULL)");
    EXPECT(F(fmi2SetReal)(NULL, &vr, 1, &v) == fmi2Error, "setReal(NULL)");
    EXPECT(F(fmi2GetInteger)(NULL, &vr, 1, &i) == fmi2Error, "getInteger(NULL)");
    EXPECT(F(fmi2SetupExperiment)(NULL, fmi2False, 0, 0, fmi2False, 0) == fmi2Error, "setupExperiment(NULL)");
    EXPECT(F(fmi2EnterInitializationMode)(NULL) == fmi2Error, "enterInitializationMode(NULL)");
    EXPECT(F(fmi2ExitInitializationMode)(NULL) == fmi2Error, "exitInitializationMode(NULL)");
    EXPECT(F(fmi2Terminate)(NULL) == fmi2Error, "terminate(NULL)");
    EXPECT(F(fmi2Reset)(NULL) == fmi2Error, "reset(NULL)");
    EXPECT(F(fmi2GetFMUstate)(NULL, &st) == fmi2Error, "getFMUstate(NULL)");
    EXPECT(F(fmi2SetFMUstate)(NULL, st) == fmi2Error, "setFMUstate(NULL)");
    EXPECT(F(fmi2SerializedFMUstateSize)(NULL, st, &n) == fmi2Error, "serializedFMUstateSize(NULL)");
    EXPECT(F(fmi2DeSerializeFMUstate)(NULL, b, sizeof b, &st) == fmi2Error, "deSerializeFMUstate(NULL)");
    EXPECT(F(fmi2SetDebugLogging)(NULL, fmi2True, 0, NULL) == fmi2Error, "setDebugLogging(NULL)");
    fmi2Status s;
    EXPECT(F(fmi2GetStatus)(NULL, fmi2DoStepStatus, &s) == fmi2Error, "getStatus(NULL)");
    EXPECT(F(fmi2GetRealStatus)(NULL, fmi2LastSuccessfulTime, &v) == fmi2Error, "getRealStatus(NULL)");
    F(fmi2FreeInstance)(NULL);
    /* NULL arrays with n > 0 on a live instance */
    fmi2Component c = running2();
    REFUSED(F(fmi2GetReal)(c, NULL, 1, &v), fmi2Error, "NULL");
    REFUSED(F(fmi2SetReal)(c, &vr, 1, NULL), fmi2Error, "NULL");
    REFUSED(F(fmi2GetFMUstate)(c, NULL), fmi2Error, "NULL");
    REFUSED(F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, NULL), fmi2Error, "NULL");
    F(fmi2FreeInstance)(c);
    return 0;
}

static int nan_time2(void) {
    fmi2Component c = running2();
    double t = 0;
    REFUSED(F(fmi2DoStep)(c, NAN, 0.01, fmi2True), fmi2Error, "not a finite number");
    REFUSED(F(fmi2DoStep)(c, INFINITY, 0.01, fmi2True), fmi2Error, "not a finite number");
    REFUSED(F(fmi2DoStep)(c, 0.5, 0.01, fmi2True), fmi2Error, "but the FMU is at t = 0");
    REFUSED(F(fmi2DoStep)(c, 0, NAN, fmi2True), fmi2Error, "must be positive");
    if (steps2(c, &t, 3)) return 1;  /* still usable */
    F(fmi2FreeInstance)(c);
    return 0;
}

static int modes2(void) {
    fmi2Component c = new2();
    double t = 0, v;
    fmi2ValueReference vr = VR_X;
    REFUSED(F(fmi2DoStep)(c, 0, 0.01, fmi2True), fmi2Error, "not in step mode");
    REFUSED(F(fmi2ExitInitializationMode)(c), fmi2Error, "not in initialization mode");
    OK(F(fmi2SetupExperiment)(c, fmi2False, 0, 0.0, fmi2False, 0));
    OK(F(fmi2EnterInitializationMode)(c));
    REFUSED(F(fmi2EnterInitializationMode)(c), fmi2Error, "only once");
    REFUSED(F(fmi2SetupExperiment)(c, fmi2False, 0, 3.0, fmi2False, 0), fmi2Error, "before initialisation");
    OK(F(fmi2ExitInitializationMode)(c));
    double x0 = get2(c, VR_X), last_t;
    if (steps2(c, &t, 50)) return 1;
    double x = get2(c, VR_X);
    EXPECT(x != x0, "the fish did not move (X = %g)", x);
    /* a second exitInitializationMode would put the fish back at its initial pose */
    REFUSED(F(fmi2ExitInitializationMode)(c), fmi2Error, "not in initialization mode");
    EXPECT(get2(c, VR_X) == x, "X changed from %.17g to %.17g", x, get2(c, VR_X));
    /* setupExperiment / enterInitializationMode in step mode would shift the time base */
    REFUSED(F(fmi2SetupExperiment)(c, fmi2False, 0, 3.0, fmi2False, 0), fmi2Error, "fmi2SetupExperiment");
    REFUSED(F(fmi2EnterInitializationMode)(c), fmi2Error, "fmi2EnterInitializationMode");
    OK(F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &last_t));
    EXPECT(fabs(last_t - t) < 1e-9, "the FMU's time moved to %g (host at %g)", last_t, t);
    if (steps2(c, &t, 2)) return 1;
    /* after terminate: only get*, state calls, reset and free */
    OK(F(fmi2Terminate)(c));
    x = get2(c, VR_X);
    REFUSED(F(fmi2DoStep)(c, t, 0.01, fmi2True), fmi2Error, "not in step mode");
    v = 1.0;
    vr = VR_F;
    REFUSED(F(fmi2SetReal)(c, &vr, 1, &v), fmi2Error, "before terminate");
    REFUSED(F(fmi2ExitInitializationMode)(c), fmi2Error, "not in initialization mode");
    REFUSED(F(fmi2EnterInitializationMode)(c), fmi2Error, "fmi2EnterInitializationMode");
    REFUSED(F(fmi2SetupExperiment)(c, fmi2False, 0, 0, fmi2False, 0), fmi2Error, "fmi2SetupExperiment");
    REFUSED(F(fmi2Terminate)(c), fmi2Error, "already terminated");
    EXPECT(get2(c, VR_X) == x, "X changed after terminate");
    OK(F(fmi2Reset)(c));  /* and the instance runs again from the start */
    OK(F(fmi2SetupExperiment)(c, fmi2False, 0, 0.0, fmi2False, 0));
    OK(F(fmi2EnterInitializationMode)(c));
    OK(F(fmi2ExitInitializationMode)(c));
    t = 0;
    if (steps2(c, &t, 2)) return 1;
    OK(F(fmi2Terminate)(c));
    F(fmi2FreeInstance)(c);
    return 0;
}

static int step_limits2(void) {
    fmi2Component c = new2();
    fmi2ValueReference dt = VR_DT;
    double v = 1e9, t = 0;
    REFUSED(F(fmi2SetReal)(c, &dt, 1, &v), fmi2Error, "dt = 1e+09 s is above");
    v = 0.0;
    REFUSED(F(fmi2SetReal)(c, &dt, 1, &v), fmi2Error, "below");
    F(fmi2FreeInstance)(c);
    c = running2();  /* dt = 1 ms: 1e6 s would be 1e9 RK4 steps (about 2000 s) */
    REFUSED(F(fmi2DoStep)(c, 0, 1e6, fmi2True), fmi2Error, "the limit is 1e+09");
    REFUSED(F(fmi2DoStep)(c, 0, 1e300, fmi2True), fmi2Error, "the limit is 1e+09");
    if (steps2(c, &t, 1)) return 1;
    F(fmi2FreeInstance)(c);
    /* dt longer than the communication step: each step is one RK4 step of its own length */
    c = new2();
    v = 0.02;
    OK(F(fmi2SetReal)(c, &dt, 1, &v));
    OK(F(fmi2SetupExperiment)(c, fmi2False, 0, 0.0, fmi2False, 0));
    OK(F(fmi2EnterInitializationMode)(c));
    OK(F(fmi2ExitInitializationMode)(c));
    double x0 = get2(c, VR_X), tl;
    t = 0;
    if (steps2(c, &t, 30)) return 1;
    OK(F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &tl));
    EXPECT(fabs(tl - 0.3) < 1e-12, "30 steps of 0.01 s at dt = 0.02 s ended at t = %.17g", tl);
    EXPECT(get2(c, VR_X) != x0, "the fish did not move at dt = 0.02 s");
    F(fmi2FreeInstance)(c);
    return 0;
}

/* Every 8-byte word of a serialised state set to each of a few bad values: deSerialize and
 * setFMUstate either refuse it, leaving the instance exactly as it was, or take it and the next
 * doStep answers with a status (no crash, no hang). */
static int corrupt_state2(void) {
    fmi2Component c = running2();
    double t = 0;
    if (steps2(c, &t, 20)) return 1;
    fmi2FMUstate st = NULL;
    size_t n = 0;
    OK(F(fmi2GetFMUstate)(c, &st));
    OK(F(fmi2SerializedFMUstateSize)(c, st, &n));
    char *good = malloc(n), *bad = malloc(n), *before = malloc(n), *after = malloc(n);
    OK(F(fmi2SerializeFMUstate)(c, st, good, n));
    const uint64_t values[] = {0x7ff8000000000000ULL /* NaN */, 0xffffffffffffffffULL /* -1 */, 0x7fefffffffffffffULL,
                               0x000000007fffffffULL, 0x8000000000000000ULL, 0x4059000000000000ULL /* 100.0 */};
    int refused = 0, taken = 0;
    for (size_t off = 24; off + 8 <= n; off += 8) {  /* past the intact header (magic, size, token) */
        for (size_t k = 0; k < sizeof values / sizeof *values; k++) {
            memcpy(bad, good, n);
            memcpy(bad + off, &values[k], 8);
            fmi2FMUstate probe = NULL, now = NULL;
            OK(F(fmi2GetFMUstate)(c, &now));
            OK(F(fmi2SerializeFMUstate)(c, now, before, n));
            fmi2Status s = F(fmi2DeSerializeFMUstate)(c, bad, n, &probe);
            if (s == fmi2OK) s = F(fmi2SetFMUstate)(c, probe);
            if (s != fmi2OK) {
                EXPECT(s == fmi2Error, "a corrupt word at byte %zu gave status %d", off, s);
                EXPECT(strstr(last, "corrupt") || strstr(last, "not a state"), "refused without saying why: %s", last);
                OK(F(fmi2GetFMUstate)(c, &now));
                OK(F(fmi2SerializeFMUstate)(c, now, after, n));
                EXPECT(!memcmp(before, after, n), "a refused state (byte %zu) changed the instance", off);
                refused++;
            } else {
                double tl = 0;
                F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &tl);
                F(fmi2DoStep)(c, tl, 0.01, fmi2True);  /* any status, but an answer */
                taken++;
            }
            F(fmi2FreeFMUstate)(c, &probe);
            F(fmi2FreeFMUstate)(c, &now);
            OK(F(fmi2SetFMUstate)(c, st));  /* back to the good state for the next word */
        }
    }
    EXPECT(refused > 0, "no corrupt state was refused");
    printf("  corrupt states: %d refused, %d taken (a finite value in range)\n", refused, taken);
    F(fmi2FreeFMUstate)(c, &st);
    F(fmi2FreeInstance)(c);
    return 0;
}

static int cycles2(void) {
    long rss_warm = 0;
    for (int k = 0; k < 10000; k++) {
        fmi2Component c = running2();
        double t = 0;
        if (k % 10 == 0 && steps2(c, &t, 1)) return 1;
        F(fmi2Terminate)(c);
        F(fmi2FreeInstance)(c);
        if (k == 999) rss_warm = rss_kib();
    }
    long growth = rss_kib() - rss_warm;
    printf("  RSS after 1000 cycles %ld KiB, after 10000 %ld KiB\n", rss_warm, rss_warm + growth);
    EXPECT(growth < 1024, "resident memory grew %ld KiB over 9000 instantiate/free cycles", growth);
    return 0;
}

/* ================================================================================== FMI 3 */
static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String cat, fmi3String msg) {
    (void)env; (void)status; (void)cat;
    snprintf(last, sizeof last, "%s", msg);
}

static fmi3Instance new3(void) {
    fmi3Instance c = F(fmi3InstantiateCoSimulation)("misuse", token, resources3, fmi3False, fmi3False, fmi3False, fmi3False,
                                                    NULL, 0, NULL, logger3, NULL);
    if (!c) { fprintf(stderr, "instantiate failed: %s\n", last); exit(3); }
    return c;
}

static fmi3Instance running3(void) {
    fmi3Instance c = new3();
    if (F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0) || F(fmi3ExitInitializationMode)(c)) {
        fprintf(stderr, "initialisation failed: %s\n", last);
        exit(3);
    }
    return c;
}

static double get3(fmi3Instance c, unsigned vr) {
    double v = NAN;
    F(fmi3GetFloat64)(c, &vr, 1, &v, 1);
    return v;
}

static fmi3Status step3(fmi3Instance c, double t, double h, double *reached) {
    fmi3Boolean ev, term, early;
    double last_t = NAN;
    fmi3Status s = F(fmi3DoStep)(c, t, h, fmi3True, &ev, &term, &early, &last_t);
    if (reached) *reached = last_t;
    return s;
}

static int steps3(fmi3Instance c, double *t, int n) {
    for (int k = 0; k < n; k++, *t += 0.01)
        if (step3(c, *t, 0.01, NULL)) FAIL("doStep at t = %g failed: %s", *t, last);
    return 0;
}

static int swim3(void) {
    fmi3Instance c = running3();
    double t = 0, x0 = get3(c, VR_X);
    if (steps3(c, &t, 100)) return 1;
    double x = get3(c, VR_X);
    EXPECT(isfinite(x) && x != x0, "X went from %g to %g in 1 s", x0, x);
    printf("  X = %.6f at t = 1 s\n", x);
    OK(F(fmi3Terminate)(c));
    F(fmi3FreeInstance)(c);
    return 0;
}

static int null_instance3(void) {
    fmi3ValueReference vr = VR_X;
    double v;
    fmi3Int32 i;
    fmi3FMUState st = NULL;
    size_t n;
    fmi3Byte b[8];
    fmi3Boolean x;
    EXPECT(F(fmi3DoStep)(NULL, 0, 0.01, fmi3True, &x, &x, &x, &v) == fmi3Error, "doStep(NULL)");
    EXPECT(F(fmi3GetFloat64)(NULL, &vr, 1, &v, 1) == fmi3Error, "getFloat64(NULL)");
    EXPECT(F(fmi3SetFloat64)(NULL, &vr, 1, &v, 1) == fmi3Error, "setFloat64(NULL)");
    EXPECT(F(fmi3GetInt32)(NULL, &vr, 1, &i, 1) == fmi3Error, "getInt32(NULL)");
    EXPECT(F(fmi3GetBoolean)(NULL, &vr, 1, &x, 1) == fmi3Error, "getBoolean(NULL)");
    EXPECT(F(fmi3EnterInitializationMode)(NULL, fmi3False, 0, 0, fmi3False, 0) == fmi3Error, "enterInitializationMode(NULL)");
    EXPECT(F(fmi3ExitInitializationMode)(NULL) == fmi3Error, "exitInitializationMode(NULL)");
    EXPECT(F(fmi3EnterStepMode)(NULL) == fmi3Error, "enterStepMode(NULL)");
    EXPECT(F(fmi3Terminate)(NULL) == fmi3Error, "terminate(NULL)");
    EXPECT(F(fmi3Reset)(NULL) == fmi3Error, "reset(NULL)");
    EXPECT(F(fmi3GetFMUState)(NULL, &st) == fmi3Error, "getFMUState(NULL)");
    EXPECT(F(fmi3SetFMUState)(NULL, st) == fmi3Error, "setFMUState(NULL)");
    EXPECT(F(fmi3SerializedFMUStateSize)(NULL, st, &n) == fmi3Error, "serializedFMUStateSize(NULL)");
    EXPECT(F(fmi3DeserializeFMUState)(NULL, b, sizeof b, &st) == fmi3Error, "deserializeFMUState(NULL)");
    EXPECT(F(fmi3SetDebugLogging)(NULL, fmi3True, 0, NULL) == fmi3Error, "setDebugLogging(NULL)");
    EXPECT(F(fmi3EnterEventMode)(NULL) == fmi3Error, "enterEventMode(NULL)");
    F(fmi3FreeInstance)(NULL);
    fmi3Instance c = running3();
    REFUSED(F(fmi3GetFloat64)(c, NULL, 1, &v, 1), fmi3Error, "NULL");
    REFUSED(F(fmi3SetFloat64)(c, &vr, 1, NULL, 1), fmi3Error, "NULL");
    REFUSED(F(fmi3GetFMUState)(c, NULL), fmi3Error, "NULL");
    F(fmi3FreeInstance)(c);
    return 0;
}

static int nan_time3(void) {
    fmi3Instance c = running3();
    double t = 0;
    REFUSED(step3(c, NAN, 0.01, NULL), fmi3Error, "not a finite number");
    REFUSED(step3(c, -INFINITY, 0.01, NULL), fmi3Error, "not a finite number");
    REFUSED(step3(c, 0.5, 0.01, NULL), fmi3Error, "but the FMU is at t = 0");
    REFUSED(step3(c, 0, -0.01, NULL), fmi3Error, "must be positive");
    if (steps3(c, &t, 3)) return 1;
    F(fmi3FreeInstance)(c);
    return 0;
}

static int modes3(void) {
    fmi3Instance c = new3();
    double t = 0, v, reached;
    fmi3ValueReference vr = VR_F;
    REFUSED(step3(c, 0, 0.01, NULL), fmi3Error, "not in step mode");
    REFUSED(F(fmi3ExitInitializationMode)(c), fmi3Error, "not in initialization mode");
    REFUSED(F(fmi3EnterStepMode)(c), fmi3Error, "only in step mode");
    OK(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0));
    REFUSED(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0), fmi3Error, "only once");
    OK(F(fmi3ExitInitializationMode)(c));
    double x0 = get3(c, VR_X);
    if (steps3(c, &t, 50)) return 1;
    double x = get3(c, VR_X);
    EXPECT(x != x0, "the fish did not move (X = %g)", x);
    REFUSED(F(fmi3ExitInitializationMode)(c), fmi3Error, "not in initialization mode");
    EXPECT(get3(c, VR_X) == x, "X changed from %.17g to %.17g", x, get3(c, VR_X));
    REFUSED(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 3.0, fmi3False, 0), fmi3Error, "fmi3EnterInitializationMode");
    REFUSED(step3(c, t + 3.0, 0.01, NULL), fmi3Error, "but the FMU is at");  /* the time base did not move */
    OK(step3(c, t, 0.01, &reached));
    t += 0.01;
    EXPECT(fabs(reached - t) < 1e-9, "lastSuccessfulTime %g, host at %g", reached, t);
    OK(F(fmi3Terminate)(c));
    x = get3(c, VR_X);
    REFUSED(step3(c, t, 0.01, NULL), fmi3Error, "not in step mode");
    v = 1.0;
    REFUSED(F(fmi3SetFloat64)(c, &vr, 1, &v, 1), fmi3Error, "before terminate");
    REFUSED(F(fmi3ExitInitializationMode)(c), fmi3Error, "not in initialization mode");
    REFUSED(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0, fmi3False, 0), fmi3Error, "fmi3EnterInitializationMode");
    REFUSED(F(fmi3EnterStepMode)(c), fmi3Error, "fmi3EnterStepMode");
    REFUSED(F(fmi3Terminate)(c), fmi3Error, "already terminated");
    EXPECT(get3(c, VR_X) == x, "X changed after terminate");
    OK(F(fmi3Reset)(c));
    OK(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0));
    OK(F(fmi3ExitInitializationMode)(c));
    t = 0;
    if (steps3(c, &t, 2)) return 1;
    F(fmi3FreeInstance)(c);
    return 0;
}

static int step_limits3(void) {
    fmi3Instance c = new3();
    fmi3ValueReference dt = VR_DT;
    double v = 1e9, t = 0, reached;
    REFUSED(F(fmi3SetFloat64)(c, &dt, 1, &v, 1), fmi3Error, "dt = 1e+09 s is above");
    F(fmi3FreeInstance)(c);
    c = running3();
    REFUSED(step3(c, 0, 1e6, NULL), fmi3Error, "the limit is 1e+09");
    if (steps3(c, &t, 1)) return 1;
    F(fmi3FreeInstance)(c);
    c = new3();
    v = 0.02;
    OK(F(fmi3SetFloat64)(c, &dt, 1, &v, 1));
    OK(F(fmi3EnterInitializationMode)(c, fmi3False, 0, 0.0, fmi3False, 0));
    OK(F(fmi3ExitInitializationMode)(c));
    double x0 = get3(c, VR_X);
    t = 0;
    if (steps3(c, &t, 29)) return 1;
    OK(step3(c, t, 0.01, &reached));
    EXPECT(fabs(reached - 0.3) < 1e-12, "30 steps of 0.01 s at dt = 0.02 s ended at t = %.17g", reached);
    EXPECT(get3(c, VR_X) != x0, "the fish did not move at dt = 0.02 s");
    F(fmi3FreeInstance)(c);
    return 0;
}

static int corrupt_state3(void) {
    fmi3Instance c = running3();
    double t = 0;
    if (steps3(c, &t, 20)) return 1;
    fmi3FMUState st = NULL;
    size_t n = 0;
    OK(F(fmi3GetFMUState)(c, &st));
    OK(F(fmi3SerializedFMUStateSize)(c, st, &n));
    fmi3Byte *good = malloc(n), *bad = malloc(n), *before = malloc(n), *after = malloc(n);
    OK(F(fmi3SerializeFMUState)(c, st, good, n));
    const uint64_t values[] = {0x7ff8000000000000ULL, 0xffffffffffffffffULL, 0x7fefffffffffffffULL,
                               0x000000007fffffffULL, 0x8000000000000000ULL, 0x4059000000000000ULL};
    int refused = 0, taken = 0;
    for (size_t off = 24; off + 8 <= n; off += 8) {
        for (size_t k = 0; k < sizeof values / sizeof *values; k++) {
            memcpy(bad, good, n);
            memcpy(bad + off, &values[k], 8);
            fmi3FMUState probe = NULL, now = NULL;
            OK(F(fmi3GetFMUState)(c, &now));
            OK(F(fmi3SerializeFMUState)(c, now, before, n));
            fmi3Status s = F(fmi3DeserializeFMUState)(c, bad, n, &probe);
            if (s == fmi3OK) s = F(fmi3SetFMUState)(c, probe);
            if (s != fmi3OK) {
                EXPECT(s == fmi3Error, "a corrupt word at byte %zu gave status %d", off, s);
                EXPECT(strstr(last, "corrupt") || strstr(last, "not a state"), "refused without saying why: %s", last);
                OK(F(fmi3GetFMUState)(c, &now));
                OK(F(fmi3SerializeFMUState)(c, now, after, n));
                EXPECT(!memcmp(before, after, n), "a refused state (byte %zu) changed the instance", off);
                refused++;
            } else {
                fmi3Boolean ev, term, early;
                double reached;
                F(fmi3DoStep)(c, t, 0.01, fmi3True, &ev, &term, &early, &reached);
                taken++;
            }
            F(fmi3FreeFMUState)(c, &probe);
            F(fmi3FreeFMUState)(c, &now);
            OK(F(fmi3SetFMUState)(c, st));
        }
    }
    EXPECT(refused > 0, "no corrupt state was refused");
    printf("  corrupt states: %d refused, %d taken (a finite value in range)\n", refused, taken);
    F(fmi3FreeFMUState)(c, &st);
    F(fmi3FreeInstance)(c);
    return 0;
}

static int cycles3(void) {
    long rss_warm = 0;
    for (int k = 0; k < 10000; k++) {
        fmi3Instance c = running3();
        double t = 0;
        if (k % 10 == 0 && steps3(c, &t, 1)) return 1;
        F(fmi3Terminate)(c);
        F(fmi3FreeInstance)(c);
        if (k == 999) rss_warm = rss_kib();
    }
    long growth = rss_kib() - rss_warm;
    printf("  RSS after 1000 cycles %ld KiB, after 10000 %ld KiB\n", rss_warm, rss_warm + growth);
    EXPECT(growth < 1024, "resident memory grew %ld KiB over 9000 instantiate/free cycles", growth);
    return 0;
}

/* ================================================================================== driver */
typedef struct { const char *name; int (*run[2])(void); unsigned timeout; } Case;
static const Case CASES[] = {
    {"swim", {swim2, swim3}, 300},
    {"null_instance", {null_instance2, null_instance3}, 10},
    {"nan_time", {nan_time2, nan_time3}, 10},
    {"modes", {modes2, modes3}, 20},
    {"step_limits", {step_limits2, step_limits3}, 20},
    {"corrupt_state", {corrupt_state2, corrupt_state3}, 120},
    {"cycles", {cycles2, cycles3}, 120},
};

int main(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: %s FMI BINARY TOKEN VR_X VR_F VR_DT CASE...\n", argv[0]);
        return 2;
    }
    int fmi = atoi(argv[1]);
    token = argv[3];
    VR_X = (unsigned)atoi(argv[4]);
    VR_F = (unsigned)atoi(argv[5]);
    VR_DT = (unsigned)atoi(argv[6]);
    /* <fmu>/binaries/<platform>/<name>.so -> <fmu>/resources */
    char root[4096];
    snprintf(root, sizeof root, "%s", argv[2]);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(root, '/');
        if (slash) *slash = 0;
    }
    snprintf(resources2, sizeof resources2, "file://%s/resources", root);
    snprintf(resources3, sizeof resources3, "%s/resources/", root);
    if (!(lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "cannot load %s: %s\n", argv[2], dlerror());
        return 2;
    }
    int failed = 0;
    for (int a = 7; a < argc; a++) {
        const Case *cs = NULL;
        for (size_t k = 0; k < sizeof CASES / sizeof *CASES; k++)
            if (!strcmp(CASES[k].name, argv[a])) cs = &CASES[k];
        if (!cs) {
            printf("%s: FAIL no such case\n", argv[a]);
            failed++;
            continue;
        }
        fflush(stdout);
        int pipefd[2];
        if (pipe(pipefd)) return 2;
        pid_t pid = fork();
        if (pid == 0) {  /* the child runs the case; its verdict comes back through the pipe */
            close(pipefd[0]);
            alarm(cs->timeout);
            int bad = cs->run[fmi == 3]();
            dprintf(pipefd[1], "%s%s", bad ? "FAIL " : "ok", bad ? why : "");
            close(pipefd[1]);
            exit(0);  /* a normal exit: a crash in the FMU's teardown at host exit is a failure too */
        }
        close(pipefd[1]);
        char verdict[sizeof why + 8] = {0};
        ssize_t got = 0, r;
        while ((r = read(pipefd[0], verdict + got, sizeof verdict - 1 - got)) > 0) got += r;
        close(pipefd[0]);
        int status = 0;
        waitpid(pid, &status, 0);
        if (WIFSIGNALED(status) && got && !strncmp(verdict, "ok", 2)) {
            printf("%s: CRASH at exit: signal %d (%s)\n", cs->name, WTERMSIG(status), strsignal(WTERMSIG(status)));
            failed++;
        } else if (WIFSIGNALED(status)) {
            printf("%s: CRASH signal %d (%s)\n", cs->name, WTERMSIG(status), strsignal(WTERMSIG(status)));
            failed++;
        } else if (!got || WEXITSTATUS(status)) {
            printf("%s: FAIL the case ended without a verdict (exit status %d)\n", cs->name, WEXITSTATUS(status));
            failed++;
        } else {
            printf("%s: %s\n", cs->name, verdict);
            failed += strncmp(verdict, "ok", 2) != 0;
        }
    }
    return failed ? 1 : 0;
}
