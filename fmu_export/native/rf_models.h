/* The two builds of the model an FMU carries, and the pick between them (rf_models.c).
 * Both are rf_model.c of one diagram on the same rf_model struct: the portable one (plain C99) and,
 * where the FMU was built with RF_FMU_LANES, the lane-packed one (rf_model_lanes.c: AVX2 + FMA,
 * one member's isomorphic parts in 4-lane vectors, libm calls through libmvec's AVX2 kernels),
 * which is the code of the C simulator itself.  An instance runs the lane-packed one when the CPU
 * has AVX2 and FMA (detected at run time) unless ROBOFISH_FMU_PORTABLE is set (not "" or "0"). */
#ifndef RF_MODELS_H
#define RF_MODELS_H

#include "rf_model.h"

typedef struct {
    void (*init)(rf_model *m);
    void (*refresh)(rf_model *m);
    int (*advance_to)(rf_model *m, double t_end);
    void (*failure_cause)(const rf_model *m, char *buf, int n);
    const char *name;
} rf_model_ops;

enum { RF_PORTABLE, RF_LANES };
extern const rf_model_ops RF_MODELS[2];

/* RF_LANES or RF_PORTABLE for a new instance on this CPU and environment */
int rf_model_pick(void);

#endif
