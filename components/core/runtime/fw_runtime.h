/* frictwin runtime: the FMI-independent part shared by every generated model.
 *
 * A model is a value array v[] indexed by value reference, plus internal slots after the
 * declared variables (time, step-size proposal, extrapolation memory). Real, Integer, Boolean
 * and Enumeration variables are numbers in v[]; String variables live in text[] (same index):
 * parameters and inputs own a copy, outputs point to a literal or to such a copy and are
 * recomputed by the generated texts() whenever they are read. An FMU state snapshot is v[]
 * plus the owned strings (fw_state.c).
 * Generated model code (model.c) provides one FwModel; the FMI 2 and FMI 3 layers
 * (fw_fmi2.c, fw_fmi3.c) translate the standard calls onto the functions below, which check
 * the call against the mode with the one table in fw_fmi.h (generated at build time from
 * components/core/fmi.py, like the variable kinds and log categories).
 * The Python stepper (components/core/stepper.py) implements the same algorithm with the
 * same floating-point operations in the same order; tests check they agree bit for bit.
 */
#ifndef FW_RUNTIME_H
#define FW_RUNTIME_H

#include <stddef.h>

#include "fw_fmi.h"

#if defined(__GNUC__) || defined(__clang__)
#define FW_HIDDEN __attribute__((visibility("hidden")))
#define FW_PRINTF(fmt, first) __attribute__((format(printf, fmt, first)))
#define FW_COLD __attribute__((cold)) /* error paths: laid out away from the step's code */
#else
#define FW_HIDDEN
#define FW_PRINTF(fmt, first)
#define FW_COLD
#endif

typedef enum { FW_OK = 0, FW_WARNING = 1, FW_DISCARD = 2, FW_ERROR = 3, FW_FATAL = 4 } FwStatus;

typedef enum { FW_INTEGRATOR_NONE = 0, FW_INTEGRATOR_DOPRI5 = 1, FW_INTEGRATOR_EULER = 2 } FwIntegrator;

typedef struct {
    const char *name;
    char kind;    /* FW_KIND_* */
    char type;    /* FW_TYPE_* */
    char bounded; /* 1: an importer may set only values in [min, max]; Integer outputs must stay in it */
    double min, max;
    const char *text_start; /* String parameters and inputs: the start value */
} FwVariable;

typedef struct {
    const char *name;
    const char *token;
    size_t n_variables; /* variables, value references 0 .. n_variables-1 */
    size_t n_declared;  /* the declared ones first; then der(x) and event indicators, computed when read */
    size_t n_values;    /* n_variables plus internal slots */
    const FwVariable *variables;
    size_t n_states;
    const unsigned *states; /* value references of the continuous states */
    size_t n_extrapolated;
    const unsigned *extrapolated; /* value references of extrapolated inputs */
    size_t n_initial_inputs;
    const unsigned *initial_inputs; /* value references of the inputs the initial values depend on */
    FwIntegrator integrator;
    double default_tolerance;
    int vr_max_tolerance; /* the parameter bounding the tolerance, -1 if none */
    int model_exchange;   /* 1: the Model Exchange interface is provided */
    size_t n_indicators;  /* event indicators (Model Exchange) */
    /* internal slots */
    unsigned slot_time, slot_hprop, slot_tolerance, slot_have_prev, slot_t_prev;
    unsigned slot_init_given, slot_init_pending, slot_extrap;
    /* generated equations */
    void (*start_values)(double *v);
    void (*initialize)(double *v, double t);
    void (*derivatives)(const double *v, double t0, double s, const double *x, double *dx);
    void (*indicators)(const double *v, double t0, double s, const double *x, double *z);
    void (*outputs)(double *v, double t);
    void (*update)(double *v, double t);
    void (*texts)(const double *v, const char **s); /* String outputs from v[] and the owned strings */
} FwModel;

typedef struct FwInstance FwInstance;
typedef void (*FwLogFunction)(FwInstance *inst, FwStatus status, const char *category,
                              const char *message);

struct FwInstance {
    const FwModel *model;
    double *v;
    const char **text; /* String variables by value reference (see above), NULL elsewhere */
    double *work;      /* integrator scratch */
    unsigned *checked[2]; /* value references check_values looks at: [0] computed, [1] set by the importer */
    size_t n_checked[2];
    char *name;
    FwMode mode;
    int model_exchange; /* instantiated for Model Exchange */
    int dirty; /* inputs, parameters, time or states changed since outputs were computed */
    int logging_on;
    FwLogFunction log;
    void *env;      /* importer's environment pointer */
    void *callbacks; /* FMI-version specific */
};

typedef struct {
    FwMode mode;
    int dirty;
    double *v;
    char **text; /* copies of the owned strings */
} FwState;

FW_HIDDEN extern const FwModel fw_model;

FW_HIDDEN FwInstance *fw_instantiate(const char *name, FwLogFunction log, void *env, void *callbacks,
                                     int logging_on);
FW_HIDDEN void fw_free(FwInstance *inst);
FW_HIDDEN void fw_log(FwInstance *inst, FwStatus status, const char *category, const char *fmt, ...) FW_PRINTF(4, 5);
FW_HIDDEN FwStatus fw_check_token(FwInstance *inst, const char *token);
FW_HIDDEN FwStatus fw_setup(FwInstance *inst, int tolerance_defined, double tolerance, double start_time);
FW_HIDDEN FwStatus fw_enter_initialization(FwInstance *inst);
FW_HIDDEN FwStatus fw_exit_initialization(FwInstance *inst);
FW_HIDDEN FwStatus fw_terminate(FwInstance *inst);
FW_HIDDEN FwStatus fw_reset(FwInstance *inst);
/* get and set numbers of the types listed in `types` (FW_TYPE_* characters), and strings */
FW_HIDDEN FwStatus fw_get(FwInstance *inst, const unsigned vr[], size_t n, double values[], const char *types);
FW_HIDDEN FwStatus fw_set(FwInstance *inst, const unsigned vr[], size_t n, const double values[], const char *types);
FW_HIDDEN FwStatus fw_get_strings(FwInstance *inst, const unsigned vr[], size_t n, const char *values[]);
FW_HIDDEN FwStatus fw_set_strings(FwInstance *inst, const unsigned vr[], size_t n, const char *const values[]);
FW_HIDDEN int fw_owns_text(const FwVariable *var);
FW_HIDDEN char *fw_strdup(const char *text);
FW_HIDDEN int fw_to_int32(double x);
FW_HIDDEN FwStatus fw_do_step(FwInstance *inst, double t, double h);
/* Model Exchange (fw_model_exchange.c): the importer integrates the states */
FW_HIDDEN FwStatus fw_me_enter_event(FwInstance *inst);
FW_HIDDEN FwStatus fw_me_enter_continuous(FwInstance *inst);
FW_HIDDEN FwStatus fw_me_update_discrete(FwInstance *inst);
FW_HIDDEN FwStatus fw_me_set_time(FwInstance *inst, double t);
FW_HIDDEN FwStatus fw_me_set_states(FwInstance *inst, const double x[], size_t n);
FW_HIDDEN FwStatus fw_me_get_states(FwInstance *inst, double x[], size_t n);
FW_HIDDEN FwStatus fw_me_get_derivatives(FwInstance *inst, double dx[], size_t n);
FW_HIDDEN FwStatus fw_me_get_indicators(FwInstance *inst, double z[], size_t n);
FW_HIDDEN FwStatus fw_me_get_nominals(FwInstance *inst, double x[], size_t n);
FW_HIDDEN FwStatus fw_me_completed_step(FwInstance *inst);
/* shared with fw_model_exchange.c */
FW_HIDDEN FwStatus fw_fail(FwInstance *inst, const char *category, const char *fmt, ...) FW_PRINTF(3, 4) FW_COLD;
FW_HIDDEN FwStatus fw_check_values(FwInstance *inst, const char *what, int set_by_importer);
FW_HIDDEN void fw_initial_values(FwInstance *inst);
/* advance x (the continuous states) from s = 0 to s = H of the step from t0; 0 on success */
FW_HIDDEN int fw_dopri5(FwInstance *inst, double t0, double H, double *x);
FW_HIDDEN int fw_euler(FwInstance *inst, double t0, double H, double *x);
FW_HIDDEN FwStatus fw_state_get(FwInstance *inst, FwState **state);
FW_HIDDEN FwStatus fw_state_set(FwInstance *inst, const FwState *state);
FW_HIDDEN void fw_state_free(FwState *state);
FW_HIDDEN size_t fw_state_size(const FwInstance *inst, const FwState *state);
FW_HIDDEN FwStatus fw_state_serialize(FwInstance *inst, const FwState *state, unsigned char *out, size_t size);
FW_HIDDEN FwStatus fw_state_deserialize(FwInstance *inst, const unsigned char *in, size_t size, FwState **state);
FW_HIDDEN FwStatus fw_not_supported(FwInstance *inst, const char *function) FW_COLD;

/* helpers called by generated equations (same definitions in components/core/pyruntime.py) */
FW_HIDDEN double fw_sign(double x);
FW_HIDDEN double fw_lncosh(double x);
FW_HIDDEN double fw_saturate(double u, double limit);
FW_HIDDEN double fw_quantize(double x, double quantum);
FW_HIDDEN double fw_gauss(double seed, double k);

#endif
