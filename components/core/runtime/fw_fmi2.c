/* FMI 2.0 Co-Simulation and Model Exchange interfaces on top of the frictwin runtime (shared by every
 * model; Model Exchange where the model provides it). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fw_runtime.h"

#define INST ((FwInstance *)c)
#define CHECK_INSTANCE \
    if (!c) return fmi2Error
#define MAX_BATCH 64

static const char REALS[] = {FW_TYPE_REAL, '\0'};
static const char INTEGERS[] = {FW_TYPE_INTEGER, FW_TYPE_ENUMERATION, '\0'};
static const char BOOLEANS[] = {FW_TYPE_BOOLEAN, '\0'};

/* the body of a getter or setter of a type that the runtime holds as double: converts
 * MAX_BATCH values at a time through a buffer */
#define GET_AS_DOUBLES(TYPES, CONVERT)                                                \
    double buffer[MAX_BATCH];                                                         \
    size_t i, done;                                                                   \
    CHECK_INSTANCE;                                                                   \
    for (done = 0; done < nvr; done += MAX_BATCH) {                                   \
        size_t n = nvr - done < MAX_BATCH ? nvr - done : MAX_BATCH;                   \
        if (fw_get(INST, vr + done, n, buffer, TYPES) != FW_OK) return fmi2Error;     \
        for (i = 0; i < n; i++) value[done + i] = CONVERT(buffer[i]);                 \
    }                                                                                 \
    return fmi2OK

#define SET_AS_DOUBLES(TYPES, CONVERT)                                                \
    double buffer[MAX_BATCH];                                                         \
    size_t i, done;                                                                   \
    CHECK_INSTANCE;                                                                   \
    for (done = 0; done < nvr; done += MAX_BATCH) {                                   \
        size_t n = nvr - done < MAX_BATCH ? nvr - done : MAX_BATCH;                   \
        for (i = 0; i < n; i++) buffer[i] = CONVERT(value[done + i]);                 \
        if (fw_set(INST, vr + done, n, buffer, TYPES) != FW_OK) return fmi2Error;     \
    }                                                                                 \
    return fmi2OK

#define TO_DOUBLE(x) ((double)(x))
#define TO_BOOLEAN(x) ((x) != 0.0 ? fmi2True : fmi2False)
#define FROM_BOOLEAN(x) ((x) ? 1.0 : 0.0)

static void fmi2_log(FwInstance *inst, FwStatus status, const char *category, const char *message) {
    const fmi2CallbackFunctions *f = (const fmi2CallbackFunctions *)inst->callbacks;
    char escaped[2048];
    size_t i, j = 0;
    for (i = 0; message[i] && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    if (f && f->logger) f->logger(f->componentEnvironment, inst->name, (fmi2Status)status, category, escaped);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE;
    INST->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    FwInstance *inst;
    fmi2CallbackFunctions *copy;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    copy = (fmi2CallbackFunctions *)malloc(sizeof *copy);
    if (!copy) return NULL;
    *copy = *functions;
    inst = fw_instantiate(instanceName, fmi2_log, functions->componentEnvironment, copy, loggingOn);
    if (!inst) {
        free(copy);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && !(fmuType == fmi2ModelExchange && fw_model.model_exchange)) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s supports Co-Simulation only", fw_model.name);
        fmi2FreeInstance(inst);
        return NULL;
    }
    inst->model_exchange = fmuType == fmi2ModelExchange;
    if (fw_check_token(inst, fmuGUID) != FW_OK) {
        fmi2FreeInstance(inst);
        return NULL;
    }
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    free(INST->callbacks);
    fw_free(INST);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE;
    return (fmi2Status)fw_setup(INST, toleranceDefined, tolerance, startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_enter_initialization(INST);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_exit_initialization(INST);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_terminate(INST);
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_reset(INST);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_get(INST, vr, nvr, value, REALS);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_set(INST, vr, nvr, value, REALS);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    GET_AS_DOUBLES(INTEGERS, fw_to_int32);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    SET_AS_DOUBLES(INTEGERS, TO_DOUBLE);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    GET_AS_DOUBLES(BOOLEANS, TO_BOOLEAN);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    SET_AS_DOUBLES(BOOLEANS, FROM_BOOLEAN);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_get_strings(INST, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_set_strings(INST, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_state_get(INST, (FwState **)FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_state_set(INST, (const FwState *)FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE;
    if (FMUstate) {
        fw_state_free((FwState *)*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK_INSTANCE;
    if (!FMUstate || !size) return fmi2Error;
    *size = fw_state_size(INST, (const FwState *)FMUstate);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_state_serialize(INST, (const FwState *)FMUstate,
                                          (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_state_deserialize(INST, (const unsigned char *)serializedState, size,
                                            (FwState **)FMUstate);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    CHECK_INSTANCE;
    return (fmi2Status)fw_do_step(INST, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    CHECK_INSTANCE;
    *value = INST->mode == FW_MODE_ERROR ? fmi2Error : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE;
    if (s != fmi2LastSuccessfulTime) return (fmi2Status)fw_not_supported(INST, "fmi2GetRealStatus");
    *value = INST->v[0];
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE;
    if (s != fmi2Terminated) return (fmi2Status)fw_not_supported(INST, "fmi2GetBooleanStatus");
    *value = fmi2False;
    return fmi2OK;
}

/* ---------------------------------------------------------------- not supported - */

/* UNSUPPORTED(name, parameter list, the parameters it ignores): logs "<name> is not supported" */
#define UNSUPPORTED(NAME, PARAMETERS, UNUSED)             \
    fmi2Status NAME PARAMETERS {                          \
        UNUSED;                                           \
        CHECK_INSTANCE;                                   \
        return (fmi2Status)fw_not_supported(INST, #NAME); \
    }

/* input and output derivatives: only empty requests succeed */
#define UNSUPPORTED_IF_ANY(NAME, PARAMETERS, UNUSED)                          \
    fmi2Status NAME PARAMETERS {                                              \
        UNUSED;                                                               \
        CHECK_INSTANCE;                                                       \
        return nvr == 0 ? fmi2OK : (fmi2Status)fw_not_supported(INST, #NAME); \
    }

#define IO_DERIVATIVES(CONST) \
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], \
     CONST fmi2Real value[])
#define ARRAY(CONST) (fmi2Component c, CONST fmi2Real values[], size_t n)
#define STATUS(TYPE) (fmi2Component c, const fmi2StatusKind s, TYPE *value)
#define NONE (fmi2Component c)

UNSUPPORTED_IF_ANY(fmi2SetRealInputDerivatives, IO_DERIVATIVES(const), ((void)vr, (void)order, (void)value))
UNSUPPORTED_IF_ANY(fmi2GetRealOutputDerivatives, IO_DERIVATIVES(), ((void)vr, (void)order, (void)value))
UNSUPPORTED(fmi2GetIntegerStatus, STATUS(fmi2Integer), ((void)s, (void)value))
UNSUPPORTED(fmi2GetStringStatus, STATUS(fmi2String), ((void)s, (void)value))
UNSUPPORTED(fmi2CancelStep, NONE, (void)0)
UNSUPPORTED(fmi2GetDirectionalDerivative,
            (fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
             const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
             fmi2Real dvUnknown[]),
            ((void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown))

/* ---------------------------------------------------------------- Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_enter_event(INST);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_enter_continuous(INST);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    CHECK_INSTANCE;
    if (!info) return fmi2Error;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return (fmi2Status)fw_me_update_discrete(INST);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return (fmi2Status)fw_me_completed_step(INST);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_set_time(INST, time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_set_states(INST, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_get_derivatives(INST, derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_get_indicators(INST, eventIndicators, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_get_states(INST, x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK_INSTANCE;
    return (fmi2Status)fw_me_get_nominals(INST, x_nominal, nx);
}
