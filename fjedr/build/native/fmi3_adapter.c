/* fmi3_adapter.c - FMI 3.0 co-simulation on top of an FMI 2.0 implementation in the same file.
 *
 * Included by fmi3_plant.c after the FMI 2.0 code (whose fmi2* functions are renamed and static
 * there, see fmi3_glue.h) and after fj3_vars.h, the table of FMI 3.0 variables: each one is
 * FJ3_VARS[vr] = {name, type, first FMI 2.0 value reference, number of elements}, so that an
 * array variable (theta: n values) is n consecutive FMI 2.0 scalars (theta[1] .. theta[n]).
 * Behaviour, messages and the FMU state are those of the FMI 2.0 code; the status codes map one
 * to one (fmi3OK .. fmi3Fatal).  No event mode, no clocks, no intermediate update. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef struct {
    fmi2Component c2;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    fmi2CallbackFunctions cb;
} Inst3;

static void fj3_logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status st, fmi2String cat,
                       fmi2String msg, ...)
{
    Inst3 *a = (Inst3 *)e;
    char buf[2048];
    va_list ap;
    (void)name;
    if (!a || !a->log)
        return;
    va_start(ap, msg);
    vsnprintf(buf, sizeof buf, msg, ap);
    va_end(ap);
    a->log(a->env, (fmi3Status)st, cat, buf);
}

static fmi3Status fj3_status(fmi2Status s) { return s == fmi2Pending ? fmi3Error : (fmi3Status)s; }

static fmi3Status fj3_error(fmi3Instance instance, const char *what)
{
    Inst3 *a = (Inst3 *)instance;
    if (a && a->log)
        a->log(a->env, fmi3Error, "logStatusError", what);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Inst3 *a;
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed || nRequiredIntermediateVariables) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "event mode and intermediate variables are not supported (hasEventMode = false)");
        return NULL;
    }
    a = (Inst3 *)calloc(1, sizeof *a);
    if (!a)
        return NULL;
    a->env = instanceEnvironment;
    a->log = logMessage;
    a->cb.logger = fj3_logger;
    a->cb.componentEnvironment = a;
    a->c2 = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath, &a->cb,
                            visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    if (!a->c2) {
        free(a);
        return NULL;
    }
    return a;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Inst3 *a = (Inst3 *)instance;
    if (!a)
        return;
    fmi2FreeInstance(a->c2);
    free(a);
}

#define C2(instance) (((Inst3 *)(instance))->c2)
#define NEED(instance) do { if (!(instance)) return fmi3Error; } while (0)

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    NEED(instance);
    return fj3_status(fmi2SetDebugLogging(C2(instance), loggingOn ? fmi2True : fmi2False, nCategories, categories));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    fmi2Status s;
    NEED(instance);
    s = fmi2SetupExperiment(C2(instance), toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                            stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (s != fmi2OK)
        return fj3_status(s);
    return fj3_status(fmi2EnterInitializationMode(C2(instance)));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    NEED(instance);
    return fj3_status(fmi2ExitInitializationMode(C2(instance)));
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    NEED(instance);
    return fj3_status(fmi2Terminate(C2(instance)));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    NEED(instance);
    return fj3_status(fmi2Reset(C2(instance)));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmi2Status s;
    NEED(instance);
    s = fmi2DoStep(C2(instance), currentCommunicationPoint, communicationStepSize,
                   noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = s == fmi2OK || s == fmi2Warning ? currentCommunicationPoint + communicationStepSize
                                                             : currentCommunicationPoint;
    return fj3_status(s);
}

/* ------------------------------------------------------------------ values: arrays as runs of FMI 2.0 scalars */


static const fj3_var *fj3_lookup(fmi3Instance instance, fmi3ValueReference vr, int type, const char *what)
{
    char msg[256];
    if (vr >= FJ3_NVARS || FJ3_VARS[vr].type != type) {
        snprintf(msg, sizeof msg, "%s: %s: value reference %u is %s", FJ3_MODEL_NAME, what, (unsigned)vr,
                 vr >= FJ3_NVARS ? "unknown" : "of another type");
        fj3_error(instance, msg);
        return NULL;
    }
    return &FJ3_VARS[vr];
}

static int fj3_count(fmi3Instance instance, const fmi3ValueReference vrs[], size_t nvr, size_t nValues, int type,
                     const char *what)
{
    size_t i, total = 0;
    char msg[256];
    for (i = 0; i < nvr; ++i) {
        const fj3_var *v = fj3_lookup(instance, vrs[i], type, what);
        if (!v)
            return 0;
        total += (size_t)v->count;
    }
    if (total != nValues) {
        snprintf(msg, sizeof msg, "%s: %s: nValues = %u, but the variables have %u values", FJ3_MODEL_NAME, what,
                 (unsigned)nValues, (unsigned)total);
        fj3_error(instance, msg);
        return 0;
    }
    return 1;
}

#define FJ3_ELEMENTS(v, vr2) do { int j_; for (j_ = 0; j_ < (v)->count; ++j_) (vr2)[j_] = (fmi2ValueReference)((v)->first + j_); } while (0)

/* The body of an fmi3Get<T>: for each variable, fmi2 GET2 of its run of FMI 2.0 scalars into a
 * buffer of T2, then values[k] = CONV(element j). */
#define FJ3_GET(T2, GET2, TYPE3, what, CONV) do { \
        size_t i, k = 0; \
        NEED(instance); \
        if (!fj3_count(instance, vrs, nvr, nValues, TYPE3, what)) \
            return fmi3Error; \
        for (i = 0; i < nvr; ++i) { \
            const fj3_var *v = &FJ3_VARS[vrs[i]]; \
            fmi2ValueReference vr2[FJ3_MAXCOUNT]; \
            T2 tmp[FJ3_MAXCOUNT]; \
            fmi2Status s; \
            int j; \
            FJ3_ELEMENTS(v, vr2); \
            s = GET2(C2(instance), vr2, (size_t)v->count, tmp); \
            if (s != fmi2OK) \
                return fj3_status(s); \
            for (j = 0; j < v->count; ++j) \
                values[k++] = CONV(tmp[j]); \
        } \
        return fmi3OK; \
    } while (0)

/* The body of an fmi3Set<T>: for each variable, its values converted (CONV) to T2, then fmi2 SET2. */
#define FJ3_SET(T2, SET2, TYPE3, what, CONV) do { \
        size_t i, k = 0; \
        NEED(instance); \
        if (!fj3_count(instance, vrs, nvr, nValues, TYPE3, what)) \
            return fmi3Error; \
        for (i = 0; i < nvr; ++i) { \
            const fj3_var *v = &FJ3_VARS[vrs[i]]; \
            fmi2ValueReference vr2[FJ3_MAXCOUNT]; \
            T2 tmp[FJ3_MAXCOUNT]; \
            fmi2Status s; \
            int j; \
            FJ3_ELEMENTS(v, vr2); \
            for (j = 0; j < v->count; ++j) \
                tmp[j] = CONV(values[k++]); \
            s = SET2(C2(instance), vr2, (size_t)v->count, tmp); \
            if (s != fmi2OK) \
                return fj3_status(s); \
        } \
        return fmi3OK; \
    } while (0)

#define FJ3_SAME(x) (x)
#define FJ3_TO_INT32(x) ((fmi3Int32)(x))
#define FJ3_TO_INT2(x) ((fmi2Integer)(x))
#define FJ3_TO_BOOL3(x) ((x) ? fmi3True : fmi3False)
#define FJ3_TO_BOOL2(x) ((x) ? fmi2True : fmi2False)

/* fmi3Get<Name> and fmi3Set<Name> for FMI 3.0 values of T3 held as FMI 2.0 values of T2 (KIND2: fmi2Get/Set<KIND2>),
 * converted by TO3 and TO2. */
#define FJ3_GET_SET(Name, T3, T2, KIND2, TYPE3, TO3, TO2) \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vrs[], size_t nvr, T3 values[], \
                             size_t nValues) \
    { \
        FJ3_GET(T2, fmi2Get##KIND2, TYPE3, "fmi3Get" #Name, TO3); \
    } \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vrs[], size_t nvr, const T3 values[], \
                             size_t nValues) \
    { \
        FJ3_SET(T2, fmi2Set##KIND2, TYPE3, "fmi3Set" #Name, TO2); \
    }
FJ3_GET_SET(Float64, fmi3Float64, fmi2Real, Real, FJ3_FLOAT64, FJ3_SAME, FJ3_SAME)
FJ3_GET_SET(Int32, fmi3Int32, fmi2Integer, Integer, FJ3_INT32, FJ3_TO_INT32, FJ3_TO_INT2)
FJ3_GET_SET(Boolean, fmi3Boolean, fmi2Boolean, Boolean, FJ3_BOOLEAN, FJ3_TO_BOOL3, FJ3_TO_BOOL2)
FJ3_GET_SET(String, fmi3String, fmi2String, String, FJ3_STRING, FJ3_SAME, FJ3_SAME)
#undef FJ3_GET_SET

/* ------------------------------------------------------------------ FMU state: the FMI 2.0 state */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    NEED(instance);
    return fj3_status(fmi2GetFMUstate(C2(instance), (fmi2FMUstate *)FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    NEED(instance);
    return fj3_status(fmi2SetFMUstate(C2(instance), (fmi2FMUstate)FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    NEED(instance);
    return fj3_status(fmi2FreeFMUstate(C2(instance), (fmi2FMUstate *)FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    NEED(instance);
    return fj3_status(fmi2SerializedFMUstateSize(C2(instance), (fmi2FMUstate)FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    NEED(instance);
    return fj3_status(fmi2SerializeFMUstate(C2(instance), (fmi2FMUstate)FMUState, (fmi2Byte *)serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    NEED(instance);
    return fj3_status(fmi2DeSerializeFMUstate(C2(instance), (const fmi2Byte *)serializedState, size,
                                              (fmi2FMUstate *)FMUState));
}
