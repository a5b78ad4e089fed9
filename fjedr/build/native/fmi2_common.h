/* fmi2_common.h - the FMI 2.0 co-simulation code both native FMUs share (fmi2_fat.c, fmi2_plant.c).
 *
 * Each FMU is one translation unit: its fmi2_*.c defines what is its own, then includes this file,
 * which adds the rest (logging, mode checks, value lookup, the fmi2Get/Set functions that do not
 * depend on the model, the FMU state container and its checks, the functions the FMUs do not
 * provide).  Before the #include the FMU file defines:
 *
 *   Comp                 the instance: members cb, name[128], logging, mode, t_start, valid
 *   FMI2C_VAR            the type of a variable table row: {name, type, kind, index, start}
 *   FMI2C_VARS, FMI2C_NVARS, FMI2C_MODEL_NAME, FMI2C_GUID   from the generated *_vars.h
 *   FMI2C_REAL, FMI2C_INT (FMI2C_BOOL if Boolean variables exist, FMI2C_STRING if String parameters
 *                        fixed at build time exist): the variable types
 *   FMI2C_PAR, FMI2C_IN, FMI2C_OUT, FMI2C_CONST: the variable kinds; rpar/ipar/in/out arrays in Comp
 *   FMI2C_FINITE_START_TIME  1: fmi2SetupExperiment refuses a non-finite startTime
 *   FMI2C_STATE_MAGIC, FMI2C_STATE_WHAT: the 8-byte tag of a serialized state and what it is
 *   STATE_FORMAT, STATE_ND   the state format version and its number of doubles
 *   FMI2C_NRPAR, FMI2C_NIPAR, FMI2C_NIN, FMI2C_NOUT   the lengths of rpar, ipar, in and out (in the state)
 *   FMI2C_API            linkage of the fmi2 functions (default: none, exported)
 *
 * and it provides, declared or defined before the #include:
 *   void start_values(Comp *)        start values of every variable (instantiate, reset)
 *   int build(Comp *)                check the parameters at exitInitializationMode (1: valid)
 *   double real_value(const Comp *, const FMI2C_VAR *), int int_value(...)   getter values
 *   void save(const Comp *, State *) and fmi2Status restore(Comp *, bytes, size, apply, what),
 *                                    with the helpers state_pack(), state_check(), state_put_head(),
 *                                    state_get_head(), state_put_io() and state_get_io() below. */
#ifndef FMI2_COMMON_H
#define FMI2_COMMON_H

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef FMI2C_API
#define FMI2C_API
#endif

enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED };
static const char *MODE_NAME[] = {"instantiated", "initialization", "step", "terminated"};

/* ------------------------------------------------------------------ FMU state container
 * Serialized layout (native byte order): FMI2C_STATE_MAGIC (8 bytes) | u32 format version |
 * u32 number of doubles | u64 hash of the GUID | STATE_ND doubles | u64 FNV-1a checksum of
 * everything before it. */
#define STATE_BYTES (8 + 4 + 4 + 8 + 8 * STATE_ND + 8)

typedef struct { unsigned char bytes[STATE_BYTES]; } State;

static void start_values(Comp *c);
static int build(Comp *c);
static double real_value(const Comp *c, const FMI2C_VAR *v);
static int int_value(const Comp *c, const FMI2C_VAR *v);
static void save(const Comp *c, State *s);
static fmi2Status restore(Comp *c, const unsigned char *bytes, size_t size, int apply, const char *what);

/* ------------------------------------------------------------------ logging */
static void logf_(Comp *c, fmi2Status st, const char *fmt, ...)
{
    static const char *CAT[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                "logStatusFatal", "logAll"};
    char msg[1024];
    va_list ap;
    if (!c || !c->logging || !c->cb.logger)
        return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->name, st, CAT[st <= fmi2Pending ? st : 0], "%s", msg);
}

#define ERR(c, ...) (logf_((c), fmi2Error, __VA_ARGS__), fmi2Error)

/* ------------------------------------------------------------------ FMU state helpers */
static unsigned long long fnv1a(const unsigned char *p, size_t n)
{
    unsigned long long h = 1469598103934665603ULL;
    size_t i;
    for (i = 0; i < n; ++i) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

static void put(unsigned char **p, const void *x, size_t n)
{
    memcpy(*p, x, n);
    *p += n;
}

/* Write the STATE_ND doubles d into s, with the header and the checksum. */
static void state_pack(State *s, const double *d)
{
    unsigned char *p = s->bytes;
    unsigned int fmt = STATE_FORMAT, nd = STATE_ND;
    unsigned long long g = fnv1a((const unsigned char *)FMI2C_GUID, strlen(FMI2C_GUID)), sum;
    put(&p, FMI2C_STATE_MAGIC, 8);
    put(&p, &fmt, 4);
    put(&p, &nd, 4);
    put(&p, &g, 8);
    put(&p, d, sizeof(double) * STATE_ND);
    sum = fnv1a(s->bytes, (size_t)(p - s->bytes));
    put(&p, &sum, 8);
}

/* The start values of the table: the parameters into rpar and ipar (Integer and Boolean parameters and
 * constants), the inputs into in, and with `outputs` the outputs into out. */
static void table_start_values(Comp *c, int outputs)
{
    size_t i;
    for (i = 0; i < FMI2C_NVARS; ++i) {
        const FMI2C_VAR *v = &FMI2C_VARS[i];
        int integer = v->type == FMI2C_INT;
#ifdef FMI2C_BOOL
        integer = integer || v->type == FMI2C_BOOL;
#endif
        if (v->kind == FMI2C_PAR && v->type == FMI2C_REAL)
            c->rpar[v->index] = v->start;
        else if ((v->kind == FMI2C_PAR || v->kind == FMI2C_CONST) && integer)
            c->ipar[v->index] = (int)v->start;
        else if (v->kind == FMI2C_OUT && outputs)
            c->out[v->index] = v->start;
        else if (v->kind == FMI2C_IN)
            c->in[v->index] = v->start;
    }
}

/* The state's doubles every FMU starts with: mode, t_start, valid; the index after them. */
static int state_put_head(const Comp *c, double *d)
{
    d[0] = c->mode;
    d[1] = c->t_start;
    d[2] = c->valid;
    return 3;
}

/* The same read back into c: the index after them, or 0 with the reason in why for a mode no FMU has. */
static int state_get_head(Comp *c, const double *d, const char **why)
{
    c->mode = (int)d[0];
    c->t_start = d[1];
    c->valid = (int)d[2];
    if (c->mode < M_INSTANTIATED || c->mode > M_TERMINATED) {
        *why = "invalid mode in state";
        return 0;
    }
    return 3;
}

/* The parameters, inputs and outputs of c into d from index m (state_put_io), or back (state_get_io): the
 * index after them. */
static int state_put_io(const Comp *c, double *d, int m)
{
    int i;
    for (i = 0; i < FMI2C_NRPAR; ++i) d[m++] = c->rpar[i];
    for (i = 0; i < FMI2C_NIPAR; ++i) d[m++] = c->ipar[i];
    for (i = 0; i < FMI2C_NIN; ++i) d[m++] = c->in[i];
    for (i = 0; i < FMI2C_NOUT; ++i) d[m++] = c->out[i];
    return m;
}

static int state_get_io(Comp *c, const double *d, int m)
{
    int i;
    for (i = 0; i < FMI2C_NRPAR; ++i) c->rpar[i] = d[m++];
    for (i = 0; i < FMI2C_NIPAR; ++i) c->ipar[i] = (int)d[m++];
    for (i = 0; i < FMI2C_NIN; ++i) c->in[i] = d[m++];
    for (i = 0; i < FMI2C_NOUT; ++i) c->out[i] = d[m++];
    return m;
}

/* 1 if b (n bytes) is a state of this FMU (tag, format, GUID, checksum); else 0 with the reason in why.
 * Its doubles start at b + 24. */
static int state_check(const unsigned char *b, size_t n, const char **why)
{
    unsigned int fmt, nd;
    unsigned long long g, sum;
    if (n != STATE_BYTES || memcmp(b, FMI2C_STATE_MAGIC, 8) != 0) {
        *why = FMI2C_STATE_WHAT;
        return 0;
    }
    memcpy(&fmt, b + 8, 4);
    memcpy(&nd, b + 12, 4);
    memcpy(&g, b + 16, 8);
    memcpy(&sum, b + STATE_BYTES - 8, 8);
    if (fmt != STATE_FORMAT || nd != STATE_ND) {
        *why = "state of another format version";
        return 0;
    }
    if (g != fnv1a((const unsigned char *)FMI2C_GUID, strlen(FMI2C_GUID))) {
        *why = "state of another FMU (GUID differs)";
        return 0;
    }
    if (sum != fnv1a(b, STATE_BYTES - 8)) {
        *why = "checksum mismatch (corrupt state)";
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------ life cycle */
/* A new instance at its start values, or NULL (with the reason logged if there is a logger). */
static Comp *instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                         const fmi2CallbackFunctions *functions, fmi2Boolean loggingOn)
{
    Comp *c;
    if (!functions || !functions->logger)
        return NULL;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, FMI2C_GUID) != 0) {
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "?", fmi2Error,
                          "logStatusError", "%s: %s", FMI2C_MODEL_NAME,
                          fmuType != fmi2CoSimulation ? "only co-simulation is supported"
                                                      : "GUID does not match this binary's modelDescription");
        return NULL;
    }
    c = (Comp *)calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->cb = *functions;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : "");
    c->logging = loggingOn ? 1 : 0;
    c->mode = M_INSTANTIATED;
    start_values(c);
    return c;
}

FMI2C_API fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                         fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Comp *c = (Comp *)comp;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!c)
        return fmi2Error;
    if (c->mode != M_INSTANTIATED)
        return ERR(c, "fmi2SetupExperiment called in mode %s", MODE_NAME[c->mode]);
    if (FMI2C_FINITE_START_TIME && !isfinite(startTime))
        return ERR(c, "%s: fmi2SetupExperiment: startTime = %g is not finite", FMI2C_MODEL_NAME, startTime);
    c->t_start = startTime;
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    Comp *c = (Comp *)comp;
    if (!c)
        return fmi2Error;
    if (c->mode != M_INSTANTIATED)
        return ERR(c, "fmi2EnterInitializationMode called in mode %s", MODE_NAME[c->mode]);
    c->mode = M_INIT;
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    Comp *c = (Comp *)comp;
    if (!c)
        return fmi2Error;
    if (c->mode != M_INIT)
        return ERR(c, "fmi2ExitInitializationMode called in mode %s", MODE_NAME[c->mode]);
    c->mode = M_STEP;
    c->valid = build(c);
    return c->valid ? fmi2OK : fmi2Error;
}

FMI2C_API fmi2Status fmi2Terminate(fmi2Component comp)
{
    Comp *c = (Comp *)comp;
    if (!c)
        return fmi2Error;
    c->mode = M_TERMINATED;
    return fmi2OK;
}

/* start_values() also clears the FMU's once-only warning flag */
FMI2C_API fmi2Status fmi2Reset(fmi2Component comp)
{
    Comp *c = (Comp *)comp;
    if (!c)
        return fmi2Error;
    c->mode = M_INSTANTIATED;
    c->valid = 0;
    c->t_start = 0.0;
    start_values(c);
    return fmi2OK;
}

FMI2C_API const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2C_API const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2C_API fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                                         const fmi2String categories[])
{
    Comp *c = (Comp *)comp;
    (void)nCategories; (void)categories;
    if (!c)
        return fmi2Error;
    c->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ get / set */
static const FMI2C_VAR *lookup(Comp *c, fmi2ValueReference vr, int type, const char *what)
{
    if (vr >= FMI2C_NVARS) {
        logf_(c, fmi2Error, "%s: fmi2%s: unknown value reference %u", FMI2C_MODEL_NAME, what, (unsigned)vr);
        return NULL;
    }
    if (FMI2C_VARS[vr].type != type) {
        logf_(c, fmi2Error, "%s: fmi2%s: value reference %u (%s) has another type", FMI2C_MODEL_NAME, what,
              (unsigned)vr, FMI2C_VARS[vr].name);
        return NULL;
    }
    return &FMI2C_VARS[vr];
}

/* The fmi2Get/Set function of a type the FMU has no variable of: fmi2OK for none, else fmi2Error. */
#define FMI2C_NO_VALUES(comp, vr, nvr, what) \
    ((nvr) == 0 ? fmi2OK : (lookup((Comp *)(comp), (vr)[0], -1, what), fmi2Error))

/* fmi2Get<Type> and fmi2Set<Type> of an FMU without variables of that type */
#define FMI2C_NO_GET_SET(Type, T) \
    FMI2C_API fmi2Status fmi2Get##Type(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, T value[]) \
    { \
        (void)value; \
        return FMI2C_NO_VALUES(comp, vr, nvr, "Get" #Type); \
    } \
    FMI2C_API fmi2Status fmi2Set##Type(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, \
                                       const T value[]) \
    { \
        (void)value; \
        return FMI2C_NO_VALUES(comp, vr, nvr, "Set" #Type); \
    }

/* The body of an fmi2Get<Type>: value[i] = EXPR (of the variable v) for each value reference. */
#define FMI2C_GET(comp, vr, nvr, value, type, what, expr) do { \
        Comp *c = (Comp *)(comp); \
        size_t i; \
        if (!c || ((nvr) && (!(vr) || !(value)))) \
            return fmi2Error; \
        for (i = 0; i < (nvr); ++i) { \
            const FMI2C_VAR *v = lookup(c, (vr)[i], (type), (what)); \
            if (!v) \
                return fmi2Error; \
            (value)[i] = (expr); \
        } \
        return fmi2OK; \
    } while (0)

/* May variable v be set now?  Logs and returns 0 if not. */
static int settable(Comp *c, const FMI2C_VAR *v, double x)
{
    if (v->kind == FMI2C_IN)
        return 1;
    if (v->kind == FMI2C_PAR) {
        if (c->mode == M_INSTANTIATED || c->mode == M_INIT)
            return 1;
        logf_(c, fmi2Error, "parameter %s is fixed: the new value %.17g set after initialisation is ignored",
              v->name, x);
        return 0;
    }
    logf_(c, fmi2Error, "variable %s has causality %s and cannot be set (value %.17g ignored)", v->name,
          v->kind == FMI2C_OUT ? "output" : "local", x);
    return 0;
}

/* The body of an fmi2Set<Type>: STORE (an assignment using v and value[i]) for each settable variable. */
#define FMI2C_SET(comp, vr, nvr, value, type, what, store) do { \
        Comp *c = (Comp *)(comp); \
        size_t i; \
        if (!c || ((nvr) && (!(vr) || !(value)))) \
            return fmi2Error; \
        for (i = 0; i < (nvr); ++i) { \
            const FMI2C_VAR *v = lookup(c, (vr)[i], (type), (what)); \
            if (!v || !settable(c, v, (value)[i])) \
                return fmi2Error; \
            store; \
        } \
        return fmi2OK; \
    } while (0)

FMI2C_API fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FMI2C_GET(comp, vr, nvr, value, FMI2C_REAL, "GetReal", real_value(c, v));
}

FMI2C_API fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                    fmi2Integer value[])
{
    FMI2C_GET(comp, vr, nvr, value, FMI2C_INT, "GetInteger", int_value(c, v));
}

FMI2C_API fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Real value[])
{
    FMI2C_SET(comp, vr, nvr, value, FMI2C_REAL, "SetReal",
              if (v->kind == FMI2C_PAR) c->rpar[v->index] = value[i]; else c->in[v->index] = value[i]);
}

FMI2C_API fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                    const fmi2Integer value[])
{
    FMI2C_SET(comp, vr, nvr, value, FMI2C_INT, "SetInteger", c->ipar[v->index] = value[i]);
}

#ifdef FMI2C_BOOL /* Booleans are stored as 0/1 in ipar */
FMI2C_API fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                    fmi2Boolean value[])
{
    FMI2C_GET(comp, vr, nvr, value, FMI2C_BOOL, "GetBoolean", c->ipar[v->index] ? fmi2True : fmi2False);
}

FMI2C_API fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                    const fmi2Boolean value[])
{
    FMI2C_SET(comp, vr, nvr, value, FMI2C_BOOL, "SetBoolean", c->ipar[v->index] = value[i] ? 1 : 0);
}
#else
FMI2C_NO_GET_SET(Boolean, fmi2Boolean)
#endif

#ifdef FMI2C_STRING /* String parameters fixed at build time: the FMU defines string_value() and string_accepts() */
static fmi2String string_value(const Comp *c, const FMI2C_VAR *v);
static int string_accepts(Comp *c, const FMI2C_VAR *v, fmi2String s);   /* 0: refused (logged) */

FMI2C_API fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                   fmi2String value[])
{
    FMI2C_GET(comp, vr, nvr, value, FMI2C_STRING, "GetString", string_value(c, v));
}

FMI2C_API fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2String value[])
{
    Comp *c = (Comp *)comp;
    size_t i;
    if (!c || (nvr && (!vr || !value)))
        return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        const FMI2C_VAR *v = lookup(c, vr[i], FMI2C_STRING, "SetString");
        if (!v)
            return fmi2Error;
        if (!value[i]) {
            logf_(c, fmi2Error, "parameter %s: NULL string", v->name);
            return fmi2Error;
        }
        if (v->kind != FMI2C_PAR || !(c->mode == M_INSTANTIATED || c->mode == M_INIT)) {
            logf_(c, fmi2Error, "parameter %s is fixed: the new value '%s' set after initialisation is ignored",
                  v->name, value[i]);
            return fmi2Error;
        }
        if (!string_accepts(c, v, value[i]))
            return fmi2Error;
    }
    return fmi2OK;
}
#else
FMI2C_NO_GET_SET(String, fmi2String)
#endif
#undef FMI2C_NO_GET_SET

/* ------------------------------------------------------------------ not provided */
FMI2C_API fmi2Status fmi2CancelStep(fmi2Component comp)
{
    return ERR((Comp *)comp, "fmi2CancelStep: steps are synchronous");
}

/* fmi2Get<Type>Status(comp, kind, value): not provided; why (a string literal) ends the message */
#define FMI2C_NO_STATUS(Type, T, why) \
    FMI2C_API fmi2Status fmi2Get##Type##Status(fmi2Component comp, const fmi2StatusKind s, T *value) \
    { \
        (void)s; (void)value; \
        return ERR((Comp *)comp, "fmi2Get" #Type "Status is not provided" why); \
    }
FMI2C_NO_STATUS(, fmi2Status, " (steps are synchronous)")
FMI2C_NO_STATUS(Real, fmi2Real, "")
FMI2C_NO_STATUS(Integer, fmi2Integer, "")
FMI2C_NO_STATUS(Boolean, fmi2Boolean, "")
FMI2C_NO_STATUS(String, fmi2String, "")
#undef FMI2C_NO_STATUS
FMI2C_API fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                                 const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return ERR((Comp *)comp, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}
FMI2C_API fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                                  const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return ERR((Comp *)comp, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}
FMI2C_API fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vU[], size_t nU,
                                                  const fmi2ValueReference vK[], size_t nK, const fmi2Real dvK[],
                                                  fmi2Real dvU[])
{
    (void)vU; (void)nU; (void)vK; (void)nK; (void)dvK; (void)dvU;
    return ERR((Comp *)comp, "fmi2GetDirectionalDerivative: providesDirectionalDerivative is false");
}

/* ------------------------------------------------------------------ FMU state */
FMI2C_API fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state)
{
    Comp *c = (Comp *)comp;
    State *s;
    if (!c || !state)
        return fmi2Error;
    s = *state ? (State *)*state : (State *)calloc(1, sizeof(State));
    if (!s)
        return ERR(c, "fmi2GetFMUstate: out of memory");
    save(c, s);
    *state = s;
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{
    Comp *c = (Comp *)comp;
    if (!c || !state)
        return c ? ERR(c, "fmi2SetFMUstate: no state given") : fmi2Error;
    return restore(c, ((State *)state)->bytes, STATE_BYTES, 1, "cannot restore the FMU state");
}

FMI2C_API fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state)
{
    (void)comp;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size)
{
    (void)comp; (void)state;
    if (!size)
        return fmi2Error;
    *size = STATE_BYTES;
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    Comp *c = (Comp *)comp;
    if (!c || !state || !bytes)
        return fmi2Error;
    if (size < STATE_BYTES)
        return ERR(c, "fmi2SerializeFMUstate: buffer of %u bytes, need %u", (unsigned)size, (unsigned)STATE_BYTES);
    memcpy(bytes, ((State *)state)->bytes, STATE_BYTES);
    return fmi2OK;
}

FMI2C_API fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size,
                                             fmi2FMUstate *state)
{
    Comp *c = (Comp *)comp;
    State *s;
    fmi2Status st;
    if (!c || !bytes || !state)
        return fmi2Error;
    st = restore(c, (const unsigned char *)bytes, size, 0, "cannot deserialize the FMU state");
    if (st != fmi2OK)
        return st;
    s = *state ? (State *)*state : (State *)calloc(1, sizeof(State));
    if (!s)
        return ERR(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(s->bytes, bytes, STATE_BYTES);
    *state = s;
    return fmi2OK;
}

#endif
