/* A small FMI 2.0 co-simulation host in C99, used by the tests (tests/chost/chost.py compiles it).
 *
 *   fjedr_host [options] CONTROLLER_DIR [PLANT_DIR]
 *
 * CONTROLLER_DIR, PLANT_DIR: extracted FMUs.  The host reads each modelDescription.xml
 * (guid, modelIdentifier, variable names and value references), dlopens
 * binaries/linux64/<modelIdentifier>.so and runs the Gauss-Seidel loop of docs/fmu.md:
 *
 *   for k = 0..N-1, t_k = k*h:  y_k = plant outputs; controller.set(y_k); controller.doStep(t_k, h);
 *                               u_k = controller outputs; plant.set(u_k); plant.doStep(t_k, h)
 *
 * connecting every controller input to the plant output of the same name and every plant
 * input to the controller output of the same name.  Every status is checked: on anything
 * but fmi2OK the host prints "fjedr_host: <call> returned <status>" (and the last message
 * the FMU logged) and exits 3 after freeing the instances.  Options:
 *
 *   -n N           macro steps (default 100)      -h H       step size, s (default 0.01)
 *   -o FILE        CSV: time, plant outputs, controller outputs u[i] (row k at t_k, %.17g)
 *   -p c:NAME=V    set a controller parameter before initialisation (p: for the plant)
 *   -r R           run the whole loop R times in this process (instantiate ... free each time)
 *   -d             also dlclose and dlopen the binaries between runs
 *   -q             logging off (loggingOn = fmi2False)
 *   -x SCENARIO    a failure scenario, from a controller+plant run or a single FMU:
 *                  nan-input:K   controller input theta[1] = NaN before its doStep at step K
 *                  random-state, truncated-state, foreign-state, roundtrip-state  (after step 1)
 *                  negative-step, huge-step, unknown-vr, set-output, set-fixed-after-init
 *   -1             load the controller only (for the scenarios on one FMU)
 *
 * Exit codes: 0 all calls returned fmi2OK; 2 bad usage or an FMU that cannot be loaded;
 * 3 a call returned a status other than fmi2OK (the scenarios expect that).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAXVARS 4096
#define MAXPAR 64

static const char *status_name(fmi2Status s) {
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (unsigned)s < 6 ? names[s] : "unknown status";
}

static char last_message[2048];

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char buf[2048];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s] %s %s: %s\n", status_name(status), name, category ? category : "", buf);
    if (status != fmi2OK) snprintf(last_message, sizeof last_message, "%s", buf);
}

/* ------------------------------------------------------------------ model description */
typedef struct {
    char name[128];
    char causality[16];
    char type[8];
    fmi2ValueReference vr;
} Var;

typedef struct {
    char dir[2048], id[256], guid[128];
    Var vars[MAXVARS];
    int nvars;
    void *lib;
    fmi2Component c;
#define F(name) fmi2##name##TYPE *name;
    F(Instantiate) F(FreeInstance) F(SetupExperiment) F(EnterInitializationMode) F(ExitInitializationMode)
    F(Terminate) F(GetReal) F(SetReal) F(SetInteger) F(SetBoolean) F(DoStep) F(GetFMUstate) F(SetFMUstate)
    F(FreeFMUstate) F(SerializedFMUstateSize) F(SerializeFMUstate) F(DeSerializeFMUstate)
#undef F
} Fmu;

static int attr(const char *el, const char *end, const char *key, char *out, size_t n) {
    char pat[64];
    snprintf(pat, sizeof pat, " %s=\"", key);
    const char *p = strstr(el, pat);
    if (!p || p > end) return 0;
    p += strlen(pat);
    const char *q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= n) return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 1;
}

static void die(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "fjedr_host: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(2);
}

static void read_md(Fmu *f) {
    char path[2200];
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    FILE *fh = fopen(path, "rb");
    if (!fh) die("cannot open %s", path);
    fseek(fh, 0, SEEK_END);
    long n = ftell(fh);
    fseek(fh, 0, SEEK_SET);
    char *xml = malloc((size_t)n + 1);
    if (!xml || fread(xml, 1, (size_t)n, fh) != (size_t)n) die("cannot read %s", path);
    xml[n] = '\0';
    fclose(fh);
    const char *root = strstr(xml, "<fmiModelDescription");
    const char *cs = strstr(xml, "<CoSimulation");
    if (!root || !cs || !attr(root, strchr(root, '>'), "guid", f->guid, sizeof f->guid) ||
        !attr(cs, strchr(cs, '>'), "modelIdentifier", f->id, sizeof f->id))
        die("%s: no guid or CoSimulation modelIdentifier", path);
    for (const char *p = strstr(xml, "<ScalarVariable"); p; p = strstr(p + 1, "<ScalarVariable")) {
        const char *end = strchr(p, '>');
        const char *close = strstr(p, "</ScalarVariable>");
        Var *v = &f->vars[f->nvars];
        char vr[32];
        if (f->nvars >= MAXVARS) die("%s: too many variables", path);
        if (!attr(p, end, "name", v->name, sizeof v->name) || !attr(p, end, "valueReference", vr, sizeof vr))
            die("%s: a ScalarVariable without name or valueReference", path);
        if (!attr(p, end, "causality", v->causality, sizeof v->causality)) strcpy(v->causality, "local");
        v->vr = (fmi2ValueReference)strtoul(vr, NULL, 10);
        const char *types[] = {"Real", "Integer", "Boolean", "String"};
        strcpy(v->type, "?");
        for (int i = 0; i < 4; i++) {
            char tag[16];
            snprintf(tag, sizeof tag, "<%s", types[i]);
            const char *t = strstr(end, tag);
            if (t && (!close || t < close)) strcpy(v->type, types[i]);
        }
        f->nvars++;
    }
    free(xml);
}

static const Var *find(const Fmu *f, const char *name, const char *causality) {
    for (int i = 0; i < f->nvars; i++)
        if (!strcmp(f->vars[i].name, name) && (!causality || !strcmp(f->vars[i].causality, causality)))
            return &f->vars[i];
    return NULL;
}

static void open_lib(Fmu *f) {
    char path[2600];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) die("cannot load %s: %s", path, dlerror());
#define F(name) \
    if (!(f->name = (fmi2##name##TYPE *)dlsym(f->lib, "fmi2" #name))) die("%s lacks fmi2" #name, path);
    F(Instantiate) F(FreeInstance) F(SetupExperiment) F(EnterInitializationMode) F(ExitInitializationMode)
    F(Terminate) F(GetReal) F(SetReal) F(SetInteger) F(SetBoolean) F(DoStep) F(GetFMUstate) F(SetFMUstate)
    F(FreeFMUstate) F(SerializedFMUstateSize) F(SerializeFMUstate) F(DeSerializeFMUstate)
#undef F
}

/* ------------------------------------------------------------------ checked calls */
static Fmu *all[2];
static int nall;

static void cleanup(void) {
    for (int i = 0; i < nall; i++)
        if (all[i]->c) {
            all[i]->FreeInstance(all[i]->c);
            all[i]->c = NULL;
        }
}

static void check(fmi2Status s, const Fmu *f, const char *call) {
    if (s == fmi2OK) return;
    fprintf(stderr, "fjedr_host: %s %s returned %s%s%s\n", f->id, call, status_name(s),
            last_message[0] ? ": " : "", last_message);
    cleanup();
    exit(3);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void instantiate(Fmu *f, int logging) {
    char uri[2200];
    snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
    f->c = f->Instantiate(f->id, fmi2CoSimulation, f->guid, uri, &callbacks, fmi2False, logging ? fmi2True : fmi2False);
    if (!f->c) {
        fprintf(stderr, "fjedr_host: %s fmi2Instantiate returned NULL%s%s\n", f->id, last_message[0] ? ": " : "",
                last_message);
        cleanup();
        exit(3);
    }
}

typedef struct {
    char which;
    char name[128];
    char value[64];
} Param;

static void set_param(Fmu *f, const Param *p) {
    const Var *v = find(f, p->name, NULL);
    if (!v) die("%s has no variable %s", f->id, p->name);
    if (!strcmp(v->type, "Real")) {
        fmi2Real x = strtod(p->value, NULL);
        check(f->SetReal(f->c, &v->vr, 1, &x), f, "fmi2SetReal");
    } else if (!strcmp(v->type, "Integer")) {
        fmi2Integer x = (fmi2Integer)strtol(p->value, NULL, 10);
        check(f->SetInteger(f->c, &v->vr, 1, &x), f, "fmi2SetInteger");
    } else if (!strcmp(v->type, "Boolean")) {
        fmi2Boolean x = strcmp(p->value, "0") && strcmp(p->value, "false");
        check(f->SetBoolean(f->c, &v->vr, 1, &x), f, "fmi2SetBoolean");
    } else {
        die("%s: parameter %s of type %s cannot be set by this host", f->id, p->name, v->type);
    }
}

static void initialize(Fmu *f, const Param *ps, int nps, char which) {
    for (int i = 0; i < nps; i++)
        if (ps[i].which == which) set_param(f, &ps[i]);
    check(f->SetupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0), f, "fmi2SetupExperiment");
    check(f->EnterInitializationMode(f->c), f, "fmi2EnterInitializationMode");
    check(f->ExitInitializationMode(f->c), f, "fmi2ExitInitializationMode");
}

/* connections: dst input <- src output of the same name */
typedef struct {
    fmi2ValueReference from[MAXVARS], to[MAXVARS];
    int n;
} Links;

static void link_by_name(const Fmu *src, const Fmu *dst, Links *l) {
    l->n = 0;
    for (int i = 0; i < dst->nvars; i++) {
        const Var *in = &dst->vars[i];
        if (strcmp(in->causality, "input")) continue;
        const Var *out = find(src, in->name, "output");
        if (out && !strcmp(out->type, "Real")) {
            l->from[l->n] = out->vr;
            l->to[l->n] = in->vr;
            l->n++;
        }
    }
}

static void transfer(Fmu *src, Fmu *dst, const Links *l) {
    fmi2Real buf[MAXVARS];
    if (!l->n) return;
    check(src->GetReal(src->c, l->from, (size_t)l->n, buf), src, "fmi2GetReal");
    check(dst->SetReal(dst->c, l->to, (size_t)l->n, buf), dst, "fmi2SetReal");
}

/* ------------------------------------------------------------------ scenarios on the controller */
static void state_scenario(Fmu *c, Fmu *p, const char *sc) {
    fmi2FMUstate st = NULL, back = NULL;
    size_t size = 0;
    Fmu *from = !strcmp(sc, "foreign-state") && p ? p : c;
    check(from->GetFMUstate(from->c, &st), from, "fmi2GetFMUstate");
    check(from->SerializedFMUstateSize(from->c, st, &size), from, "fmi2SerializedFMUstateSize");
    fmi2Byte *bytes = malloc(size ? size : 1);
    check(from->SerializeFMUstate(from->c, st, bytes, size), from, "fmi2SerializeFMUstate");
    check(from->FreeFMUstate(from->c, &st), from, "fmi2FreeFMUstate");
    if (!strcmp(sc, "random-state")) {
        size = 200;
        bytes = realloc(bytes, size);
        srand(12345);
        for (size_t i = 0; i < size; i++) bytes[i] = (fmi2Byte)(rand() & 0xff);
    } else if (!strcmp(sc, "truncated-state")) {
        size /= 2;
    }
    check(c->DeSerializeFMUstate(c->c, bytes, size, &back), c, "fmi2DeSerializeFMUstate");
    check(c->SetFMUstate(c->c, back), c, "fmi2SetFMUstate");
    check(c->FreeFMUstate(c->c, &back), c, "fmi2FreeFMUstate");
    free(bytes);
}

static void scenario(Fmu *c, Fmu *p, const char *sc, double h) {
    const Var *u1 = find(c, "u[1]", "output");
    const Var *kd = find(c, "K_D[1]", "parameter");
    fmi2Real x = 1.0;
    if (strstr(sc, "-state")) {
        state_scenario(c, p, sc);
    } else if (!strcmp(sc, "negative-step")) {
        check(c->DoStep(c->c, h, -h, fmi2True), c, "fmi2DoStep(negative step)");
    } else if (!strcmp(sc, "huge-step")) {
        check(c->DoStep(c->c, 0.0, 1e9, fmi2True), c, "fmi2DoStep(0, 1e9)");
    } else if (!strcmp(sc, "unknown-vr")) {
        fmi2ValueReference vr = 999999;
        check(c->GetReal(c->c, &vr, 1, &x), c, "fmi2GetReal(unknown value reference)");
    } else if (!strcmp(sc, "set-output")) {
        if (!u1) die("no output u[1]");
        check(c->SetReal(c->c, &u1->vr, 1, &x), c, "fmi2SetReal(output u[1])");
    } else if (!strcmp(sc, "set-fixed-after-init")) {
        if (!kd) die("no parameter K_D[1]");
        check(c->SetReal(c->c, &kd->vr, 1, &x), c, "fmi2SetReal(fixed parameter K_D[1])");
    } else if (strncmp(sc, "nan-input", 9)) {
        die("unknown scenario %s", sc);
    }
}

/* ------------------------------------------------------------------ main */
int main(int argc, char **argv) {
    static Fmu ctrl, plant;
    static Param ps[MAXPAR];
    int nps = 0, steps = 100, runs = 1, reload = 0, logging = 1, only_ctrl = 0, nan_step = -1;
    double h = 0.01;
    const char *out = NULL, *sc = NULL;
    int i = 1;
    for (; i < argc && argv[i][0] == '-' && argv[i][1]; i++) {
        char o = argv[i][1];
        const char *val = (strchr("nhoprx", o) && i + 1 < argc) ? argv[++i] : NULL;
        if (strchr("nhoprx", o) && !val) die("option -%c needs a value", o);
        if (o == 'n') steps = atoi(val);
        else if (o == 'h') h = strtod(val, NULL);
        else if (o == 'o') out = val;
        else if (o == 'r') runs = atoi(val);
        else if (o == 'x') sc = val;
        else if (o == 'd') reload = 1;
        else if (o == 'q') logging = 0;
        else if (o == '1') only_ctrl = 1;
        else if (o == 'p') {
            const char *eq = strchr(val, '=');
            if (nps >= MAXPAR || (val[0] != 'c' && val[0] != 'p') || val[1] != ':' || !eq || eq - val - 2 >= 128)
                die("bad parameter %s (want c:NAME=VALUE or p:NAME=VALUE)", val);
            ps[nps].which = val[0];
            snprintf(ps[nps].name, sizeof ps[nps].name, "%.*s", (int)(eq - val - 2), val + 2);
            snprintf(ps[nps].value, sizeof ps[nps].value, "%s", eq + 1);
            nps++;
        } else die("unknown option %s", argv[i]);
    }
    if (argc - i != (only_ctrl ? 1 : 2)) die("usage: fjedr_host [options] CONTROLLER_DIR [PLANT_DIR]");
    if (sc && !strncmp(sc, "nan-input:", 10)) nan_step = atoi(sc + 10);
    snprintf(ctrl.dir, sizeof ctrl.dir, "%s", argv[i]);
    read_md(&ctrl);
    all[nall++] = &ctrl;
    if (!only_ctrl) {
        snprintf(plant.dir, sizeof plant.dir, "%s", argv[i + 1]);
        read_md(&plant);
        all[nall++] = &plant;
    }
    Links y, u;
    if (!only_ctrl) {
        link_by_name(&plant, &ctrl, &y);
        link_by_name(&ctrl, &plant, &u);
        if (!y.n || !u.n) die("no connections between %s and %s", ctrl.id, plant.id);
    }
    const Var *theta1 = find(&ctrl, "theta[1]", "input");
    for (int run = 0; run < runs; run++) {
        if (run == 0 || reload) {
            for (int k = 0; k < nall; k++) open_lib(all[k]);
        }
        for (int k = 0; k < nall; k++) instantiate(all[k], logging);
        initialize(&ctrl, ps, nps, 'c');
        if (!only_ctrl) initialize(&plant, ps, nps, 'p');
        FILE *csv = NULL;
        if (out && run == runs - 1) {
            csv = fopen(out, "w");
            if (!csv) die("cannot write %s", out);
            fprintf(csv, "time");
            for (int k = 0; k < (only_ctrl ? 0 : y.n); k++)
                for (int v = 0; v < plant.nvars; v++)
                    if (plant.vars[v].vr == y.from[k] && !strcmp(plant.vars[v].causality, "output"))
                        fprintf(csv, ",\"%s\"", plant.vars[v].name);
            for (int k = 0; k < (only_ctrl ? 0 : u.n); k++)
                for (int v = 0; v < ctrl.nvars; v++)
                    if (ctrl.vars[v].vr == u.from[k] && !strcmp(ctrl.vars[v].causality, "output"))
                        fprintf(csv, ",\"%s\"", ctrl.vars[v].name);
            fprintf(csv, "\n");
        }
        for (int k = 0; k < steps; k++) {
            double t = k * h;
            if (sc && nan_step < 0 && k == 1) scenario(&ctrl, only_ctrl ? NULL : &plant, sc, h);
            if (!only_ctrl) transfer(&plant, &ctrl, &y);
            if (k == nan_step) {
                fmi2Real nan = NAN;
                if (!theta1) die("no input theta[1]");
                check(ctrl.SetReal(ctrl.c, &theta1->vr, 1, &nan), &ctrl, "fmi2SetReal(theta[1] = NaN)");
            }
            check(ctrl.DoStep(ctrl.c, t, h, fmi2True), &ctrl, "fmi2DoStep");
            if (!only_ctrl) {
                transfer(&ctrl, &plant, &u);
                if (csv) {
                    fmi2Real yb[MAXVARS], ub[MAXVARS];
                    check(plant.GetReal(plant.c, y.from, (size_t)y.n, yb), &plant, "fmi2GetReal");
                    check(ctrl.GetReal(ctrl.c, u.from, (size_t)u.n, ub), &ctrl, "fmi2GetReal");
                    fprintf(csv, "%.17g", t);
                    for (int j = 0; j < y.n; j++) fprintf(csv, ",%.17g", yb[j]);
                    for (int j = 0; j < u.n; j++) fprintf(csv, ",%.17g", ub[j]);
                    fprintf(csv, "\n");
                }
                check(plant.DoStep(plant.c, t, h, fmi2True), &plant, "fmi2DoStep");
            }
        }
        if (csv) fclose(csv);
        for (int k = 0; k < nall; k++) {
            check(all[k]->Terminate(all[k]->c), all[k], "fmi2Terminate");
            all[k]->FreeInstance(all[k]->c);
            all[k]->c = NULL;
        }
        if (reload && run < runs - 1)
            for (int k = 0; k < nall; k++) dlclose(all[k]->lib);
    }
    printf("fjedr_host: %d run(s) of %d steps: all calls returned fmi2OK\n", runs, steps);
    return 0;
}
