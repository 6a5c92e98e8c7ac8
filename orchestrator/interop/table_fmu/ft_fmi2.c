/* frictwin table FMU: the FMI 2.0 Co-Simulation interface (no inputs, no parameters). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "ft_table.h"

typedef struct {
    FtTable table;
    fmi2CallbackFunctions callbacks;
    char name[256];
    int64_t start_ns, stop_ns; /* stop_ns < start_ns: no stop time */
} Instance;

#define INST ((Instance *)c)
#define CHECK_INSTANCE \
    if (!c) return fmi2Error

static void say(const fmi2CallbackFunctions *f, const char *name, fmi2Status status, const char *message) {
    if (f && f->logger) f->logger(f->componentEnvironment, name, status, "logStatusError", "%s", message);
}

static fmi2Status error(Instance *inst, const char *message) {
    say(&inst->callbacks, inst->name, fmi2Error, message);
    return fmi2Error;
}

/* a file: URI (file:///dir, file:/dir, file://localhost/dir), percent-decoded, into path */
static int uri_to_path(const char *uri, char *path, size_t size) {
    size_t i = 0;
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0)
        p += 16;
    else if (strncmp(p, "file:///", 8) == 0)
        p += 7;
    else if (strncmp(p, "file:/", 6) == 0)
        p += 5;
    else
        return -1;
    for (; *p && i + 1 < size; p++) {
        unsigned int byte;
        if (*p == '%' && sscanf(p + 1, "%2x", &byte) == 1) {
            path[i++] = (char)byte;
            p += 2;
        } else {
            path[i++] = *p;
        }
    }
    path[i] = '\0';
    return *p ? -1 : 0;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)loggingOn;
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    char dir[4096], message[FT_ERROR_SIZE + 64];
    const char *name = instanceName ? instanceName : "table";
    (void)visible;
    (void)loggingOn;
    if (fmuType != fmi2CoSimulation) {
        say(functions, name, fmi2Error, "the table FMU supports Co-Simulation only");
        return NULL;
    }
    if (!fmuResourceLocation || uri_to_path(fmuResourceLocation, dir, sizeof dir) != 0) {
        say(functions, name, fmi2Error, "fmuResourceLocation is not a file: URI");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof *inst);
    if (!inst) return NULL;
    if (functions) inst->callbacks = *functions;
    snprintf(inst->name, sizeof inst->name, "%s", name);
    if (ft_load(&inst->table, dir) != 0 || (fmuGUID && strcmp(fmuGUID, inst->table.token) != 0)) {
        snprintf(message, sizeof message, "%s", inst->table.error[0] ? inst->table.error :
                 "the GUID is not the one in resources/table.cfg");
        say(functions, name, fmi2Error, message);
        ft_free(&inst->table);
        free(inst);
        return NULL;
    }
    inst->start_ns = inst->table.times[0];
    inst->stop_ns = inst->start_ns - 1;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    ft_free(&INST->table);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    CHECK_INSTANCE;
    INST->start_ns = ft_ns(startTime);
    INST->stop_ns = stopTimeDefined ? ft_ns(stopTime) : INST->start_ns - 1;
    if (ft_covers(&INST->table, INST->start_ns, INST->stop_ns) != 0) return error(INST, INST->table.error);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE;
    return ft_sample(&INST->table, INST->start_ns) == 0 ? fmi2OK : error(INST, INST->table.error);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE;
    INST->start_ns = INST->table.times[0];
    INST->stop_ns = INST->start_ns - 1;
    return ft_sample(&INST->table, INST->start_ns) == 0 ? fmi2OK : error(INST, INST->table.error);
}

/* the column of a value reference of FMI 2.0 kind `kind` (-1 time), or -2 with the error logged */
static long column(Instance *inst, fmi2ValueReference vr, int kind, const char *type) {
    char message[128];
    if (vr >= 1 && vr <= inst->table.cols && ft_fmi2_kind(inst->table.types[vr - 1]) == kind) return (long)vr - 1;
    snprintf(message, sizeof message, "value reference %u is not a %s output of the table", vr, type);
    error(inst, message);
    return -2;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    CHECK_INSTANCE;
    for (i = 0; i < nvr; i++) {
        long k = vr[i] == 0 ? -1 : column(INST, vr[i], 0, "Real");
        if (k < -1) return fmi2Error;
        value[i] = k < 0 ? INST->table.now_ns / 1e9 : INST->table.real_now[k]; /* vr 0: time */
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    size_t i;
    CHECK_INSTANCE;
    for (i = 0; i < nvr; i++) {
        long k = column(INST, vr[i], 1, "Integer");
        if (k < 0) return fmi2Error;
        value[i] = (fmi2Integer)INST->table.int_now[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i;
    CHECK_INSTANCE;
    for (i = 0; i < nvr; i++) {
        long k = column(INST, vr[i], 2, "Boolean");
        if (k < 0) return fmi2Error;
        value[i] = INST->table.int_now[k] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    CHECK_INSTANCE;
    return nvr ? error(INST, "the table has no String variables") : fmi2OK;
}

#define NO_SET(NAME, TYPE)                                                                       \
    fmi2Status fmi2Set##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,         \
                             const TYPE value[]) {                                               \
        (void)vr;                                                                                \
        (void)value;                                                                             \
        CHECK_INSTANCE;                                                                          \
        return nvr ? error(INST, "the table has no inputs or parameters to set") : fmi2OK;      \
    }
NO_SET(Real, fmi2Real)
NO_SET(Integer, fmi2Integer)
NO_SET(Boolean, fmi2Boolean)
NO_SET(String, fmi2String)

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE;
    if (communicationStepSize < 0) return error(INST, "negative communication step");
    if (ft_sample(&INST->table, ft_ns(currentCommunicationPoint) + ft_ns(communicationStepSize)) != 0)
        return error(INST, INST->table.error);
    return fmi2OK;
}

/* what the table does not support */
#define UNSUPPORTED(MESSAGE)           \
    CHECK_INSTANCE;                    \
    return error(INST, MESSAGE)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    UNSUPPORTED("FMU states are not supported");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    UNSUPPORTED("directional derivatives are not supported");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    CHECK_INSTANCE;
    return nvr ? error(INST, "the table has no inputs") : fmi2OK;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED("output derivatives are not supported");
}
fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED("doStep is never asynchronous"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    UNSUPPORTED("doStep is never asynchronous");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s;
    (void)value;
    UNSUPPORTED("doStep is never asynchronous");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    UNSUPPORTED("doStep is never asynchronous");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    CHECK_INSTANCE;
    if (!value) return fmi2Error;
    *value = fmi2False; /* fmi2Terminated: the table never asks to stop */
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    UNSUPPORTED("doStep is never asynchronous");
}
