/* frictwin table FMU: the FMI 3.0 Co-Simulation interface (no inputs, no parameters, no arrays). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "ft_table.h"

typedef struct {
    FtTable table;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char name[256];
    int64_t start_ns;
} Instance;

#define INST ((Instance *)instance)
#define CHECK_INSTANCE \
    if (!instance) return fmi3Error

static fmi3Status error(Instance *inst, const char *message) {
    char text[FT_ERROR_SIZE + 300];
    snprintf(text, sizeof text, "%s: %s", inst->name, message); /* FMI 3 messages carry no instance name */
    if (inst->log) inst->log(inst->env, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)loggingOn;
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    (void)visible;
    (void)loggingOn;
    (void)eventModeUsed;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    inst = (Instance *)calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->env = instanceEnvironment;
    inst->log = logMessage;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : "table");
    if (!resourcePath) {
        error(inst, "no resourcePath: the table is in resources/");
    } else if (ft_load(&inst->table, resourcePath) != 0) {
        error(inst, inst->table.error);
    } else if (instantiationToken && strcmp(instantiationToken, inst->table.token) != 0) {
        error(inst, "the instantiation token is not the one in resources/table.cfg");
    } else {
        inst->start_ns = inst->table.times[0];
        return inst;
    }
    ft_free(&inst->table);
    free(inst);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "the table FMU is Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    return fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible, loggingOn,
                                        instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    ft_free(&INST->table);
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    CHECK_INSTANCE;
    INST->start_ns = ft_ns(startTime);
    if (ft_covers(&INST->table, INST->start_ns, stopTimeDefined ? ft_ns(stopTime) : INST->start_ns - 1) != 0 ||
        ft_sample(&INST->table, INST->start_ns) != 0)
        return error(INST, INST->table.error);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    CHECK_INSTANCE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE;
    INST->start_ns = INST->table.times[0];
    return ft_sample(&INST->table, INST->start_ns) == 0 ? fmi3OK : error(INST, INST->table.error);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    CHECK_INSTANCE;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = currentCommunicationPoint + communicationStepSize;
    if (communicationStepSize < 0) return error(INST, "negative communication step");
    if (ft_sample(&INST->table, ft_ns(currentCommunicationPoint) + ft_ns(communicationStepSize)) != 0)
        return error(INST, INST->table.error);
    return fmi3OK;
}

/* the column of a value reference of type `type` or `other` (-2 with the error logged; vr 0, the
 * time, is -1 for Float64) */
static long column(Instance *inst, fmi3ValueReference vr, int type, int other, const char *name) {
    char message[128];
    if (vr == 0 && type == FT_FLOAT64) return -1;
    if (vr >= 1 && vr <= inst->table.cols && (inst->table.types[vr - 1] == type || inst->table.types[vr - 1] == other))
        return (long)vr - 1;
    snprintf(message, sizeof message, "value reference %u is not a %s output of the table", vr, name);
    error(inst, message);
    return -2;
}

#define GETTER(NAME, TYPE, FT, OTHER, NOW)                                                                    \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],            \
                             size_t nValueReferences, TYPE values[], size_t nValues) {                      \
        size_t i;                                                                                           \
        CHECK_INSTANCE;                                                                                     \
        if (nValues != nValueReferences) return error(INST, "the table has no arrays: nValues must be nValueReferences"); \
        for (i = 0; i < nValueReferences; i++) {                                                            \
            long k = column(INST, valueReferences[i], FT, OTHER, #NAME);                                   \
            if (k < -1) return fmi3Error;                                                                   \
            values[i] = k < 0 ? (TYPE)(INST->table.now_ns / 1e9) : (TYPE)INST->table.NOW[k];               \
        }                                                                                                   \
        return fmi3OK;                                                                                      \
    }
GETTER(Float64, fmi3Float64, FT_FLOAT64, FT_FLOAT64, real_now)
GETTER(Float32, fmi3Float32, FT_FLOAT32, FT_FLOAT32, real_now)
GETTER(Int8, fmi3Int8, FT_INT8, FT_INT8, int_now)
GETTER(UInt8, fmi3UInt8, FT_UINT8, FT_UINT8, int_now)
GETTER(Int16, fmi3Int16, FT_INT16, FT_INT16, int_now)
GETTER(UInt16, fmi3UInt16, FT_UINT16, FT_UINT16, int_now)
GETTER(Int32, fmi3Int32, FT_INT32, FT_INT32, int_now)
GETTER(UInt32, fmi3UInt32, FT_UINT32, FT_UINT32, int_now)
GETTER(Int64, fmi3Int64, FT_INT64, FT_ENUMERATION, int_now)
GETTER(UInt64, fmi3UInt64, FT_UINT64, FT_UINT64, int_now)
GETTER(Boolean, fmi3Boolean, FT_BOOLEAN, FT_BOOLEAN, int_now)

#define NOTHING_TO_GET(NAME, TYPE)                                                                 \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, TYPE values[], size_t nValues) {           \
        (void)valueReferences;                                                                   \
        (void)values;                                                                            \
        (void)nValues;                                                                           \
        CHECK_INSTANCE;                                                                          \
        return nValueReferences ? error(INST, "the table has no " #NAME " variables") : fmi3OK;  \
    }
NOTHING_TO_GET(String, fmi3String)

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    CHECK_INSTANCE;
    return nValueReferences ? error(INST, "the table has no clocks") : fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    CHECK_INSTANCE;
    return nValueReferences ? error(INST, "the table has no Binary variables") : fmi3OK;
}

#define NO_SET(NAME, TYPE)                                                                         \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const TYPE values[], size_t nValues) {     \
        (void)valueReferences;                                                                   \
        (void)values;                                                                            \
        (void)nValues;                                                                           \
        CHECK_INSTANCE;                                                                          \
        return nValueReferences ? error(INST, "the table has no inputs or parameters to set") : fmi3OK; \
    }
NO_SET(Float32, fmi3Float32)
NO_SET(Float64, fmi3Float64)
NO_SET(Int8, fmi3Int8)
NO_SET(UInt8, fmi3UInt8)
NO_SET(Int16, fmi3Int16)
NO_SET(UInt16, fmi3UInt16)
NO_SET(Int32, fmi3Int32)
NO_SET(UInt32, fmi3UInt32)
NO_SET(Int64, fmi3Int64)
NO_SET(UInt64, fmi3UInt64)
NO_SET(Boolean, fmi3Boolean)
NO_SET(String, fmi3String)

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    CHECK_INSTANCE;
    return nValueReferences ? error(INST, "the table has no inputs or parameters to set") : fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    CHECK_INSTANCE;
    return nValueReferences ? error(INST, "the table has no clocks") : fmi3OK;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    CHECK_INSTANCE;
    if (nDependencies) *nDependencies = 0; /* the outputs depend on time only */
    return fmi3OK;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    CHECK_INSTANCE;
    return fmi3OK;
}

/* what the table does not support: an error naming it */
#define UNSUPPORTED(MESSAGE)           \
    CHECK_INSTANCE;                    \
    return error(INST, MESSAGE)
#define UNUSED(x) (void)(x)

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    UNUSED(FMUState);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    UNUSED(FMUState);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    UNUSED(FMUState);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    UNUSED(FMUState);
    UNUSED(size);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    UNUSED(FMUState);
    UNUSED(serializedState);
    UNUSED(size);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    UNUSED(serializedState);
    UNUSED(size);
    UNUSED(FMUState);
    UNSUPPORTED("FMU states are not supported");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNUSED(unknowns);
    UNUSED(nUnknowns);
    UNUSED(knowns);
    UNUSED(nKnowns);
    UNUSED(seed);
    UNUSED(nSeed);
    UNUSED(sensitivity);
    UNUSED(nSensitivity);
    UNSUPPORTED("derivatives are not supported");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNUSED(unknowns);
    UNUSED(nUnknowns);
    UNUSED(knowns);
    UNUSED(nKnowns);
    UNUSED(seed);
    UNUSED(nSeed);
    UNUSED(sensitivity);
    UNUSED(nSensitivity);
    UNSUPPORTED("derivatives are not supported");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { UNSUPPORTED("the table has no structural parameters"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { UNSUPPORTED("the table has no structural parameters"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(intervals);
    UNUSED(qualifiers);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(counters);
    UNUSED(resolutions);
    UNUSED(qualifiers);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(shifts);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(counters);
    UNUSED(resolutions);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(intervals);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(counters);
    UNUSED(resolutions);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(shifts);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(counters);
    UNUSED(resolutions);
    UNSUPPORTED("the table has no clocks");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    CHECK_INSTANCE;
    return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { UNSUPPORTED("the table is Co-Simulation only"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    UNUSED(enterEventMode);
    UNUSED(terminateSimulation);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    UNUSED(time);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    UNUSED(continuousStates);
    UNUSED(nContinuousStates);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    UNUSED(derivatives);
    UNUSED(nContinuousStates);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    UNUSED(eventIndicators);
    UNUSED(nEventIndicators);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    UNUSED(continuousStates);
    UNUSED(nContinuousStates);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    UNUSED(nominals);
    UNUSED(nContinuousStates);
    UNSUPPORTED("the table is Co-Simulation only");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    CHECK_INSTANCE;
    if (nEventIndicators) *nEventIndicators = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    CHECK_INSTANCE;
    if (nContinuousStates) *nContinuousStates = 0;
    return fmi3OK;
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    UNUSED(valueReferences);
    UNUSED(nValueReferences);
    UNUSED(orders);
    UNUSED(values);
    UNUSED(nValues);
    UNSUPPORTED("output derivatives are not supported");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    UNUSED(clockReference);
    UNUSED(activationTime);
    UNSUPPORTED("the table is Co-Simulation only");
}
