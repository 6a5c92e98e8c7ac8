/* frictwin runtime: the Model Exchange calls, shared by FMI 2 and FMI 3. The importer integrates
 * the continuous states with its own solver: it sets time and states, reads der(x) (the same
 * generated derivatives() the co-simulation integrator calls, at s = 0, so an extrapolated
 * input is its current value) and the event indicators. The models have no discrete states:
 * an event only tells the importer's solver that the right-hand side switches there. */
#include "fw_runtime.h"

#include <math.h>

#define M (inst->model)

static FwStatus refuse(FwInstance *inst, const char *call) {
    return fw_fail(inst, FW_LOG_ERROR, "%s: not allowed in this mode (t=%.9g)", call, inst->v[M->slot_time]);
}

static int sizes_match(FwInstance *inst, const char *call, size_t n, size_t expected) {
    if (n == expected) return 1;
    fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s: %s has %u, not %u", call, M->name, (unsigned)expected, (unsigned)n);
    return 0;
}

FwStatus fw_me_enter_event(FwInstance *inst) {
    if (!inst->model_exchange || !FW_ALLOWED(inst, ENTER_EVENT)) return refuse(inst, "enterEventMode");
    inst->mode = FW_MODE_EVENT;
    return FW_OK;
}

FwStatus fw_me_enter_continuous(FwInstance *inst) {
    if (!inst->model_exchange || !FW_ALLOWED(inst, ENTER_CONTINUOUS))
        return refuse(inst, "enterContinuousTimeMode");
    if (inst->v[M->slot_init_pending] != 0.0) {
        if (fw_check_values(inst, "enterContinuousTimeMode", 1) != FW_OK) return FW_ERROR;
        fw_initial_values(inst);
    }
    inst->mode = FW_MODE_CONTINUOUS;
    return FW_OK;
}

FwStatus fw_me_update_discrete(FwInstance *inst) {
    if (!inst->model_exchange || !FW_ALLOWED(inst, UPDATE_DISCRETE)) return refuse(inst, "the event update");
    return FW_OK;
}

FwStatus fw_me_set_time(FwInstance *inst, double t) {
    if (!inst->model_exchange || !FW_ALLOWED(inst, SET_TIME)) return refuse(inst, "setTime");
    if (!isfinite(t)) return fw_fail(inst, FW_LOG_ERROR, "setTime: the time is not finite (%g)", t);
    inst->v[M->slot_time] = t;
    inst->dirty = 1;
    return FW_OK;
}

FwStatus fw_me_set_states(FwInstance *inst, const double x[], size_t n) {
    size_t i;
    if (!inst->model_exchange || !FW_ALLOWED(inst, SET_STATES)) return refuse(inst, "setContinuousStates");
    if (!x || !sizes_match(inst, "setContinuousStates", n, M->n_states)) return FW_ERROR;
    for (i = 0; i < n; i++) {
        if (!isfinite(x[i]))
            return fw_fail(inst, FW_LOG_DIVERGENCE, "setContinuousStates: state '%s' is not finite (%g) at t=%.9g",
                           M->variables[M->states[i]].name, x[i], inst->v[M->slot_time]);
        inst->v[M->states[i]] = x[i];
    }
    inst->dirty = 1;
    return FW_OK;
}

FwStatus fw_me_get_states(FwInstance *inst, double x[], size_t n) {
    size_t i;
    if (!x || !sizes_match(inst, "getContinuousStates", n, M->n_states)) return FW_ERROR;
    if (inst->dirty && inst->mode == FW_MODE_INITIALIZATION) fw_initial_values(inst);
    for (i = 0; i < n; i++) x[i] = inst->v[M->states[i]];
    return FW_OK;
}

FwStatus fw_me_get_nominals(FwInstance *inst, double x[], size_t n) {
    size_t i;
    if (!x || !sizes_match(inst, "getNominalsOfContinuousStates", n, M->n_states)) return FW_ERROR;
    for (i = 0; i < n; i++) x[i] = 1.0;
    return FW_OK;
}

FwStatus fw_me_get_derivatives(FwInstance *inst, double dx[], size_t n) {
    double *x = inst->work + 9 * M->n_states;
    size_t i;
    if (!dx || !sizes_match(inst, "getDerivatives", n, M->n_states)) return FW_ERROR;
    if (fw_check_values(inst, "getDerivatives", 1) != FW_OK) return FW_ERROR;
    if (inst->dirty && inst->mode == FW_MODE_INITIALIZATION) fw_initial_values(inst);
    for (i = 0; i < n; i++) x[i] = inst->v[M->states[i]];
    M->derivatives(inst->v, inst->v[M->slot_time], 0.0, x, dx);
    for (i = 0; i < n; i++) {
        if (!isfinite(dx[i]))
            return fw_fail(inst, FW_LOG_DIVERGENCE, "getDerivatives: der(%s) is not finite (%g) at t=%.9g",
                           M->variables[M->states[i]].name, dx[i], inst->v[M->slot_time]);
    }
    return FW_OK;
}

FwStatus fw_me_get_indicators(FwInstance *inst, double z[], size_t n) {
    double *x = inst->work + 9 * M->n_states;
    size_t i;
    if (n == 0) return FW_OK;
    if (!z || !sizes_match(inst, "getEventIndicators", n, M->n_indicators)) return FW_ERROR;
    if (inst->dirty && inst->mode == FW_MODE_INITIALIZATION) fw_initial_values(inst);
    for (i = 0; i < M->n_states; i++) x[i] = inst->v[M->states[i]];
    M->indicators(inst->v, inst->v[M->slot_time], 0.0, x, z);
    return FW_OK;
}

FwStatus fw_me_completed_step(FwInstance *inst) {
    if (!inst->model_exchange || !FW_ALLOWED(inst, SET_STATES)) return refuse(inst, "completedIntegratorStep");
    return FW_OK;
}
