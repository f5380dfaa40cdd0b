/* robofish FMU core: the variable table and the instance behaviour shared by the FMI 2 and FMI 3
 * faces.  Generic: it knows the model only through rf_model.h (generated from the block graph) and
 * the tables in rf_fmu_vars.c (generated from the same Layout as the Python-backed FMU's variables). */
#ifndef RF_FMU_H
#define RF_FMU_H

#include <stddef.h>
#include <stdint.h>
#include "rf_models.h"

enum rf_kind { RF_K_INPUT, RF_K_OUTPUT, RF_K_PARAM, RF_K_POSE, RF_K_DT, RF_K_SEED, RF_K_LOCAL, RF_K_TIME, RF_K_STATUS,
               RF_K_STATE, RF_K_DERIV };

/* The FMI states an instance can be in: co-simulation (FMI 2.0 section 4.2.4, FMI 3.0 section 4.2)
 * and Model Exchange (event and continuous-time mode, FMI 2.0 section 3.2.3, FMI 3.0 section 3.2);
 * a failed step (divergence) or initialisation puts it in RF_ERROR, from which only get, getFMUstate,
 * setFMUstate, terminate, reset and free are accepted. */
enum rf_mode { RF_INSTANTIATED, RF_INIT_MODE, RF_STEP_MODE, RF_TERMINATED, RF_ERROR, RF_EVENT_MODE, RF_CT_MODE,
               RF_NMODES };
/* The calls whose order the standard prescribes. */
enum rf_call { RF_C_SETUP, RF_C_ENTER_INIT, RF_C_EXIT_INIT, RF_C_ENTER_STEP, RF_C_GET, RF_C_SET, RF_C_DO_STEP,
               RF_C_TERMINATE, RF_C_GET_STATE, RF_C_SET_STATE, RF_C_ENTER_EVENT, RF_C_UPDATE_DISCRETE,
               RF_C_ENTER_CT, RF_C_COMPLETED_STEP, RF_C_SET_TIME, RF_C_SET_STATES, RF_C_GET_DERIVATIVES,
               RF_C_GET_STATES, RF_C_DIRECTIONAL };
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
/* the interfaces this FMU has (RF_CS | RF_ME), its continuous states (RF_NCS of them: x[RF_CS_INDEX[k]])
 * and, per value reference, its column among the knowns and its row among the unknowns of the
 * derivatives (rf_deriv.h; -1: none) */
enum { RF_CS = 1, RF_ME = 2 };
extern const int RF_INTERFACES, RF_NCS, RF_CS_INDEX[];
extern const char *const RF_STATE_NAME[];
extern const int RF_VAR_COLUMN[], RF_VAR_ROW[];

#define RF_MSG 400

/* Everything an FMU state holds, plain data (get/set state and serialisation copy it whole). */
typedef struct {
    uint64_t magic, size, token;
    rf_model m;
    int model;                      /* RF_PORTABLE | RF_LANES: the build this instance runs (rf_models.h) */
    double t_start;
    double pose[12];
    int mode;                       /* enum rf_mode */
    int me;                         /* 1: a Model Exchange instance (the host integrates), 0: co-simulation */
    int initialised, failed, dirty; /* initialised: exitInitializationMode has run */
    int refused_vr;                 /* input whose last value was refused (-1: none) */
    char refused[RF_MSG], failure[RF_MSG];
} rf_fmu_state;

void rf_fmu_start(rf_fmu_state *s, int me);
/* the signals recomputed if a value they depend on was set */
void rf_fmu_fresh(rf_fmu_state *s);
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

/* Model Exchange (rf_me.c): the host integrates the continuous states; the sampled blocks are time
 * events.  0: done; 1: refused, with the reason in msg. */
void rf_fmu_enter_event(rf_fmu_state *s);
void rf_fmu_enter_ct(rf_fmu_state *s);
int rf_fmu_set_time(rf_fmu_state *s, double t, char *msg);
int rf_fmu_set_states(rf_fmu_state *s, const double *x, size_t n, char *msg);
int rf_fmu_get_states(const rf_fmu_state *s, double *x, size_t n, char *msg);
int rf_fmu_get_derivatives(rf_fmu_state *s, double *dx, size_t n, char *msg);
int rf_fmu_nominals(double *x, size_t n, char *msg);
/* the sample hits due now; *next_defined, *next: the next one (host time) */
int rf_fmu_update_discrete(rf_fmu_state *s, int *next_defined, double *next, char *msg);
/* 0 ok; 1: a continuous state is no longer finite (msg names it) */
int rf_fmu_completed_step(rf_fmu_state *s, char *msg);
/* d unknowns = J d knowns (adjoint 0; seed: nk values, out: nu) or d knowns = d unknowns^T J (adjoint
 * 1; seed: nu values, out: nk), from the generated tangent and adjoint code (rf_deriv.c) */
int rf_fmu_derivative(rf_fmu_state *s, const unsigned *unknowns, size_t nu, const unsigned *knowns, size_t nk,
                      const double *seed, double *out, int adjoint, const char *fn, char *msg);
const char *rf_fmu_model_name(const rf_fmu_state *s);

#endif
