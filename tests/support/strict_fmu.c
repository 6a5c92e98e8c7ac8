/* A deliberately strict FMI 2.0 FMU (co-simulation and model exchange) for the importer tests.
 *
 * It behaves as the strictest exporters do: fmi2Instantiate refuses callbacks without
 * allocateMemory/freeMemory (as 20-sim and OpenModelica FMUs do), the instance lives in memory
 * from allocateMemory, and every call checks the FMI 2.0 state machine (the tables of sections
 * 3.2.3 and 4.2.4 of the standard): a call the state it is made in does not allow, a NULL
 * instance, or any call after fmi2Fatal, prints "strict FMU: ..." and aborts the process.
 *
 * Model: x' = -k x + u (x output, the only state; k parameter; u input). The Integer parameter
 * `fail` makes one call fail from time `fail_at` on: 1 fmi2EnterInitializationMode (error),
 * 2 fmi2ExitInitializationMode (error), 3 fmi2DoStep (error), 4 fmi2DoStep (fatal), 5 fmi2DoStep
 * (discard), 6 fmi2GetReal (error). An instance name containing "refuse" is not instantiated.
 * Its logger calls use odd messages: NULL strings, '%n', lone '%' and a long message. It does
 * not export fmi2CancelStep, the fmi2Get*Status functions nor the FMU state functions. It
 * notes how each instance was freed in the file $STRICT_FMU_FREED.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef enum { INSTANTIATED, INIT_MODE, STEP, EVENT, CONTINUOUS, TERMINATED, ERROR } State;

static const char *NAMES[] = {"instantiated", "initialization mode", "step mode", "event mode",
                              "continuous-time mode", "terminated", "error"};

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    int cs;  /* co-simulation (else model exchange) */
    State state;
    double t, x, k, u, fail_at;
    int fail;
} Instance;

static int fatal;  /* fmi2Fatal was returned: no further call is allowed, for any instance */
/* Where it notes how each instance was freed ("terminated" or "unterminated": freed while
 * initialized without fmi2Terminate, legal but not how a master ends a run well), if set. */
static void note_freed(State state) {
    const char *path = getenv("STRICT_FMU_FREED");
    FILE *f = path != NULL ? fopen(path, "a") : NULL;
    if (f == NULL) return;
    fputs(state == TERMINATED ? "terminated\n" : state == STEP || state == EVENT || state == CONTINUOUS
                                                     ? "unterminated\n" : "other\n", f);
    fclose(f);
}

static void die(const char *function, const char *why) {
    fprintf(stderr, "strict FMU: %s %s\n", function, why);
    fflush(stderr);
    abort();
}

/* The instance, if ``function`` may be called in its state (a bit per State in ``allowed``). */
static Instance *check(fmi2Component c, const char *function, unsigned allowed) {
    Instance *m = (Instance *)c;
    if (fatal) die(function, "called after fmi2Fatal");
    if (m == NULL) die(function, "called with a NULL instance");
    if (!(allowed & (1u << m->state))) {
        char why[128];
        snprintf(why, sizeof why, "called in %s", NAMES[m->state]);
        die(function, why);
    }
    return m;
}

#define S(x) (1u << (x))
#define INITIALIZED (S(STEP) | S(EVENT) | S(CONTINUOUS))
#define ANY (S(INSTANTIATED) | S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR))

static fmi2Status fail(Instance *m, fmi2Status status, const char *what) {
    m->cb.logger(m->cb.componentEnvironment, m->name, status, "logStatusError", "%s failed as asked (t=%g)",
                 what, m->t);
    if (status == fmi2Fatal) fatal = 1;
    if (status >= fmi2Error) m->state = ERROR;
    return status;
}

static int failing(Instance *m, int mode) { return m->fail == mode && m->t >= m->fail_at - 1e-12; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)guid, (void)location, (void)visible, (void)logging;
    if (fatal) die("fmi2Instantiate", "called after fmi2Fatal");
    if (cb == NULL || cb->logger == NULL) return NULL;
    if (cb->allocateMemory == NULL || cb->freeMemory == NULL) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                   "fmi2Instantiate: Missing callback function.");
        return NULL;
    }
    if (strstr(name, "refuse") != NULL) {
        cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                   "the instance name %s asks to be refused", name);
        return NULL;
    }
    Instance *m = cb->allocateMemory(1, sizeof(Instance));
    m->cb = *cb;
    strncpy(m->name, name, sizeof m->name - 1);
    m->cs = type == fmi2CoSimulation;
    m->state = INSTANTIATED;
    m->x = 1.0, m->k = 1.0, m->fail_at = 0.0;
    /* messages that crash a logger which formats them blindly */
    cb->logger(cb->componentEnvironment, name, fmi2OK, NULL, "instantiated: 100% (%n stays unformatted)");
    cb->logger(cb->componentEnvironment, NULL, fmi2OK, "logEvents", NULL);
    cb->logger(cb->componentEnvironment, name, fmi2OK, "logEvents", "a lone percent at the end %");
    char longer[6000];
    memset(longer, 'x', sizeof longer - 1);
    longer[sizeof longer - 1] = '\0';
    cb->logger(cb->componentEnvironment, name, fmi2OK, "logEvents", "%s", longer);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *m = check(c, "fmi2FreeInstance", ANY);
    note_freed(m->state);
    m->cb.freeMemory(m);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)on, (void)n, (void)categories;
    check(c, "fmi2SetDebugLogging", ANY);
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    Instance *m = check(c, "fmi2SetupExperiment", S(INSTANTIATED));
    m->t = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *m = check(c, "fmi2EnterInitializationMode", S(INSTANTIATED));
    if (failing(m, 1)) return fail(m, fmi2Error, "fmi2EnterInitializationMode");
    m->state = INIT_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *m = check(c, "fmi2ExitInitializationMode", S(INIT_MODE));
    if (failing(m, 2)) return fail(m, fmi2Error, "fmi2ExitInitializationMode");
    m->state = m->cs ? STEP : EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *m = check(c, "fmi2Terminate", INITIALIZED);
    m->state = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *m = check(c, "fmi2Reset", ANY);
    m->state = INSTANTIATED;
    m->x = 1.0, m->k = 1.0, m->u = 0.0, m->t = 0.0, m->fail = 0, m->fail_at = 0.0;
    return fmi2OK;
}

/* value references: 0 x, 1 k, 2 u, 3 fail_at, 4 der(x) (Real); 0 fail (Integer) */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *m = check(c, "fmi2GetReal", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    if (failing(m, 6) && m->state != ERROR) return fail(m, fmi2Error, "fmi2GetReal");
    for (size_t i = 0; i < n; i++) {
        double *v[] = {&m->x, &m->k, &m->u, &m->fail_at};
        if (vr[i] > 4) return fmi2Error;
        value[i] = vr[i] == 4 ? -m->k * m->x + m->u : *v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *m = check(c, "fmi2SetReal", S(INSTANTIATED) | S(INIT_MODE) | INITIALIZED);
    for (size_t i = 0; i < n; i++) {
        if (m->state != INSTANTIATED && m->state != INIT_MODE && vr[i] != 2) die("fmi2SetReal", "set a parameter");
        double *v[] = {&m->x, &m->k, &m->u, &m->fail_at};
        if (vr[i] > 3) return fmi2Error;
        *v[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Instance *m = check(c, "fmi2GetInteger", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    for (size_t i = 0; i < n; i++) value[i] = vr[i] == 0 ? m->fail : 0;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Instance *m = check(c, "fmi2SetInteger", S(INSTANTIATED) | S(INIT_MODE));
    for (size_t i = 0; i < n; i++)
        if (vr[i] == 0) m->fail = value[i];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    (void)vr, (void)n, (void)value;
    check(c, "fmi2GetBoolean", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    (void)vr, (void)n, (void)value;
    check(c, "fmi2SetBoolean", S(INSTANTIATED) | S(INIT_MODE) | INITIALIZED);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)vr, (void)n, (void)value;
    check(c, "fmi2GetString", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr, (void)n, (void)value;
    check(c, "fmi2SetString", S(INSTANTIATED) | S(INIT_MODE) | INITIALIZED);
    return fmi2Error;
}

/* -- co-simulation ----------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Instance *m = check(c, "fmi2DoStep", S(STEP));
    if (!m->cs) die("fmi2DoStep", "called on a model exchange instance");
    m->t = t;
    if (failing(m, 3)) return fail(m, fmi2Error, "fmi2DoStep");
    if (failing(m, 4)) return fail(m, fmi2Fatal, "fmi2DoStep");
    if (failing(m, 5)) return fail(m, fmi2Discard, "fmi2DoStep");
    double e = exp(-m->k * h);
    m->x = m->x * e + m->u / m->k * (1.0 - e);
    m->t = t + h;
    return fmi2OK;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    check(c, "fmi2SetRealInputDerivatives", S(INSTANTIATED) | S(INIT_MODE) | S(STEP));
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    check(c, "fmi2GetRealOutputDerivatives", S(STEP) | S(TERMINATED) | S(ERROR));
    return fmi2Error;
}

/* -- model exchange ---------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    Instance *m = check(c, "fmi2EnterEventMode", S(EVENT) | S(CONTINUOUS));
    m->state = EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    check(c, "fmi2NewDiscreteStates", S(EVENT));
    memset(info, 0, sizeof *info);
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    Instance *m = check(c, "fmi2EnterContinuousTimeMode", S(EVENT));
    m->state = CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_prior, fmi2Boolean *enter_event,
                                       fmi2Boolean *terminate) {
    (void)no_prior;
    check(c, "fmi2CompletedIntegratorStep", S(CONTINUOUS));
    *enter_event = fmi2False, *terminate = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    Instance *m = check(c, "fmi2SetTime", S(EVENT) | S(CONTINUOUS));
    m->t = t;
    if (failing(m, 3)) return fail(m, fmi2Error, "fmi2SetTime");
    if (failing(m, 4)) return fail(m, fmi2Fatal, "fmi2SetTime");
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    Instance *m = check(c, "fmi2SetContinuousStates", S(CONTINUOUS));
    if (n == 1) m->x = x[0];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    Instance *m = check(c, "fmi2GetDerivatives", INITIALIZED | S(TERMINATED) | S(ERROR));
    if (n == 1) dx[0] = -m->k * m->x + m->u;
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    (void)z, (void)n;
    check(c, "fmi2GetEventIndicators", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    Instance *m = check(c, "fmi2GetContinuousStates", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    if (n == 1) x[0] = m->x;
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    check(c, "fmi2GetNominalsOfContinuousStates", INITIALIZED | S(TERMINATED) | S(ERROR));
    for (size_t i = 0; i < n; i++) x[i] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference z[], size_t nz,
                                        const fmi2ValueReference v[], size_t nv, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)z, (void)nz, (void)v, (void)nv, (void)dv, (void)dz;
    check(c, "fmi2GetDirectionalDerivative", S(INIT_MODE) | INITIALIZED | S(TERMINATED) | S(ERROR));
    return fmi2Error;
}
