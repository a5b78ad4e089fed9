/* Native front of a fjedr FMU binary on Linux (C99, compiled by fjedr.fmu_build).
 *
 * binaries/linux64/<id>.so is this loader; the pythonfmu 0.7.0 binary sits next to it
 * as FJEDR_INNER.  The loader
 *
 *  - makes the FMU load in any host: the pythonfmu binary does not declare libpython,
 *    and numpy's extension modules need libpython's symbols in the global namespace.
 *    Unless the process already has them (a Python host), libpython is dlopen'ed with
 *    RTLD_GLOBAL first (FJEDR_LIBPYTHON from the environment, else the soname, else the
 *    path of the interpreter that built the FMU);
 *  - initialises Python itself and never finalises it (see start_python below), and
 *    defuses the exit-time double release of pythonfmu's interpreter handle that aborted
 *    C hosts at exit (see defuse_exit below);
 *  - returns honest status codes: the pythonfmu binary is always instantiated with
 *    logging on, and every call returns the worse of the inner status and the worst
 *    status logged during the call (so a call that logs an error returns fmi2Error);
 *    messages reach the host's logger only while the host has logging on;
 *  - refuses, in fmi2DeSerializeFMUstate, bytes that are not a state of this FMU
 *    (header, model identifier, length, CRC-32; layout in fjedr/fmu_state.py);
 *  - checks the GUID given to fmi2Instantiate.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef FJEDR_MODEL
#error "FJEDR_MODEL (the modelIdentifier) must be defined"
#endif
#ifndef FJEDR_INNER
#error "FJEDR_INNER (file name of the pythonfmu binary) must be defined"
#endif
#ifndef FJEDR_LIBPYTHON_SONAME
#define FJEDR_LIBPYTHON_SONAME ""
#endif
#ifndef FJEDR_LIBPYTHON_PATH
#define FJEDR_LIBPYTHON_PATH ""
#endif
#ifndef FJEDR_PYSTATE_OFFSET
#error "FJEDR_PYSTATE_OFFSET (address of pythonfmu's pyState in the pythonfmu binary) must be defined"
#endif
#ifndef FJEDR_GUID
#define FJEDR_GUID ""
#endif
#define FJEDR_STATE_MAGIC "FJEDR-FMU-STATE "
#define FJEDR_STATE_VERSION 2

/* ------------------------------------------------------------------ the inner library */
#define INNER_FUNCTIONS(X) \
    X(fmi2SetDebugLoggingTYPE, fmi2SetDebugLogging) X(fmi2InstantiateTYPE, fmi2Instantiate) \
    X(fmi2FreeInstanceTYPE, fmi2FreeInstance) X(fmi2SetupExperimentTYPE, fmi2SetupExperiment) \
    X(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode) X(fmi2TerminateTYPE, fmi2Terminate) \
    X(fmi2ResetTYPE, fmi2Reset) X(fmi2GetRealTYPE, fmi2GetReal) X(fmi2GetIntegerTYPE, fmi2GetInteger) \
    X(fmi2GetBooleanTYPE, fmi2GetBoolean) X(fmi2GetStringTYPE, fmi2GetString) X(fmi2SetRealTYPE, fmi2SetReal) \
    X(fmi2SetIntegerTYPE, fmi2SetInteger) X(fmi2SetBooleanTYPE, fmi2SetBoolean) \
    X(fmi2SetStringTYPE, fmi2SetString) X(fmi2GetFMUstateTYPE, fmi2GetFMUstate) \
    X(fmi2SetFMUstateTYPE, fmi2SetFMUstate) X(fmi2FreeFMUstateTYPE, fmi2FreeFMUstate) \
    X(fmi2SerializedFMUstateSizeTYPE, fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstateTYPE, fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstateTYPE, fmi2DeSerializeFMUstate) \
    X(fmi2DoStepTYPE, fmi2DoStep) X(fmi2GetRealStatusTYPE, fmi2GetRealStatus)

#define DECLARE(type, name) type *name;
static struct { INNER_FUNCTIONS(DECLARE) } inner;
#undef DECLARE

static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static char load_error[1024] = "not loaded"; /* empty once the inner library and Python are ready */

/* Python's C API, resolved at run time (this file is not linked against libpython) */
typedef int (*Py_IsInitialized_t)(void);
typedef void (*Py_InitializeEx_t)(int);
typedef void *(*PyEval_SaveThread_t)(void);

static void *python_symbol(const char *name) { return dlsym(RTLD_DEFAULT, name); }

static int open_libpython(void) {
    if (python_symbol("Py_IsInitialized")) return 1; /* a Python host, or libpython already global */
    /* the interpreter that built the FMU before any libpython of the same soname on the search path */
    const char *cands[3] = {getenv("FJEDR_LIBPYTHON"), FJEDR_LIBPYTHON_PATH, FJEDR_LIBPYTHON_SONAME};
    const char *tried = "";
    for (int i = 0; i < 3; i++) {
        if (!cands[i] || !cands[i][0]) continue;
        if (dlopen(cands[i], RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE)) return 1;
        tried = dlerror();
    }
    snprintf(load_error, sizeof load_error,
             "%s: cannot load libpython (set FJEDR_LIBPYTHON to the libpython3.x.so of a Python with numpy "
             "and scipy): %s", FJEDR_MODEL, tried);
    return 0;
}

/* pythonfmu 0.7.0 initialises Python on a thread of its own when it finds none and calls
 * Py_Finalize from a destructor of its library at process exit.  That finalisation runs
 * after or interleaved with the exit handlers of the extension modules' own shared
 * libraries (scipy's bundled libgfortran closes its units in a destructor), and a host
 * process then aborts in free() at exit.  Initialising Python here, on the loading thread,
 * makes pythonfmu find an interpreter and leave it alone; the interpreter is never
 * finalised (as in a host that embeds Python and exits without Py_Finalize), so nothing
 * is freed twice at exit. */
static int start_python(void) {
    Py_IsInitialized_t is_init = (Py_IsInitialized_t)python_symbol("Py_IsInitialized");
    Py_InitializeEx_t init = (Py_InitializeEx_t)python_symbol("Py_InitializeEx");
    PyEval_SaveThread_t save = (PyEval_SaveThread_t)python_symbol("PyEval_SaveThread");
    if (!is_init || !init || !save) {
        snprintf(load_error, sizeof load_error, "%s: libpython lacks Py_InitializeEx", FJEDR_MODEL);
        return 0;
    }
    if (!is_init()) {
        init(0);      /* 0: leave the host's signal handlers alone */
        (void)save(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure */
    }
    return 1;
}

/* Root cause of the abort at exit (found with valgrind): pythonfmu 0.7.0 keeps the interpreter
 * handle in a static std::shared_ptr (anonymous-namespace `pyState`) and releases it twice at
 * exit: once by the C++ static destructor (registered with __cxa_atexit, frees the shared
 * control block) and again by its ELF destructor `finalizePythonInterpreter`, which assigns
 * nullptr to the already destroyed shared_ptr and so decrements the counters inside the freed
 * 128-byte block.  Those writes land on the free-list pointers of glibc's unsorted bin, and
 * the next free() at exit (libgfortran's close_units, bundled with scipy) aborts with
 * "free(): corrupted unsorted chunks".  This handler is registered after the pythonfmu binary
 * is loaded, so it runs before both releases: it clears the shared_ptr (pointer and control
 * block) so both find it empty.  The handle is leaked at exit, the interpreter is not
 * finalised (it belongs to the loader, see start_python). */
static unsigned char *py_state;

static void defuse_exit(void) {
    if (py_state) memset(py_state, 0, 2 * sizeof(void *));
}

static void load_inner(void) {
    Dl_info info;
    char path[960];
    struct link_map *lm = NULL;
    if (!open_libpython() || !start_python()) return;
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "%s: cannot locate the FMU binary", FJEDR_MODEL);
        return;
    }
    const char *slash = strrchr(info.dli_fname, '/');
    int dir = slash ? (int)(slash - info.dli_fname) : 1;
    snprintf(path, sizeof path, "%.*s/%s", dir, slash ? info.dli_fname : ".", FJEDR_INNER);
    /* never unloaded: its destructors would finalise Python under a running host */
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!h) {
        snprintf(load_error, sizeof load_error, "%s: cannot load %s: %s", FJEDR_MODEL, path, dlerror());
        return;
    }
    if (dlinfo(h, RTLD_DI_LINKMAP, &lm) != 0 || !lm) {
        snprintf(load_error, sizeof load_error, "%s: dlinfo failed on %s", FJEDR_MODEL, FJEDR_INNER);
        return;
    }
    py_state = (unsigned char *)lm->l_addr + FJEDR_PYSTATE_OFFSET;
    /* keep this loader mapped too, so that the handler below runs at exit, not at a dlclose */
    if (!dladdr((void *)&defuse_exit, &info) || !dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) ||
        atexit(defuse_exit) != 0) {
        snprintf(load_error, sizeof load_error, "%s: cannot register the exit handler", FJEDR_MODEL);
        return;
    }
#define RESOLVE(type, name)                                                                        \
    if (!(inner.name = (type *)dlsym(h, #name))) {                                                 \
        snprintf(load_error, sizeof load_error, "%s: %s lacks %s", FJEDR_MODEL, FJEDR_INNER, #name); \
        return;                                                                                    \
    }
    INNER_FUNCTIONS(RESOLVE)
#undef RESOLVE
    load_error[0] = '\0';
}

static const char *ensure_loaded(void) {
    pthread_once(&load_once, load_inner);
    return load_error[0] ? load_error : NULL;
}

/* ------------------------------------------------------------------ instances */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions relay;
    char *name;
    int logging;       /* the host's loggingOn */
    fmi2Status worst;  /* worst status logged during the current call */
} Instance;

static fmi2Status worse(fmi2Status a, fmi2Status b) {
    /* fmi2OK < fmi2Warning < fmi2Discard < fmi2Error < fmi2Fatal; fmi2Pending is not used here */
    return (a == fmi2Pending ? fmi2OK : a) > (b == fmi2Pending ? fmi2OK : b) ? a : b;
}

/* ------------------------------------------------------------------ live instances */
#include "fmi_live.h"   /* live_add(), live_remove(): fmi2FreeInstance is null-safe and idempotent */

static void say(Instance *in, fmi2Status status, const char *fmt, ...) {
    char msg[1536];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (in) in->worst = worse(in->worst, status);
    static const char *category[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                     "logStatusFatal", "logAll"};
    if (in && in->logging && in->host.logger)
        in->host.logger(in->host.componentEnvironment, in->name, status, category[(unsigned)status < 6 ? status : 0],
                        "%s", msg);
}

static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    Instance *in = (Instance *)env;
    if (!in) return;
    in->worst = worse(in->worst, status);
    /* pythonfmu passes the message as a printf format without arguments ('%' escaped) */
    if (in->logging && in->host.logger)
        in->host.logger(in->host.componentEnvironment, name, status, category, "%s", message);
}

static void log_without_instance(const fmi2CallbackFunctions *cb, fmi2String name, const char *msg) {
    if (cb && cb->logger) cb->logger(cb->componentEnvironment, name ? name : "", fmi2Fatal, "logStatusFatal", "%s", msg);
}

#define BEGIN(c)                                              \
    Instance *in = (Instance *)(c);                           \
    if (!in || !in->inner) return fmi2Error;                  \
    in->worst = fmi2OK
/* the inner call first, then the worst status it logged (argument order is unspecified in C) */
#define FORWARD(c, call)            \
    BEGIN(c);                       \
    fmi2Status inner_status = call; \
    return worse(inner_status, in->worst)

/* ------------------------------------------------------------------ FMI 2.0 functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean loggingOn) {
    char msg[1280];
    const char *err = ensure_loaded();
    if (err) {
        log_without_instance(cb, name, err);
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        snprintf(msg, sizeof msg, "%s: only co-simulation (fmi2CoSimulation) is supported", FJEDR_MODEL);
        log_without_instance(cb, name, msg);
        return NULL;
    }
    if (FJEDR_GUID[0] && (!guid || strcmp(guid, FJEDR_GUID) != 0)) {
        snprintf(msg, sizeof msg, "%s: GUID %s does not match this FMU's binary (%s): the modelDescription.xml "
                 "belongs to another build", FJEDR_MODEL, guid ? guid : "(null)", FJEDR_GUID);
        log_without_instance(cb, name, msg);
        return NULL;
    }
    if (!resources) {
        log_without_instance(cb, name, FJEDR_MODEL ": fmuResourceLocation is NULL");
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    if (cb) in->host = *cb;
    in->relay = in->host;
    in->relay.logger = relay_logger;
    in->relay.componentEnvironment = in;
    in->name = strdup(name ? name : "");
    in->logging = loggingOn != fmi2False;
    in->inner = inner.fmi2Instantiate(name ? name : "", type, guid, resources, &in->relay, visible, fmi2True);
    if (!in->inner || in->worst >= fmi2Error) {
        if (in->inner) inner.fmi2FreeInstance(in->inner);
        if (!in->logging) log_without_instance(cb, name, FJEDR_MODEL ": fmi2Instantiate failed (instantiate with "
                                                         "loggingOn for the reason)");
        free(in->name);
        free(in);
        return NULL;
    }
    if (!live_add(in)) {
        log_without_instance(cb, name, FJEDR_MODEL ": fmi2Instantiate: more than 1024 live instances");
        inner.fmi2FreeInstance(in->inner);
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!live_remove(in)) return;  /* NULL, already freed, or not ours */
    if (in->inner) inner.fmi2FreeInstance(in->inner);
    free(in->name);
    free(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    BEGIN(c);
    (void)n;
    (void)categories; /* the inner FMU logs everything; the loader filters by loggingOn only */
    in->logging = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef,
                               fmi2Real stop) {
    FORWARD(c, inner.fmi2SetupExperiment(in->inner, tolDef, tol, start, stopDef, stop));
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(c, inner.fmi2EnterInitializationMode(in->inner)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(c, inner.fmi2ExitInitializationMode(in->inner)); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(c, inner.fmi2Terminate(in->inner)); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD(c, inner.fmi2Reset(in->inner)); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    FORWARD(c, inner.fmi2GetReal(in->inner, vr, n, v));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    FORWARD(c, inner.fmi2GetInteger(in->inner, vr, n, v));
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    FORWARD(c, inner.fmi2GetBoolean(in->inner, vr, n, v));
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    FORWARD(c, inner.fmi2GetString(in->inner, vr, n, v));
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    FORWARD(c, inner.fmi2SetReal(in->inner, vr, n, v));
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    FORWARD(c, inner.fmi2SetInteger(in->inner, vr, n, v));
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    FORWARD(c, inner.fmi2SetBoolean(in->inner, vr, n, v));
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    FORWARD(c, inner.fmi2SetString(in->inner, vr, n, v));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { FORWARD(c, inner.fmi2GetFMUstate(in->inner, s)); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    BEGIN(c);
    if (!s) {
        say(in, fmi2Error, "%s: fmi2SetFMUstate: the FMU state is NULL", FJEDR_MODEL);
        return fmi2Error;
    }
    fmi2Status inner_status = inner.fmi2SetFMUstate(in->inner, s);
    return worse(inner_status, in->worst);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    BEGIN(c);
    if (!s || !*s) return fmi2OK; /* freeing nothing is allowed */
    fmi2Status inner_status = inner.fmi2FreeFMUstate(in->inner, s);
    return worse(inner_status, in->worst);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    FORWARD(c, inner.fmi2SerializedFMUstateSize(in->inner, s, size));
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    FORWARD(c, inner.fmi2SerializeFMUstate(in->inner, s, bytes, size));
}

/* CRC-32 (IEEE 802.3, as zlib.crc32) */
static uint32_t crc32_of(const unsigned char *p, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

/* NULL if bytes[0..size) is a serialized state of this FMU, else the reason */
static const char *state_problem(const fmi2Byte bytes[], size_t size, char *why, size_t nwhy) {
    const size_t nm = strlen(FJEDR_STATE_MAGIC);
    const char *nl = bytes ? memchr(bytes, '\n', size < 512 ? size : 512) : NULL;
    char head[512], model[256];
    int version = 0, used = 0;
    unsigned long crc = 0, len = 0;
    if (!bytes || size < nm || memcmp(bytes, FJEDR_STATE_MAGIC, nm) != 0 || !nl) {
        snprintf(why, nwhy, "not a fjedr FMU state (no 'FJEDR-FMU-STATE' header)");
        return why;
    }
    size_t nh = (size_t)(nl - bytes);
    memcpy(head, bytes, nh);
    head[nh] = '\0';
    if (sscanf(head + nm, "%d %255s %lx %lu%n", &version, model, &crc, &len, &used) != 4 || head[nm + used] != '\0') {
        snprintf(why, nwhy, "damaged fjedr FMU state header");
        return why;
    }
    if (version != FJEDR_STATE_VERSION) {
        snprintf(why, nwhy, "fjedr FMU state of layout version %d, this FMU reads version %d", version,
                 FJEDR_STATE_VERSION);
        return why;
    }
    if (strcmp(model, FJEDR_MODEL) != 0) {
        snprintf(why, nwhy, "the state belongs to FMU %s, not %s", model, FJEDR_MODEL);
        return why;
    }
    if (len != size - nh - 1) {
        snprintf(why, nwhy, "truncated or padded state: %lu payload bytes announced, %lu given", len,
                 (unsigned long)(size - nh - 1));
        return why;
    }
    if (crc32_of((const unsigned char *)nl + 1, len) != (uint32_t)crc) {
        snprintf(why, nwhy, "damaged state: CRC-32 mismatch");
        return why;
    }
    return NULL;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    char why[512];
    BEGIN(c);
    if (!s) {
        say(in, fmi2Error, "%s: fmi2DeSerializeFMUstate: the state pointer is NULL", FJEDR_MODEL);
        return fmi2Error;
    }
    if (state_problem(bytes, size, why, sizeof why)) {
        say(in, fmi2Error, "%s: fmi2DeSerializeFMUstate refused %lu bytes: %s", FJEDR_MODEL, (unsigned long)size, why);
        return fmi2Error;
    }
    fmi2Status inner_status = inner.fmi2DeSerializeFMUstate(in->inner, bytes, size, s);
    return worse(inner_status, in->worst);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]) {
    BEGIN(c);
    (void)u, (void)nu, (void)z, (void)nz, (void)du, (void)dz;
    say(in, fmi2Error, "%s: fmi2GetDirectionalDerivative is not supported", FJEDR_MODEL);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    BEGIN(c);
    (void)vr, (void)n, (void)order, (void)v;
    say(in, fmi2Error, "%s: fmi2SetRealInputDerivatives is not supported (canInterpolateInputs = false)", FJEDR_MODEL);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    BEGIN(c);
    (void)vr, (void)n, (void)order, (void)v;
    say(in, fmi2Error, "%s: fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder = 0)",
        FJEDR_MODEL);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    FORWARD(c, inner.fmi2DoStep(in->inner, t, h, noSetPrior));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(c);
    say(in, fmi2Error, "%s: fmi2CancelStep is not supported (fmi2DoStep never returns fmi2Pending)", FJEDR_MODEL);
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *what) {
    BEGIN(c);
    say(in, fmi2Discard, "%s: %s: this status is not provided (fmi2DoStep never returns fmi2Pending)", FJEDR_MODEL,
        what);
    return fmi2Discard;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) {
        FORWARD(c, inner.fmi2GetRealStatus(in->inner, k, v));
    }
    return no_status(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetStringStatus");
}
