/* FMI 3.0 Co-Simulation and Model Exchange interfaces on top of the frictwin runtime (shared by every
 * model; Model Exchange where the model provides it). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fw_runtime.h"

#define INST ((FwInstance *)instance)
#define CHECK_INSTANCE \
    if (!instance) return fmi3Error
#define MAX_BATCH 64

static const char REALS[] = {FW_TYPE_REAL, '\0'};
static const char INT32S[] = {FW_TYPE_INTEGER, '\0'};
static const char ENUMERATIONS[] = {FW_TYPE_ENUMERATION, '\0'}; /* FMI 3: get and set as Int64 */
static const char BOOLEANS[] = {FW_TYPE_BOOLEAN, '\0'};

/* a getter and a setter of a type that the runtime holds as double: they convert MAX_BATCH
 * values at a time through a buffer */
#define ACCESS_AS_DOUBLES(NAME, TYPE, TYPES, TO_FMI, FROM_FMI)                                          \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],      \
                             size_t nValueReferences, TYPE values[], size_t nValues) {                \
        double buffer[MAX_BATCH];                                                                     \
        size_t i, done;                                                                               \
        CHECK_INSTANCE;                                                                               \
        if (nValues < nValueReferences) return fmi3Error;                                             \
        for (done = 0; done < nValueReferences; done += MAX_BATCH) {                                  \
            size_t n = nValueReferences - done < MAX_BATCH ? nValueReferences - done : MAX_BATCH;     \
            if (fw_get(INST, valueReferences + done, n, buffer, TYPES) != FW_OK) return fmi3Error;    \
            for (i = 0; i < n; i++) values[done + i] = TO_FMI(buffer[i]);                            \
        }                                                                                             \
        return fmi3OK;                                                                                \
    }                                                                                                 \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],      \
                             size_t nValueReferences, const TYPE values[], size_t nValues) {          \
        double buffer[MAX_BATCH];                                                                     \
        size_t i, done;                                                                               \
        CHECK_INSTANCE;                                                                               \
        if (nValues < nValueReferences) return fmi3Error;                                             \
        for (done = 0; done < nValueReferences; done += MAX_BATCH) {                                  \
            size_t n = nValueReferences - done < MAX_BATCH ? nValueReferences - done : MAX_BATCH;     \
            for (i = 0; i < n; i++) buffer[i] = FROM_FMI(values[done + i]);                          \
            if (fw_set(INST, valueReferences + done, n, buffer, TYPES) != FW_OK) return fmi3Error;    \
        }                                                                                             \
        return fmi3OK;                                                                                \
    }

#define TO_DOUBLE(x) ((double)(x))
#define TO_INT64(x) ((fmi3Int64)fw_to_int32(x)) /* Enumeration values are 32-bit in this runtime */
#define TO_BOOLEAN(x) ((x) != 0.0)
#define FROM_BOOLEAN(x) ((x) ? 1.0 : 0.0)

typedef struct {
    fmi3LogMessageCallback log_message;
} Callbacks3;

static void fmi3_log(FwInstance *inst, FwStatus status, const char *category, const char *message) {
    const Callbacks3 *cb = (const Callbacks3 *)inst->callbacks;
    char text[1400];
    if (!cb || !cb->log_message) return;
    /* FMI 3 messages carry no instance name: prefix it */
    snprintf(text, sizeof text, "%s: %s", inst->name, message);
    cb->log_message(inst->env, (fmi3Status)status, category, text);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE;
    INST->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    FwInstance *inst;
    Callbacks3 *cb;
    (void)resourcePath;
    (void)visible;
    if (!fw_model.model_exchange) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, FW_LOG_ERROR, "Model Exchange is not supported");
        return NULL;
    }
    cb = (Callbacks3 *)malloc(sizeof *cb);
    if (!cb) return NULL;
    cb->log_message = logMessage;
    inst = fw_instantiate(instanceName, fmi3_log, instanceEnvironment, cb, loggingOn);
    if (!inst) {
        free(cb);
        return NULL;
    }
    inst->model_exchange = 1;
    if (fw_check_token(inst, instantiationToken) != FW_OK) {
        fmi3FreeInstance(inst);
        return NULL;
    }
    return inst;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    FwInstance *inst;
    Callbacks3 *cb;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    cb = (Callbacks3 *)malloc(sizeof *cb);
    if (!cb) return NULL;
    cb->log_message = logMessage;
    inst = fw_instantiate(instanceName, fmi3_log, instanceEnvironment, cb, loggingOn);
    if (!inst) {
        free(cb);
        return NULL;
    }
    if (eventModeUsed) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "%s has no event mode", fw_model.name);
        fmi3FreeInstance(inst);
        return NULL;
    }
    if (fw_check_token(inst, instantiationToken) != FW_OK) {
        fmi3FreeInstance(inst);
        return NULL;
    }
    return inst;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, FW_LOG_ERROR, "Scheduled Execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    free(INST->callbacks);
    fw_free(INST);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE;
    if (fw_setup(INST, toleranceDefined, tolerance, startTime) != FW_OK) return fmi3Error;
    return (fmi3Status)fw_enter_initialization(INST);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_exit_initialization(INST);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    if (!INST->model_exchange) return (fmi3Status)fw_not_supported(INST, "fmi3EnterEventMode");
    return (fmi3Status)fw_me_enter_event(INST);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_terminate(INST);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_reset(INST);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE;
    if (nValues < nValueReferences) return fmi3Error;
    return (fmi3Status)fw_get(INST, valueReferences, nValueReferences, values, REALS);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE;
    if (nValues < nValueReferences) return fmi3Error;
    return (fmi3Status)fw_set(INST, valueReferences, nValueReferences, values, REALS);
}

ACCESS_AS_DOUBLES(Int32, fmi3Int32, INT32S, fw_to_int32, TO_DOUBLE)
ACCESS_AS_DOUBLES(Int64, fmi3Int64, ENUMERATIONS, TO_INT64, TO_DOUBLE)
ACCESS_AS_DOUBLES(Boolean, fmi3Boolean, BOOLEANS, TO_BOOLEAN, FROM_BOOLEAN)

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    CHECK_INSTANCE;
    if (nValues < nValueReferences) return fmi3Error;
    return (fmi3Status)fw_get_strings(INST, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    CHECK_INSTANCE;
    if (nValues < nValueReferences) return fmi3Error;
    return (fmi3Status)fw_set_strings(INST, valueReferences, nValueReferences, values);
}

/* Types this library has no variables of: only empty requests succeed. */
#define UNSUPPORTED_ACCESS(NAME, CONST, TYPE)                                                     \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],            \
                    size_t nValueReferences, CONST TYPE values[], size_t nValues) {               \
        (void)valueReferences;                                                                    \
        (void)values;                                                                             \
        (void)nValues;                                                                            \
        CHECK_INSTANCE;                                                                           \
        return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, #NAME);        \
    }

UNSUPPORTED_ACCESS(fmi3GetFloat32, , fmi3Float32)
UNSUPPORTED_ACCESS(fmi3GetInt8, , fmi3Int8)
UNSUPPORTED_ACCESS(fmi3GetUInt8, , fmi3UInt8)
UNSUPPORTED_ACCESS(fmi3GetInt16, , fmi3Int16)
UNSUPPORTED_ACCESS(fmi3GetUInt16, , fmi3UInt16)
UNSUPPORTED_ACCESS(fmi3GetUInt32, , fmi3UInt32)
UNSUPPORTED_ACCESS(fmi3GetUInt64, , fmi3UInt64)
UNSUPPORTED_ACCESS(fmi3SetFloat32, const, fmi3Float32)
UNSUPPORTED_ACCESS(fmi3SetInt8, const, fmi3Int8)
UNSUPPORTED_ACCESS(fmi3SetUInt8, const, fmi3UInt8)
UNSUPPORTED_ACCESS(fmi3SetInt16, const, fmi3Int16)
UNSUPPORTED_ACCESS(fmi3SetUInt16, const, fmi3UInt16)
UNSUPPORTED_ACCESS(fmi3SetUInt32, const, fmi3UInt32)
UNSUPPORTED_ACCESS(fmi3SetUInt64, const, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    CHECK_INSTANCE;
    return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    CHECK_INSTANCE;
    return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    CHECK_INSTANCE;
    return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    CHECK_INSTANCE;
    return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetNumberOfVariableDependencies (see modelDescription.xml)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetVariableDependencies (see modelDescription.xml)");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_state_get(INST, (FwState **)FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_state_set(INST, (const FwState *)FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE;
    if (FMUState) {
        fw_state_free((FwState *)*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    CHECK_INSTANCE;
    if (!FMUState || !size) return fmi3Error;
    *size = fw_state_size(INST, (const FwState *)FMUState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_state_serialize(INST, (const FwState *)FMUState, (unsigned char *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_state_deserialize(INST, (const unsigned char *)serializedState, size,
                                            (FwState **)FMUState);
}

#define UNSUPPORTED_DERIVATIVE(NAME)                                                                   \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,      \
                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],       \
                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {                    \
        (void)unknowns;                                                                                \
        (void)nUnknowns;                                                                               \
        (void)knowns;                                                                                  \
        (void)nKnowns;                                                                                 \
        (void)seed;                                                                                    \
        (void)nSeed;                                                                                   \
        (void)sensitivity;                                                                             \
        (void)nSensitivity;                                                                            \
        CHECK_INSTANCE;                                                                                \
        return (fmi3Status)fw_not_supported(INST, #NAME);                                              \
    }

UNSUPPORTED_DERIVATIVE(fmi3GetDirectionalDerivative)
UNSUPPORTED_DERIVATIVE(fmi3GetAdjointDerivative)

#define UNSUPPORTED_0(NAME)                                \
    fmi3Status NAME(fmi3Instance instance) {               \
        CHECK_INSTANCE;                                    \
        return (fmi3Status)fw_not_supported(INST, #NAME);  \
    }

UNSUPPORTED_0(fmi3EnterConfigurationMode)
UNSUPPORTED_0(fmi3ExitConfigurationMode)
UNSUPPORTED_0(fmi3EvaluateDiscreteStates)
UNSUPPORTED_0(fmi3EnterStepMode)

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_enter_continuous(INST);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3SetShiftFraction");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    CHECK_INSTANCE;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return (fmi3Status)fw_me_update_discrete(INST);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return (fmi3Status)fw_me_completed_step(INST);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_set_time(INST, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_set_states(INST, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_get_derivatives(INST, derivatives, nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_get_indicators(INST, eventIndicators, nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_get_states(INST, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    CHECK_INSTANCE;
    return (fmi3Status)fw_me_get_nominals(INST, nominals, nContinuousStates);
}

/* the numbers of the Model Exchange interface (0 where the model has none) */
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    CHECK_INSTANCE;
    if (!nEventIndicators) return fmi3Error;
    *nEventIndicators = fw_model.model_exchange ? fw_model.n_indicators : 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    CHECK_INSTANCE;
    if (!nContinuousStates) return fmi3Error;
    *nContinuousStates = fw_model.model_exchange ? fw_model.n_states : 0;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    CHECK_INSTANCE;
    return nValueReferences == 0 ? fmi3OK : (fmi3Status)fw_not_supported(INST, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    FwStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE;
    status = fw_do_step(INST, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = INST->v[0];
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    CHECK_INSTANCE;
    return (fmi3Status)fw_not_supported(INST, "fmi3ActivateModelPartition");
}
