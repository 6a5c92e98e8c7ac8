/* frictwin runtime: instance life cycle, get/set, doStep, helpers (integrators: fw_integrators.c,
 * FMU state: fw_state.c, Model Exchange: fw_model_exchange.c).
 * Written once; every generated model links it. See fw_runtime.h. */
#include "fw_runtime.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define M (inst->model)

/* ---------------------------------------------------------------- helpers ---- */

double fw_sign(double x) { return (double)((x > 0.0) - (x < 0.0)); }

double fw_lncosh(double x) {
    double a = fabs(x);
    return a + log1p(exp(-2.0 * a)) - 0.6931471805599453;
}

double fw_saturate(double u, double limit) {
    if (limit <= 0.0) return u;
    if (u > limit) return limit;
    if (u < -limit) return -limit;
    return u;
}

double fw_quantize(double x, double quantum) {
    if (quantum <= 0.0) return x;
    return quantum * floor(x / quantum + 0.5);
}

static uint64_t splitmix(uint64_t z) {
    z += UINT64_C(0x9E3779B97F4A7C15);
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* standard normal sample number k of the stream `seed` (counter based, Box-Muller) */
double fw_gauss(double seed, double k) {
    uint64_t key = splitmix(splitmix((uint64_t)(int64_t)seed) ^ (uint64_t)(int64_t)k);
    double u1 = (double)((splitmix(key ^ UINT64_C(1)) >> 11) + 1) * 1.1102230246251565e-16;
    double u2 = (double)(splitmix(key ^ UINT64_C(2)) >> 11) * 1.1102230246251565e-16;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

/* ---------------------------------------------------------------- logging ---- */

void fw_log(FwInstance *inst, FwStatus status, const char *category, const char *fmt, ...) {
    char message[1024];
    va_list args;
    if (!inst || !inst->log) return;
    if (status == FW_OK && !inst->logging_on) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->log(inst, status, category, message);
}

/* log an error under `category` (FW_LOG_DIVERGENCE: a computed value became non-finite or the
 * integrator failed; FW_LOG_ERROR: anything else) and leave the instance in error mode */
FwStatus fw_fail(FwInstance *inst, const char *category, const char *fmt, ...) {
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    fw_log(inst, FW_ERROR, category, "%s", message);
    inst->mode = FW_MODE_ERROR;
    return FW_ERROR;
}

FwStatus fw_not_supported(FwInstance *inst, const char *function) {
    fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s is not supported by %s", function, M->name);
    return FW_ERROR;
}

int fw_to_int32(double x) {
    if (!(x > FW_INT32_MIN)) return x == x ? (int)FW_INT32_MIN : 0;
    return x < FW_INT32_MAX ? (int)x : (int)FW_INT32_MAX;
}

char *fw_strdup(const char *text) {
    char *copy = (char *)malloc(strlen(text) + 1);
    if (copy) strcpy(copy, text);
    return copy;
}

/* String parameters and inputs own a copy of their value; String outputs point to one */
int fw_owns_text(const FwVariable *var) {
    return var->type == FW_TYPE_STRING && var->kind != FW_KIND_OUTPUT && var->kind != FW_KIND_LOCAL;
}

/* ---------------------------------------------------------------- life cycle -- */

/* the start values; 0 if a string could not be allocated */
static int clear(FwInstance *inst) {
    size_t i;
    int ok = 1;
    for (i = 0; i < M->n_values; i++) inst->v[i] = 0.0;
    M->start_values(inst->v);
    for (i = 0; i < M->n_variables; i++) {
        if (!fw_owns_text(&M->variables[i])) continue;
        free((void *)inst->text[i]);
        inst->text[i] = fw_strdup(M->variables[i].text_start ? M->variables[i].text_start : "");
        ok = ok && inst->text[i];
    }
    inst->v[M->slot_tolerance] = M->default_tolerance;
    inst->mode = FW_MODE_INSTANTIATED;
    inst->dirty = 1;
    return ok;
}

static int is_set_by_importer(char kind) {
    return kind == FW_KIND_INPUT || kind == FW_KIND_FIXED || kind == FW_KIND_TUNABLE;
}

/* the numbers check_values looks at, listed once into `list` (room for n_declared): set_by_importer
 * 1 (inputs and parameters) or 0 (the computed outputs and locals) */
static void list_checked(FwInstance *inst, int set_by_importer, unsigned *list) {
    size_t i, n = 0;
    for (i = 0; i < M->n_declared; i++) { /* der(x) and event indicators are computed when read */
        const FwVariable *var = &M->variables[i];
        if (is_set_by_importer(var->kind) == set_by_importer && var->kind != FW_KIND_TIME &&
            var->type != FW_TYPE_STRING)
            list[n++] = (unsigned)i;
    }
    inst->checked[set_by_importer] = list;
    inst->n_checked[set_by_importer] = n;
}

/* One allocation per instance, what a step touches first: the instance, v[], the integrator's
 * scratch, the lists check_values walks; then the strings' pointers and the name. */
FwInstance *fw_instantiate(const char *name, FwLogFunction log, void *env, void *callbacks,
                           int logging_on) {
    const FwModel *model = &fw_model;
    const char *given = name ? name : "";
    const size_t n_work = 10 * model->n_states + model->n_indicators + 1;
    const size_t n_list = model->n_declared + 1;
    char *block = (char *)calloc(1, sizeof(FwInstance) + (model->n_values + n_work) * sizeof(double) +
                                        model->n_variables * sizeof(char *) + 2 * n_list * sizeof(unsigned) +
                                        strlen(given) + 1);
    FwInstance *inst = (FwInstance *)block;
    unsigned *lists;
    if (!inst) return NULL;
    inst->model = model;
    inst->log = log;
    inst->env = env;
    inst->callbacks = callbacks;
    inst->logging_on = logging_on;
    inst->v = (double *)(block + sizeof(FwInstance));
    inst->work = inst->v + model->n_values;
    inst->text = (const char **)(inst->work + n_work);
    lists = (unsigned *)(inst->text + model->n_variables);
    inst->name = (char *)(lists + 2 * n_list);
    strcpy(inst->name, given);
    list_checked(inst, 0, lists);
    list_checked(inst, 1, lists + n_list);
    if (!clear(inst)) {
        fw_free(inst);
        return NULL;
    }
    return inst;
}

void fw_free(FwInstance *inst) {
    size_t i;
    if (!inst) return;
    for (i = 0; i < M->n_variables; i++)
        if (fw_owns_text(&M->variables[i])) free((void *)inst->text[i]);
    free(inst);
}

FwStatus fw_check_token(FwInstance *inst, const char *token) {
    if (!token || strcmp(token, M->token) != 0) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR,
               "instantiation token \"%s\" does not match this %s binary (\"%s\")",
               token ? token : "(null)", M->name, M->token);
        return FW_ERROR;
    }
    return FW_OK;
}

FwStatus fw_setup(FwInstance *inst, int tolerance_defined, double tolerance, double start_time) {
    if (!FW_ALLOWED(inst, SETUP))
        return fw_fail(inst, FW_LOG_ERROR,
                    "%s: the experiment can only be set up after instantiation (t=%g)", "setup",
                    start_time);
    if (tolerance_defined && tolerance > 0.0 && isfinite(tolerance))
        inst->v[M->slot_tolerance] = tolerance;
    inst->v[M->slot_time] = start_time;
    return FW_OK;
}

FwStatus fw_enter_initialization(FwInstance *inst) {
    if (!FW_ALLOWED(inst, ENTER_INITIALIZATION))
        return fw_fail(inst, FW_LOG_ERROR,
                    "%s: initialization mode can only be entered after instantiation (t=%g)",
                    "enterInitializationMode", inst->v[M->slot_time]);
    inst->mode = FW_MODE_INITIALIZATION;
    return FW_OK;
}

static const char *kind_name(char kind) {
    return kind == FW_KIND_INPUT ? "input" : (is_set_by_importer(kind) ? "parameter" : "variable");
}

/* inputs and parameters (set_by_importer = 1): finite; else the computed outputs and locals:
 * finite, and Integer outputs whole numbers in their range */
FwStatus fw_check_values(FwInstance *inst, const char *what, int set_by_importer) {
    const unsigned *list = inst->checked[set_by_importer];
    size_t i, n = inst->n_checked[set_by_importer];
    for (i = 0; i < n; i++) {
        const FwVariable *var = &M->variables[list[i]];
        const double x = inst->v[list[i]];
        const char *problem;
        if (isfinite(x) && (set_by_importer || var->type != FW_TYPE_INTEGER ||
                            (x == floor(x) && x >= var->min && x <= var->max)))
            continue;
        problem = !isfinite(x) ? "is not finite" : "is not a 32-bit integer";
        return fw_fail(inst, set_by_importer ? FW_LOG_ERROR : FW_LOG_DIVERGENCE, "%s: %s '%s' %s (%g) at t=%.9g",
                    what, kind_name(var->kind), var->name, problem, x, inst->v[M->slot_time]);
    }
    return FW_OK;
}

FwStatus fw_exit_initialization(FwInstance *inst) {
    if (!FW_ALLOWED(inst, EXIT_INITIALIZATION))
        return fw_fail(inst, FW_LOG_ERROR, "%s: not in initialization mode (t=%g)",
                    "exitInitializationMode", inst->v[M->slot_time]);
    if (fw_check_values(inst, "exitInitializationMode", 1) != FW_OK) return FW_ERROR;
    M->initialize(inst->v, inst->v[M->slot_time]);
    inst->dirty = 0;
    if (fw_check_values(inst, "exitInitializationMode", 0) != FW_OK) return FW_ERROR;
    /* no input the initial values depend on was set: they are computed again from the inputs
     * the first step (or continuous-time mode) sees, as if they had been set in time */
    inst->v[M->slot_init_pending] = M->n_initial_inputs > 0 && inst->v[M->slot_init_given] == 0.0;
    inst->mode = inst->model_exchange ? FW_MODE_EVENT : FW_MODE_STEP;
    return FW_OK;
}

void fw_initial_values(FwInstance *inst) {
    M->initialize(inst->v, inst->v[M->slot_time]);
    inst->v[M->slot_init_pending] = 0.0;
    inst->dirty = 0;
}

FwStatus fw_terminate(FwInstance *inst) {
    inst->mode = FW_MODE_TERMINATED;
    return FW_OK;
}

FwStatus fw_reset(FwInstance *inst) {
    return clear(inst) ? FW_OK : FW_ERROR;
}

/* ---------------------------------------------------------------- get / set --- */

static int valid_vr(FwInstance *inst, unsigned vr, const char *types, const char *what) {
    if (vr >= M->n_variables) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s: %s has no value reference %u", what, M->name, vr);
        return 0;
    }
    if (!strchr(types, M->variables[vr].type)) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s: variable '%s' (vr %u) is of type %s", what,
               M->variables[vr].name, vr, FW_TYPE_NAME(M->variables[vr].type));
        return 0;
    }
    return 1;
}

/* the outputs, computed if inputs, parameters, time or states changed since (the initial values
 * while initialising or waiting for their inputs) */
static void refresh(FwInstance *inst) {
    const FwMode mode = inst->mode;
    if (inst->dirty && (mode == FW_MODE_STEP || mode == FW_MODE_INITIALIZATION || mode == FW_MODE_EVENT ||
                        mode == FW_MODE_CONTINUOUS)) {
        if (mode == FW_MODE_INITIALIZATION || inst->v[M->slot_init_pending] != 0.0)
            M->initialize(inst->v, inst->v[M->slot_time]);
        else
            M->outputs(inst->v, inst->v[M->slot_time]);
        inst->dirty = 0;
    }
}

/* der(x) and the event indicators into their places in v[], from the current states */
static void derived(FwInstance *inst) {
    double *x = inst->work + 9 * M->n_states;
    size_t i;
    for (i = 0; i < M->n_states; i++) x[i] = inst->v[M->states[i]];
    M->derivatives(inst->v, inst->v[M->slot_time], 0.0, x, inst->v + M->n_declared);
    M->indicators(inst->v, inst->v[M->slot_time], 0.0, x, inst->v + M->n_declared + M->n_states);
}

FwStatus fw_get(FwInstance *inst, const unsigned vr[], size_t n, double values[], const char *types) {
    size_t i;
    int computed = 0;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    refresh(inst);
    for (i = 0; i < n; i++) {
        if (!valid_vr(inst, vr[i], types, "get")) return FW_ERROR;
        if (vr[i] >= M->n_declared && !computed) {
            derived(inst);
            computed = 1;
        }
        values[i] = inst->v[vr[i]];
    }
    return FW_OK;
}

FwStatus fw_get_strings(FwInstance *inst, const unsigned vr[], size_t n, const char *values[]) {
    static const char strings[] = {FW_TYPE_STRING, '\0'};
    size_t i;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    refresh(inst);
    M->texts(inst->v, inst->text);
    for (i = 0; i < n; i++) {
        if (!valid_vr(inst, vr[i], strings, "get")) return FW_ERROR;
        values[i] = inst->text[vr[i]];
    }
    return FW_OK;
}

/* whether the variable exists, has one of these types and can be set now; logs why not */
static int settable(FwInstance *inst, unsigned vr, const char *types) {
    char kind;
    if (!valid_vr(inst, vr, types, "set")) return 0;
    kind = M->variables[vr].kind;
    if (!FW_SETTABLE(inst, kind)) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "set: variable '%s' (vr %u) cannot be set %s", M->variables[vr].name,
               vr, kind == FW_KIND_FIXED ? "after initialization (it is a fixed parameter)"
                                         : "(it is not a parameter or input)");
        return 0;
    }
    return 1;
}

FwStatus fw_set(FwInstance *inst, const unsigned vr[], size_t n, const double values[], const char *types) {
    size_t i;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    for (i = 0; i < n; i++) {
        const FwVariable *var = &M->variables[vr[i] < M->n_variables ? vr[i] : 0];
        if (!settable(inst, vr[i], types)) return FW_ERROR;
        if (var->bounded && (values[i] < var->min || values[i] > var->max)) {
            fw_log(inst, FW_ERROR, FW_LOG_ERROR, "set: %s '%s' = %.15g is outside its range [%.15g, %.15g]",
                   kind_name(var->kind), var->name, values[i], var->min, var->max);
            return FW_ERROR;
        }
        inst->v[vr[i]] = values[i];
        if (inst->mode <= FW_MODE_INITIALIZATION && var->kind == FW_KIND_INPUT) {
            size_t j;
            for (j = 0; j < M->n_initial_inputs; j++)
                if (M->initial_inputs[j] == vr[i]) inst->v[M->slot_init_given] = 1.0;
        }
    }
    if (n > 0) inst->dirty = 1;
    return FW_OK;
}

FwStatus fw_set_strings(FwInstance *inst, const unsigned vr[], size_t n, const char *const values[]) {
    static const char strings[] = {FW_TYPE_STRING, '\0'};
    size_t i;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    for (i = 0; i < n; i++) {
        char *copy;
        if (!settable(inst, vr[i], strings)) return FW_ERROR;
        if (!values[i] || !(copy = fw_strdup(values[i]))) {
            fw_log(inst, FW_ERROR, FW_LOG_ERROR, "set: no string for '%s'", M->variables[vr[i]].name);
            return FW_ERROR;
        }
        free((void *)inst->text[vr[i]]);
        inst->text[vr[i]] = copy;
    }
    return FW_OK;
}

FwStatus fw_do_step(FwInstance *inst, double t, double h) {
    const size_t n = M->n_states;
    double *v = inst->v;
    double *x = inst->work + 9 * n; /* the candidate, committed only when finite */
    size_t i;
    int rc = 0;
    if (!FW_ALLOWED(inst, DO_STEP))
        return fw_fail(inst, FW_LOG_ERROR, "%s: doStep called outside step mode (t=%.9g)", M->name, t);
    if (!(h > 0.0) || !isfinite(t + h))
        return fw_fail(inst, FW_LOG_ERROR, "%s: doStep needs a finite time and a positive, finite step "
                    "(t=%.9g, h=%.9g)", M->name, t, h);
    if (!(fabs(t - v[M->slot_time]) <= fmin(FW_TIME_TOLERANCE * fmax(1.0, fabs(v[M->slot_time])), 0.5 * h)))
        return fw_fail(inst, FW_LOG_ERROR, "%s: doStep from t=%.17g, but the time is %.17g (the end of the last "
                    "step): stepping back or skipping ahead is refused", M->name, t, v[M->slot_time]);
    v[M->slot_time] = t;
    if (fw_check_values(inst, "doStep", 1) != FW_OK) return FW_ERROR;
    if (v[M->slot_init_pending] != 0.0) fw_initial_values(inst);
    for (i = 0; i < M->n_extrapolated; i++) {
        unsigned in = M->extrapolated[i], slot = M->slot_extrap + 2 * (unsigned)i;
        v[slot + 1] = (v[M->slot_have_prev] != 0.0 && t > v[M->slot_t_prev])
                          ? (v[in] - v[slot]) / (t - v[M->slot_t_prev])
                          : 0.0;
    }
    if (n > 0) {
        for (i = 0; i < n; i++) x[i] = v[M->states[i]];
        rc = M->integrator == FW_INTEGRATOR_EULER ? fw_euler(inst, t, h, x) : fw_dopri5(inst, t, h, x);
        if (rc != 0)
            return fw_fail(inst, FW_LOG_DIVERGENCE, "%s: the integrator failed (step size too small or "
                        "too many sub-steps) in the step from t=%.9g", M->name, t);
        for (i = 0; i < n; i++) {
            if (!isfinite(x[i]))
                return fw_fail(inst, FW_LOG_DIVERGENCE,
                            "doStep: state '%s' became non-finite in the step from t=%.9g",
                            M->variables[M->states[i]].name, t);
        }
        for (i = 0; i < n; i++) v[M->states[i]] = x[i];
    }
    for (i = 0; i < M->n_extrapolated; i++) v[M->slot_extrap + 2 * i] = v[M->extrapolated[i]];
    v[M->slot_t_prev] = t;
    v[M->slot_have_prev] = 1.0;
    M->update(v, t);
    v[M->slot_time] = t + h;
    M->outputs(v, t + h);
    inst->dirty = 0;
    if (fw_check_values(inst, "doStep", 0) != FW_OK) return FW_ERROR;
    return FW_OK;
}
