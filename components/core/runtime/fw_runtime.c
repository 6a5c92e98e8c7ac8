/* frictwin runtime: instance life cycle, get/set, FMU state, integrators, helpers.
 * Written once; every generated model links it. See fw_runtime.h. */
#include "fw_runtime.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define M (inst->model)
#define MAX_SUBSTEPS 1000000L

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
static FwStatus fail(FwInstance *inst, const char *category, const char *fmt, const char *a, double t) {
    fw_log(inst, FW_ERROR, category, fmt, a, t);
    inst->mode = FW_MODE_ERROR;
    return FW_ERROR;
}

FwStatus fw_not_supported(FwInstance *inst, const char *function) {
    fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s is not supported by %s", function, M->name);
    return FW_ERROR;
}

/* ---------------------------------------------------------------- life cycle -- */

static void clear(FwInstance *inst) {
    size_t i;
    for (i = 0; i < M->n_values; i++) inst->v[i] = 0.0;
    M->start_values(inst->v);
    inst->v[M->slot_tolerance] = M->default_tolerance;
    inst->mode = FW_MODE_INSTANTIATED;
    inst->dirty = 1;
}

FwInstance *fw_instantiate(const char *name, FwLogFunction log, void *env, void *callbacks,
                           int logging_on) {
    const FwModel *model = &fw_model;
    FwInstance *inst = (FwInstance *)calloc(1, sizeof(FwInstance));
    if (!inst) return NULL;
    inst->model = model;
    inst->log = log;
    inst->env = env;
    inst->callbacks = callbacks;
    inst->logging_on = logging_on;
    inst->name = (char *)malloc(strlen(name ? name : "") + 1);
    inst->v = (double *)calloc(model->n_values, sizeof(double));
    inst->work = (double *)calloc(10 * model->n_states + 1, sizeof(double));
    if (!inst->name || !inst->v || !inst->work) {
        fw_free(inst);
        return NULL;
    }
    strcpy(inst->name, name ? name : "");
    clear(inst);
    return inst;
}

void fw_free(FwInstance *inst) {
    if (!inst) return;
    free(inst->name);
    free(inst->v);
    free(inst->work);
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
        return fail(inst, FW_LOG_ERROR,
                    "%s: the experiment can only be set up after instantiation (t=%g)", "setup",
                    start_time);
    if (tolerance_defined && tolerance > 0.0 && isfinite(tolerance))
        inst->v[M->slot_tolerance] = tolerance;
    inst->v[M->slot_time] = start_time;
    return FW_OK;
}

FwStatus fw_enter_initialization(FwInstance *inst) {
    if (!FW_ALLOWED(inst, ENTER_INITIALIZATION))
        return fail(inst, FW_LOG_ERROR,
                    "%s: initialization mode can only be entered after instantiation (t=%g)",
                    "enterInitializationMode", inst->v[M->slot_time]);
    inst->mode = FW_MODE_INITIALIZATION;
    return FW_OK;
}

/* inputs and parameters (set_by_importer = 1), else the computed outputs and locals */
static FwStatus check_finite(FwInstance *inst, const char *what, int set_by_importer) {
    size_t i;
    for (i = 0; i < M->n_variables; i++) {
        char kind = M->variables[i].kind;
        int is_input = kind == FW_KIND_INPUT || kind == FW_KIND_FIXED || kind == FW_KIND_TUNABLE;
        if (is_input == set_by_importer && kind != FW_KIND_TIME && !isfinite(inst->v[i])) {
            char text[256];
            snprintf(text, sizeof text, "%s: %s '%s' is not finite (%g)", what,
                     kind == FW_KIND_INPUT ? "input" : (is_input ? "parameter" : "variable"),
                     M->variables[i].name, inst->v[i]);
            return fail(inst, is_input ? FW_LOG_ERROR : FW_LOG_DIVERGENCE, "%s at t=%.9g", text,
                        inst->v[M->slot_time]);
        }
    }
    return FW_OK;
}

FwStatus fw_exit_initialization(FwInstance *inst) {
    if (!FW_ALLOWED(inst, EXIT_INITIALIZATION))
        return fail(inst, FW_LOG_ERROR, "%s: not in initialization mode (t=%g)",
                    "exitInitializationMode", inst->v[M->slot_time]);
    if (check_finite(inst, "exitInitializationMode", 1) != FW_OK) return FW_ERROR;
    M->initialize(inst->v, inst->v[M->slot_time]);
    inst->dirty = 0;
    if (check_finite(inst, "exitInitializationMode", 0) != FW_OK) return FW_ERROR;
    inst->mode = FW_MODE_STEP;
    return FW_OK;
}

FwStatus fw_terminate(FwInstance *inst) {
    inst->mode = FW_MODE_TERMINATED;
    return FW_OK;
}

FwStatus fw_reset(FwInstance *inst) {
    clear(inst);
    return FW_OK;
}

/* ---------------------------------------------------------------- get / set --- */

static int valid_vr(FwInstance *inst, unsigned vr, int integer, const char *what) {
    if (vr >= M->n_variables) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s: %s has no value reference %u", what, M->name, vr);
        return 0;
    }
    if (M->variables[vr].integer != integer) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s: variable '%s' (vr %u) is of type %s", what,
               M->variables[vr].name, vr, M->variables[vr].integer ? "Integer" : "Real");
        return 0;
    }
    return 1;
}

FwStatus fw_get(FwInstance *inst, const unsigned vr[], size_t n, double values[], int integer) {
    size_t i;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    if (inst->dirty && (inst->mode == FW_MODE_STEP || inst->mode == FW_MODE_INITIALIZATION)) {
        if (inst->mode == FW_MODE_INITIALIZATION)
            M->initialize(inst->v, inst->v[M->slot_time]);
        else
            M->outputs(inst->v, inst->v[M->slot_time]);
        inst->dirty = 0;
    }
    for (i = 0; i < n; i++) {
        if (!valid_vr(inst, vr[i], integer, "get")) return FW_ERROR;
        values[i] = inst->v[vr[i]];
    }
    return FW_OK;
}

FwStatus fw_set(FwInstance *inst, const unsigned vr[], size_t n, const double values[], int integer) {
    size_t i;
    if (n > 0 && (!vr || !values)) return FW_ERROR;
    for (i = 0; i < n; i++) {
        char kind;
        if (!valid_vr(inst, vr[i], integer, "set")) return FW_ERROR;
        kind = M->variables[vr[i]].kind;
        if (!FW_SETTABLE(inst, kind)) {
            fw_log(inst, FW_ERROR, FW_LOG_ERROR,
                   "set: variable '%s' (vr %u) cannot be set %s", M->variables[vr[i]].name, vr[i],
                   kind == FW_KIND_FIXED ? "after initialization (it is a fixed parameter)"
                                         : "(it is not a parameter or input)");
            return FW_ERROR;
        }
        inst->v[vr[i]] = values[i];
    }
    if (n > 0) inst->dirty = 1;
    return FW_OK;
}

/* ---------------------------------------------------------------- integrators - */

/* the step size to try next after an accepted step of hh (hp was proposed) */
static double next_proposal(double err, double hh, double hp, int last) {
    double fac = err > 0.0 ? 0.9 * pow(err, -0.2) : 5.0;
    fac = fmin(5.0, fmax(0.2, fac));
    if (!last || hh >= hp) return hh * fac;
    if (fac < 1.0) return fmin(hp, hh * fac);
    return hp;
}

/* Dormand-Prince 5(4) with local error control, from s = 0 to s = H. Same operations in
 * the same order as components/core/stepper.py. Returns 0 on success. */
static int dopri5(FwInstance *inst, double t0, double H, double *x) {
    const size_t n = M->n_states;
    double *w = inst->work;
    double *k1 = w, *k2 = w + n, *k3 = w + 2 * n, *k4 = w + 3 * n, *k5 = w + 4 * n;
    double *k6 = w + 5 * n, *k7 = w + 6 * n, *y = w + 7 * n, *y5 = w + 8 * n;
    const double tol = inst->v[M->slot_tolerance];
    double hp = inst->v[M->slot_hprop];
    double s = 0.0;
    long count = 0;
    size_t i;
    if (!(hp > 0.0)) hp = H;
    M->derivatives(inst->v, t0, 0.0, x, k1);
    while (s < H) {
        double hh = hp, err = 0.0, fac;
        int last = 0;
        if (++count > MAX_SUBSTEPS) return 1;
        if (s + 1.01 * hh >= H) {
            hh = H - s;
            last = 1;
        }
        for (i = 0; i < n; i++) y[i] = x[i] + hh * ((1.0 / 5.0) * k1[i]);
        M->derivatives(inst->v, t0, s + (1.0 / 5.0) * hh, y, k2);
        for (i = 0; i < n; i++) y[i] = x[i] + hh * ((3.0 / 40.0) * k1[i] + (9.0 / 40.0) * k2[i]);
        M->derivatives(inst->v, t0, s + (3.0 / 10.0) * hh, y, k3);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((44.0 / 45.0) * k1[i] + (-56.0 / 15.0) * k2[i] + (32.0 / 9.0) * k3[i]);
        M->derivatives(inst->v, t0, s + (4.0 / 5.0) * hh, y, k4);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((19372.0 / 6561.0) * k1[i] + (-25360.0 / 2187.0) * k2[i] +
                                (64448.0 / 6561.0) * k3[i] + (-212.0 / 729.0) * k4[i]);
        M->derivatives(inst->v, t0, s + (8.0 / 9.0) * hh, y, k5);
        for (i = 0; i < n; i++)
            y[i] = x[i] + hh * ((9017.0 / 3168.0) * k1[i] + (-355.0 / 33.0) * k2[i] +
                                (46732.0 / 5247.0) * k3[i] + (49.0 / 176.0) * k4[i] +
                                (-5103.0 / 18656.0) * k5[i]);
        M->derivatives(inst->v, t0, s + hh, y, k6);
        for (i = 0; i < n; i++)
            y5[i] = x[i] + hh * ((35.0 / 384.0) * k1[i] + (500.0 / 1113.0) * k3[i] +
                                 (125.0 / 192.0) * k4[i] + (-2187.0 / 6784.0) * k5[i] +
                                 (11.0 / 84.0) * k6[i]);
        M->derivatives(inst->v, t0, s + hh, y5, k7);
        for (i = 0; i < n; i++) {
            double e = hh * ((71.0 / 57600.0) * k1[i] + (-71.0 / 16695.0) * k3[i] +
                             (71.0 / 1920.0) * k4[i] + (-17253.0 / 339200.0) * k5[i] +
                             (22.0 / 525.0) * k6[i] + (-1.0 / 40.0) * k7[i]);
            double sc = tol + tol * fmax(fabs(x[i]), fabs(y5[i]));
            err += (e / sc) * (e / sc);
        }
        err = sqrt(err / (double)n);
        if (err <= 1.0) {
            hp = next_proposal(err, hh, hp, last);
            s = last ? H : s + hh;
            for (i = 0; i < n; i++) {
                x[i] = y5[i];
                k1[i] = k7[i];
            }
        } else {
            fac = isfinite(err) ? fmax(0.2, 0.9 * pow(err, -0.2)) : 0.2;
            hp = hh * fac;
            if (hp < 1e-14 * H) return 2;
        }
    }
    inst->v[M->slot_hprop] = hp;
    return 0;
}

static int euler(FwInstance *inst, double t0, double H, double *x) {
    const size_t n = M->n_states;
    double *dx = inst->work;
    size_t i;
    M->derivatives(inst->v, t0, 0.0, x, dx);
    for (i = 0; i < n; i++) x[i] = x[i] + H * dx[i];
    return 0;
}

FwStatus fw_do_step(FwInstance *inst, double t, double h) {
    const size_t n = M->n_states;
    double *v = inst->v;
    double *x = inst->work + 9 * n; /* the candidate, committed only when finite */
    size_t i;
    int rc = 0;
    if (!FW_ALLOWED(inst, DO_STEP))
        return fail(inst, FW_LOG_ERROR, "%s: doStep called outside step mode (t=%.9g)", M->name, t);
    if (!(h > 0.0) || !isfinite(t))
        return fail(inst, FW_LOG_ERROR, "%s: doStep needs a finite time and a positive step (t=%.9g)",
                    M->name, t);
    v[M->slot_time] = t;
    if (check_finite(inst, "doStep", 1) != FW_OK) return FW_ERROR;
    for (i = 0; i < M->n_extrapolated; i++) {
        unsigned in = M->extrapolated[i], slot = M->slot_extrap + 2 * (unsigned)i;
        v[slot + 1] = (v[M->slot_have_prev] != 0.0 && t > v[M->slot_t_prev])
                          ? (v[in] - v[slot]) / (t - v[M->slot_t_prev])
                          : 0.0;
    }
    if (n > 0) {
        for (i = 0; i < n; i++) x[i] = v[M->states[i]];
        rc = M->integrator == FW_INTEGRATOR_EULER ? euler(inst, t, h, x) : dopri5(inst, t, h, x);
        if (rc != 0)
            return fail(inst, FW_LOG_DIVERGENCE, "%s: the integrator failed (step size too small or "
                        "too many sub-steps) in the step from t=%.9g", M->name, t);
        for (i = 0; i < n; i++) {
            if (!isfinite(x[i]))
                return fail(inst, FW_LOG_DIVERGENCE,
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
    if (check_finite(inst, "doStep", 0) != FW_OK) return FW_ERROR;
    return FW_OK;
}

/* ---------------------------------------------------------------- FMU state --- */

#define STATE_MAGIC 0x46575331u /* "FWS1" */

FwStatus fw_state_get(FwInstance *inst, FwState **state) {
    FwState *s = *state;
    if (!s) {
        s = (FwState *)calloc(1, sizeof(FwState));
        if (!s) return FW_ERROR;
        s->v = (double *)calloc(M->n_values, sizeof(double));
        if (!s->v) {
            free(s);
            return FW_ERROR;
        }
    }
    memcpy(s->v, inst->v, M->n_values * sizeof(double));
    s->mode = inst->mode;
    s->dirty = inst->dirty;
    *state = s;
    return FW_OK;
}

FwStatus fw_state_set(FwInstance *inst, const FwState *state) {
    if (!state) return FW_ERROR;
    memcpy(inst->v, state->v, M->n_values * sizeof(double));
    inst->mode = state->mode;
    inst->dirty = state->dirty;
    return FW_OK;
}

void fw_state_free(FwState *state) {
    if (!state) return;
    free(state->v);
    free(state);
}

size_t fw_state_size(const FwInstance *inst) {
    return 4 * sizeof(uint32_t) + M->n_values * sizeof(double);
}

FwStatus fw_state_serialize(FwInstance *inst, const FwState *state, unsigned char *out, size_t size) {
    uint32_t header[4];
    if (!state || size < fw_state_size(inst)) return FW_ERROR;
    header[0] = STATE_MAGIC;
    header[1] = (uint32_t)M->n_values;
    header[2] = (uint32_t)state->mode;
    header[3] = (uint32_t)state->dirty;
    memcpy(out, header, sizeof header);
    memcpy(out + sizeof header, state->v, M->n_values * sizeof(double));
    return FW_OK;
}

FwStatus fw_state_deserialize(FwInstance *inst, const unsigned char *in, size_t size, FwState **state) {
    uint32_t header[4];
    FwState *s = NULL;
    if (size != fw_state_size(inst)) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "deserialize: %s expects %lu bytes, got %lu",
               M->name, (unsigned long)fw_state_size(inst), (unsigned long)size);
        return FW_ERROR;
    }
    memcpy(header, in, sizeof header);
    if (header[0] != STATE_MAGIC || header[1] != M->n_values) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "deserialize: not a serialized %s state", M->name);
        return FW_ERROR;
    }
    if (fw_state_get(inst, &s) != FW_OK) return FW_ERROR;
    memcpy(s->v, in + sizeof header, M->n_values * sizeof(double));
    s->mode = (FwMode)header[2];
    s->dirty = (int)header[3];
    *state = s;
    return FW_OK;
}
