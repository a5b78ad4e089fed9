/* A single-link flexible-joint rig written in C against the FMI 2.0 headers (test plant).

   Not generated from fjedr's models: its own names and conventions.  The arm angle is
   measured from the upright position and counted the other way round from fjedr's
   (arm_angle = pi - theta), so a port map needs sign = -1, offset = pi.
   Physics: eqs. (1)-(4) of the paper for one link in gravity (theta = 0 hanging down),
   integrated over each communication step with the voltage held, by classical RK4 in
   `substeps` equal substeps.  State get/set and serialisation are supported. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define N_PAR 12
enum { P_M, P_LC, P_I, P_G, P_K, P_J, P_B, P_R, P_KM, P_KB, P_LA, P_RA };
enum { VR_U = 12, VR_ANGLE, VR_RATE, VR_ROTOR, VR_CURRENT, VR_END };
#define VR_SUBSTEPS 0
#define MAGIC 0x46524947u /* "FRIG" */

static const double DEFAULTS[N_PAR] = {0.353, 0.15, 2.65e-3, 9.81, 2.0, 2.0e-3, 5.0e-3, 1.0, 0.234, 0.26, 2.5e-3, 2.5};

typedef struct {
    unsigned magic;
    double p[N_PAR];
    int substeps;
    double x[5]; /* theta, dtheta, theta_m, dtheta_m, i_a */
    double u;
    double time;
} State;

typedef struct {
    State s;
    fmi2CallbackFunctions cb;
    fmi2String name;
    int failed;
} Rig;

static void say(Rig *c, fmi2Status st, const char *msg) {
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, st, "logError", msg);
}

static void rhs(const State *s, const double *x, double *dx) {
    const double *p = s->p;
    double tau = p[P_K] * (p[P_R] * x[2] - x[0]);
    dx[0] = x[1];
    dx[1] = (tau - p[P_M] * p[P_G] * p[P_LC] * sin(x[0])) / (p[P_I] + p[P_M] * p[P_LC] * p[P_LC]);
    dx[2] = x[3];
    dx[3] = (p[P_KM] * x[4] - p[P_B] * x[3] - p[P_R] * tau) / p[P_J];
    dx[4] = (s->u - p[P_RA] * x[4] - p[P_KB] * x[3]) / p[P_LA];
}

static double output(const State *s, fmi2ValueReference vr) {
    switch (vr) {
    case VR_U: return s->u;
    case VR_ANGLE: return M_PI - s->x[0];
    case VR_RATE: return -s->x[1];
    case VR_ROTOR: return s->p[P_R] * s->x[2]; /* referred to the link side of the gear */
    case VR_CURRENT: return s->x[4];
    default: return s->p[vr];
    }
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation || !guid || strcmp(guid, "{6d1c7c2e-3f8a-4b8e-9a57-0c11f0a1e2b3}") != 0) return NULL;
    Rig *c = calloc(1, sizeof(Rig));
    if (!c) return NULL;
    c->cb = *cb;
    c->name = name;
    c->s.magic = MAGIC;
    memcpy(c->s.p, DEFAULTS, sizeof DEFAULTS);
    c->s.substeps = 200;
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real start, fmi2Boolean stop,
                               fmi2Real stopTime) { ((Rig *)c)->s.time = start; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Rig *r = c;
    for (int i = 0; i < N_PAR; i++) {
        if (!(isfinite(r->s.p[i]) && (r->s.p[i] > 0 || i == P_G))) {
            char msg[128];
            snprintf(msg, sizeof msg, "parameter with value reference %d = %g: must be finite and > 0", i, r->s.p[i]);
            say(r, fmi2Error, msg);
            return fmi2Error;
        }
    }
    if (r->s.substeps < 1) { say(r, fmi2Error, "substeps must be >= 1"); return fmi2Error; }
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Rig *r = c;
    memset(&r->s, 0, sizeof r->s);
    r->s.magic = MAGIC;
    memcpy(r->s.p, DEFAULTS, sizeof DEFAULTS);
    r->s.substeps = 200;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= VR_END) return fmi2Error;
        v[i] = output(&((Rig *)c)->s, vr[i]);
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Rig *r = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_U) r->s.u = v[i];
        else if (vr[i] < N_PAR) r->s.p[vr[i]] = v[i];
        else { say(r, fmi2Error, "fmi2SetReal: not a parameter or input"); return fmi2Error; }
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS) return fmi2Error;
        v[i] = ((Rig *)c)->s.substeps;
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_SUBSTEPS) return fmi2Error;
        ((Rig *)c)->s.substeps = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { return n ? fmi2Error : fmi2OK; }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) {
    if (!*st) *st = malloc(sizeof(State));
    if (!*st) return fmi2Error;
    memcpy(*st, &((Rig *)c)->s, sizeof(State));
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) {
    if (!st || ((State *)st)->magic != MAGIC) { say(c, fmi2Error, "fmi2SetFMUstate: not a state of this FMU"); return fmi2Error; }
    memcpy(&((Rig *)c)->s, st, sizeof(State));
    return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) { free(*st); *st = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *size) { *size = sizeof(State); return fmi2OK; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t size) {
    if (size != sizeof(State)) return fmi2Error;
    memcpy(b, st, sizeof(State));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *st) {
    State tmp;
    if (size != sizeof(State)) { say(c, fmi2Error, "fmi2DeSerializeFMUstate: wrong size"); return fmi2Error; }
    memcpy(&tmp, b, sizeof tmp);
    if (tmp.magic != MAGIC) { say(c, fmi2Error, "fmi2DeSerializeFMUstate: not a state of this FMU"); return fmi2Error; }
    if (!*st) *st = malloc(sizeof(State));
    if (!*st) return fmi2Error;
    memcpy(*st, &tmp, sizeof tmp);
    return fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
                                        size_t nz, const fmi2Real dv[], fmi2Real dz[]) { return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
                                       const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
                                        fmi2Real v[]) { return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real dt, fmi2Boolean noSetPrior) {
    State *s = &((Rig *)c)->s;
    if (!isfinite(s->u)) { say(c, fmi2Error, "fmi2DoStep: input drive_voltage is not finite"); return fmi2Error; }
    double h = dt / s->substeps, k1[5], k2[5], k3[5], k4[5], y[5];
    double *x = s->x;
    for (int n = 0; n < s->substeps; n++) {
        rhs(s, x, k1);
        for (int i = 0; i < 5; i++) y[i] = x[i] + 0.5 * h * k1[i];
        rhs(s, y, k2);
        for (int i = 0; i < 5; i++) y[i] = x[i] + 0.5 * h * k2[i];
        rhs(s, y, k3);
        for (int i = 0; i < 5; i++) y[i] = x[i] + h * k3[i];
        rhs(s, y, k4);
        for (int i = 0; i < 5; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    s->time = t + dt;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) { *v = ((Rig *)c)->s.time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Discard; }
