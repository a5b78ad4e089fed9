/* A minimal FMI 3.0 co-simulation host in C99 for the tests: a controller FMU and a plant FMU in a
 * Gauss-Seidel loop at step h, compiled against fmpy's fmi3Functions.h (tests/test_native_fmi3.py).
 *
 *   fjedr_host3 CTRL.so CTRL_TOKEN PLANT.so PLANT_TOKEN N STEPS H VR... [c:VR=V ...] > out.csv
 *
 * The value references come from the test (it reads the modelDescriptions), in this order:
 * controller theta, theta_m, u; plant theta, theta_m, u, theta_true (each an array of N values).
 * Controller parameters, set before initialisation: c:VR:J:SIZE=V element J (0-based) of the Float64
 * variable VR of SIZE values, i:VR=V an Int32, b:VR=V a Boolean (0/1).  Every status is
 * checked: anything but fmi3OK prints the call and exits 3.  Output: one CSV row per step,
 * "time, theta_true[1..N], u[1..N]" at %.17g. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

typedef struct {
    void *lib;
    fmi3Instance inst;
    fmi3InstantiateCoSimulationTYPE *Instantiate;
    fmi3EnterInitializationModeTYPE *EnterInit;
    fmi3ExitInitializationModeTYPE *ExitInit;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt32TYPE *SetInt32;
    fmi3SetBooleanTYPE *SetBoolean;
    fmi3DoStepTYPE *DoStep;
    fmi3TerminateTYPE *Terminate;
    fmi3FreeInstanceTYPE *FreeInstance;
} Fmu;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d] %s: %s\n", (int)status, category ? category : "", message);
}

static void check(fmi3Status s, const char *what)
{
    if (s != fmi3OK) {
        fprintf(stderr, "fjedr_host3: %s returned %d\n", what, (int)s);
        exit(3);
    }
}

static void *sym(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "fjedr_host3: missing %s\n", name);
        exit(2);
    }
    return f;
}

static void load(Fmu *f, const char *path, const char *token, const char *name)
{
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "fjedr_host3: %s\n", dlerror());
        exit(2);
    }
    f->Instantiate = (fmi3InstantiateCoSimulationTYPE *)sym(f->lib, "fmi3InstantiateCoSimulation");
    f->EnterInit = (fmi3EnterInitializationModeTYPE *)sym(f->lib, "fmi3EnterInitializationMode");
    f->ExitInit = (fmi3ExitInitializationModeTYPE *)sym(f->lib, "fmi3ExitInitializationMode");
    f->GetFloat64 = (fmi3GetFloat64TYPE *)sym(f->lib, "fmi3GetFloat64");
    f->SetFloat64 = (fmi3SetFloat64TYPE *)sym(f->lib, "fmi3SetFloat64");
    f->SetInt32 = (fmi3SetInt32TYPE *)sym(f->lib, "fmi3SetInt32");
    f->SetBoolean = (fmi3SetBooleanTYPE *)sym(f->lib, "fmi3SetBoolean");
    f->DoStep = (fmi3DoStepTYPE *)sym(f->lib, "fmi3DoStep");
    f->Terminate = (fmi3TerminateTYPE *)sym(f->lib, "fmi3Terminate");
    f->FreeInstance = (fmi3FreeInstanceTYPE *)sym(f->lib, "fmi3FreeInstance");
    f->inst = f->Instantiate(name, token, NULL, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, NULL, logger,
                             NULL);
    if (!f->inst) {
        fprintf(stderr, "fjedr_host3: fmi3InstantiateCoSimulation(%s) returned NULL\n", name);
        exit(3);
    }
    check(f->EnterInit(f->inst, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode");
}

int main(int argc, char **argv)
{
    Fmu c, p;
    int n, steps, i, k, a;
    double h, buf[64];
    fmi3ValueReference vr[7];
    if (argc < 15) {
        fprintf(stderr, "usage: fjedr_host3 CTRL.so CTRL_TOKEN PLANT.so PLANT_TOKEN N STEPS H VR*7 [c:VR:J=V ...]\n");
        return 2;
    }
    n = atoi(argv[5]);
    steps = atoi(argv[6]);
    h = atof(argv[7]);
    for (i = 0; i < 7; ++i)
        vr[i] = (fmi3ValueReference)strtoul(argv[8 + i], NULL, 10);
    if (n < 1 || n > 16) {
        fprintf(stderr, "fjedr_host3: N must be 1..16\n");
        return 2;
    }
    load(&c, argv[1], argv[2], "controller");
    load(&p, argv[3], argv[4], "plant");
    for (a = 15; a < argc; ++a) {   /* controller parameters */
        char kind = argv[a][0];
        unsigned long ref = strtoul(argv[a] + 2, NULL, 10);
        fmi3ValueReference r = (fmi3ValueReference)ref;
        const char *eq = strchr(argv[a], '=');
        if (!eq || argv[a][1] != ':') {
            fprintf(stderr, "fjedr_host3: bad parameter %s\n", argv[a]);
            return 2;
        }
        if (kind == 'c') {   /* c:VR:J:SIZE=V */
            const char *p1 = strchr(argv[a] + 2, ':'), *p2 = p1 ? strchr(p1 + 1, ':') : NULL;
            int j = p1 ? atoi(p1 + 1) : 0, size = p2 ? atoi(p2 + 1) : 1;
            check(c.GetFloat64(c.inst, &r, 1, buf, (size_t)size), "fmi3GetFloat64(parameter)");
            buf[j] = atof(eq + 1);
            check(c.SetFloat64(c.inst, &r, 1, buf, (size_t)size), "fmi3SetFloat64(parameter)");
        } else if (kind == 'i') {
            fmi3Int32 v = (fmi3Int32)atoi(eq + 1);
            check(c.SetInt32(c.inst, &r, 1, &v, 1), "fmi3SetInt32(parameter)");
        } else if (kind == 'b') {
            fmi3Boolean v = atoi(eq + 1) != 0;
            check(c.SetBoolean(c.inst, &r, 1, &v, 1), "fmi3SetBoolean(parameter)");
        }
    }
    check(c.ExitInit(c.inst), "fmi3ExitInitializationMode(controller)");
    check(p.ExitInit(p.inst), "fmi3ExitInitializationMode(plant)");
    for (k = 0; k < steps; ++k) {
        double t = k * h, th[16], thm[16], u[16], tt[16], last;
        fmi3Boolean ev, term, early;
        check(p.GetFloat64(p.inst, &vr[3], 1, th, (size_t)n), "fmi3GetFloat64(plant theta)");
        check(p.GetFloat64(p.inst, &vr[4], 1, thm, (size_t)n), "fmi3GetFloat64(plant theta_m)");
        check(p.GetFloat64(p.inst, &vr[6], 1, tt, (size_t)n), "fmi3GetFloat64(plant theta_true)");
        check(c.SetFloat64(c.inst, &vr[0], 1, th, (size_t)n), "fmi3SetFloat64(controller theta)");
        check(c.SetFloat64(c.inst, &vr[1], 1, thm, (size_t)n), "fmi3SetFloat64(controller theta_m)");
        check(c.DoStep(c.inst, t, h, fmi3True, &ev, &term, &early, &last), "fmi3DoStep(controller)");
        check(c.GetFloat64(c.inst, &vr[2], 1, u, (size_t)n), "fmi3GetFloat64(controller u)");
        check(p.SetFloat64(p.inst, &vr[5], 1, u, (size_t)n), "fmi3SetFloat64(plant u)");
        check(p.DoStep(p.inst, t, h, fmi3True, &ev, &term, &early, &last), "fmi3DoStep(plant)");
        printf("%.17g", t);
        for (i = 0; i < n; ++i) printf(",%.17g", tt[i]);
        for (i = 0; i < n; ++i) printf(",%.17g", u[i]);
        printf("\n");
    }
    check(c.Terminate(c.inst), "fmi3Terminate(controller)");
    check(p.Terminate(p.inst), "fmi3Terminate(plant)");
    c.FreeInstance(c.inst);
    p.FreeInstance(p.inst);
    dlclose(c.lib);
    dlclose(p.lib);
    fprintf(stderr, "fjedr_host3: %d steps, all calls returned fmi3OK\n", steps);
    return 0;
}
