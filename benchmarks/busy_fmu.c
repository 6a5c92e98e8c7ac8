/* An FMI 2.0 co-simulation FMU whose doStep costs a set amount of work, for measuring parallel
 * stepping (benchmarks/threads.py, tests/cosim/test_threads.py).
 *
 * Model: each doStep runs `work` iterations of x = x * a + u * b (a dependent chain: its cost
 * grows linearly with `work`, about the same per iteration on every call, and its result is the
 * same bits however the instances are scheduled), then y = x. u input (vr 0), y output (vr 1),
 * work parameter (vr 2, Real, rounded down to an integer), a parameter (vr 3). No global state:
 * instances are independent, as FMI 2.0 allows any number of them per process.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2CallbackFunctions cb;
    double u, y, work, a;
} Instance;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)name, (void)guid, (void)location, (void)visible, (void)logging;
    if (type != fmi2CoSimulation || cb == NULL) return NULL;
    Instance *m = calloc(1, sizeof *m);
    if (!m) return NULL;
    m->cb = *cb;
    m->y = 1.0, m->work = 1000.0, m->a = 0.999999;
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)c, (void)on, (void)n, (void)categories;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c, (void)tolerance_defined, (void)tolerance, (void)start, (void)stop_defined, (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
fmi2Status fmi2Terminate(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
fmi2Status fmi2Reset(fmi2Component c) { return c ? fmi2OK : fmi2Error; }

static double *cell(Instance *m, fmi2ValueReference vr) {
    double *cells[] = {&m->u, &m->y, &m->work, &m->a};
    return vr < 4 ? cells[vr] : NULL;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) {
        double *v = cell(c, vr[i]);
        if (!v) return fmi2Error;
        value[i] = *v;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) {
        double *v = cell(c, vr[i]);
        if (!v) return fmi2Error;
        *v = value[i];
    }
    return fmi2OK;
}

#define NONE(name, type)                                                                              \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, type value[]) {        \
        (void)c, (void)vr, (void)value;                                                               \
        return n ? fmi2Error : fmi2OK;                                                                \
    }
NONE(fmi2GetInteger, fmi2Integer)
NONE(fmi2GetBoolean, fmi2Boolean)
NONE(fmi2GetString, fmi2String)
NONE(fmi2SetInteger, const fmi2Integer)
NONE(fmi2SetBoolean, const fmi2Boolean)
NONE(fmi2SetString, const fmi2String)

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)t, (void)h, (void)no_prior;
    Instance *m = c;
    double x = m->y, a = m->a, b = m->u * 1e-6;
    for (long i = 0, n = (long)m->work; i < n; i++) x = x * a + b;
    m->y = x;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return c ? fmi2Error : fmi2Error; }
