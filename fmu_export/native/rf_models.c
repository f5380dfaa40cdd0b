/* The pick between the FMU's two builds of the model (see rf_models.h). */
#include <stdlib.h>
#include <string.h>
#include "rf_models.h"

#ifdef RF_FMU_LANES
void rf_lanes_init(rf_model *m);
void rf_lanes_refresh(rf_model *m);
int rf_lanes_advance_to(rf_model *m, double t_end);
void rf_lanes_failure_cause(const rf_model *m, char *buf, int n);
#define RF_SECOND {rf_lanes_init, rf_lanes_refresh, rf_lanes_advance_to, rf_lanes_failure_cause, \
                   "lane-packed (AVX2 + FMA, as the C simulator)"}
#else  /* built from the sources alone (fmpy compile, cmake): the portable model only */
#define RF_SECOND {rf_init, rf_refresh, rf_advance_to, rf_failure_cause, "portable (no lane-packed build)"}
#endif

const rf_model_ops RF_MODELS[2] = {
    {rf_init, rf_refresh, rf_advance_to, rf_failure_cause, "portable"},
    RF_SECOND,
};

int rf_model_pick(void) {
    const char *force = getenv("ROBOFISH_FMU_PORTABLE");
    if (force && *force && strcmp(force, "0")) return RF_PORTABLE;
#if defined(RF_FMU_LANES) && (defined(__x86_64__) || defined(__i386__))
    __builtin_cpu_init();  /* the host may call us before constructors ran */
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return RF_LANES;
#endif
    return RF_PORTABLE;
}
