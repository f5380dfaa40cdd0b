/* robofish FMU core: the variable table and the instance behaviour shared by the FMI 2 and FMI 3
 * faces.  Generic: it knows the model only through rf_model.h (generated from the block graph) and
 * the tables in rf_fmu_vars.c (generated from the same Layout as the Python-backed FMU's variables). */
#ifndef RF_FMU_H
#define RF_FMU_H

#include <stddef.h>
#include <stdint.h>
#include "rf_models.h"

enum rf_kind { RF_K_INPUT, RF_K_OUTPUT, RF_K_PARAM, RF_K_POSE, RF_K_DT, RF_K_SEED, RF_K_LOCAL, RF_K_TIME, RF_K_STATUS };

/* The FMI co-simulation states an instance can be in (FMI 2.0 section 4.2.4, FMI 3.0 section 4.2);
 * a failed step (divergence) or initialisation puts it in RF_ERROR, from which only get, getFMUstate,
 * setFMUstate, terminate, reset and free are accepted. */
enum rf_mode { RF_INSTANTIATED, RF_INIT_MODE, RF_STEP_MODE, RF_TERMINATED, RF_ERROR, RF_NMODES };
/* The calls whose order the standard prescribes. */
enum rf_call { RF_C_SETUP, RF_C_ENTER_INIT, RF_C_EXIT_INIT, RF_C_ENTER_STEP, RF_C_GET, RF_C_SET, RF_C_DO_STEP,
               RF_C_TERMINATE, RF_C_GET_STATE, RF_C_SET_STATE };
/* at most this many RK4 steps in one doStep, as the CLI allows per run (robofish.validate.MAX_STEPS) */
#define RF_MAX_STEPS 1e9

typedef struct {
    const char *name, *unit;
    int kind;          /* enum rf_kind */
    int index;         /* input number | signal index | parameter element | pose key */
    double scale;      /* output channel = y[index] * scale */
    double min, max;   /* bounds checked on set (-inf/inf: none) */
    int integer;       /* an Integer (FMI 2) / Int32 (FMI 3) variable */
    int fixed;         /* settable only before initialisation */
    int nchoices;
    const double *choices;
} rf_var;

extern const rf_var RF_VARS[];
extern const int RF_NVARS;
extern const char RF_TOKEN[];            /* the GUID / instantiation token */
extern const int RF_POSE_OFFSET[4];      /* state offsets of position, q, V, omega (-1: no rigid body) */
extern const double RF_POSE_START[12];
extern const double RF_INPUT_START[];       /* start of every system input (RF_NU) */
/* period and offset of every sampled block, as in rf_model.c (RF_NSAMPLE_TABLE of them; -1: unknown) */
extern const double RF_SAMPLE_PERIOD[], RF_SAMPLE_OFFSET[];
extern const int RF_NSAMPLE_TABLE;

#define RF_MSG 400

/* Everything an FMU state holds, plain data (get/set state and serialisation copy it whole). */
typedef struct {
    uint64_t magic, size, token;
    rf_model m;
    int model;                      /* RF_PORTABLE | RF_LANES: the build this instance runs (rf_models.h) */
    double t_start;
    double pose[12];
    int mode;                       /* enum rf_mode */
    int initialised, failed, dirty; /* initialised: exitInitializationMode has run */
    int refused_vr;                 /* input whose last value was refused (-1: none) */
    char refused[RF_MSG], failure[RF_MSG];
} rf_fmu_state;

void rf_fmu_start(rf_fmu_state *s);
/* 0: call may be made in the instance's mode; 1: refused, with msg naming the call (fn) and the mode */
int rf_fmu_may(const rf_fmu_state *s, int call, const char *fn, char *msg);
void rf_fmu_enter_init(rf_fmu_state *s);
void rf_fmu_terminate(rf_fmu_state *s);
void rf_fmu_set_start_time(rf_fmu_state *s, double t_start);
/* 0: done; 1: refused, with the reason in msg (naming the variable and the time) */
/* status: the face's fmu_status (3 after a refused call; reading it clears it) */
int rf_fmu_get(rf_fmu_state *s, unsigned vr, int integer, double *value, int *status, char *msg);
int rf_fmu_set(rf_fmu_state *s, unsigned vr, int integer, double value, char *msg);
int rf_fmu_exit_init(rf_fmu_state *s, char *msg);
int rf_fmu_do_step(rf_fmu_state *s, double t, double h, char *msg);
/* 0: the state is one this FMU can be in; 1: it is not (msg says which field is wrong) */
int rf_fmu_check_state(const rf_fmu_state *s, char *msg);
int rf_fmu_restore(rf_fmu_state *s, const void *data, size_t size, char *msg);
int rf_fmu_save(const rf_fmu_state *s, void **state);   /* into *state (allocated if NULL); 1: no memory */
int rf_fmu_deserialize(const void *bytes, size_t size, void **state, char *msg);
double rf_fmu_time(const rf_fmu_state *s);
const char *rf_fmu_model_name(const rf_fmu_state *s);

#endif
