/* native_host.c - a minimal FMI 2.0 co-simulation host in C for the native controller FMU.
 *
 * Build:  cc -std=c99 -O2 -I<fmi2 headers> native_host.c -ldl -o native_host
 *         (the headers are in the FMU's sources/ folder)
 * Run:    native_host <extracted FMU dir> <inputs.csv> <outputs.csv> [name=value ...]
 *
 * inputs.csv: header "time,<input>,<input>,..." (e.g. time,theta[1],theta_m[1]) and one row per
 * sample t_k.  For each row the host sets the inputs, calls fmi2DoStep(t_k, t_k+1 - t_k) and
 * writes the time and every output after the step (u[1], e[1], ... in modelDescription order).
 * name=value arguments set parameters before initialisation (Real or Integer).  No Python and
 * no runtime other than libc, libm and libdl is involved. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAXV 512
static struct { char name[64]; unsigned vr; char type; char causality; } var[MAXV];
static int nvar;

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    long n;
    char *buf;
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = malloc((size_t)n + 1);
    if (fread(buf, 1, (size_t)n, f) != (size_t)n) {
        fclose(f);
        return NULL;
    }
    buf[n] = 0;
    fclose(f);
    return buf;
}

/* The value of attribute key="..." inside [from, to), copied to out. */
static int attr(const char *from, const char *to, const char *key, char *out, size_t len)
{
    char pat[64];
    const char *p, *q;
    snprintf(pat, sizeof pat, " %s=\"", key);
    p = strstr(from, pat);
    if (!p || p >= to)
        return 0;
    p += strlen(pat);
    q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= len)
        return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = 0;
    return 1;
}

static int find(const char *name)
{
    int i;
    for (i = 0; i < nvar; ++i)
        if (strcmp(var[i].name, name) == 0)
            return i;
    return -1;
}

static void logger(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status st, fmi2String cat, fmi2String fmt, ...)
{
    va_list ap;
    (void)env; (void)cat;
    fprintf(stderr, "[%s status %d] ", inst, (int)st);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 1; }
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) { fprintf(stderr, "%s: status %d\n", #call, (int)s_); return 1; } } while (0)

int main(int argc, char **argv)
{
    char path[4096], id[128], guid[128], line[8192], tmp[64];
    char *md, *p;
    void *lib;
    FILE *in, *out;
    int cols[MAXV], ncol = 0, i;
    double row[MAXV], t, t_next, dt = 0.01; /* the last row is stepped with the previous interval */
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;

    if (argc < 4) {
        fprintf(stderr, "usage: %s FMU_DIR INPUTS.csv OUTPUTS.csv [name=value ...]\n", argv[0]);
        return 2;
    }
    snprintf(path, sizeof path, "%s/modelDescription.xml", argv[1]);
    if (!(md = slurp(path)) || !attr(md, md + strlen(md), "guid", guid, sizeof guid) ||
        !attr(md, md + strlen(md), "modelIdentifier", id, sizeof id)) {
        fprintf(stderr, "cannot read %s\n", path);
        return 1;
    }
    for (p = strstr(md, "<ScalarVariable"); p && nvar < MAXV; p = strstr(p + 1, "<ScalarVariable")) {
        const char *end = strstr(p, "</ScalarVariable>");
        attr(p, end, "name", var[nvar].name, sizeof var[nvar].name);
        attr(p, end, "valueReference", tmp, sizeof tmp);
        var[nvar].vr = (unsigned)strtoul(tmp, NULL, 10);
        attr(p, end, "causality", tmp, sizeof tmp);
        var[nvar].causality = tmp[0]; /* p(arameter), i(nput), o(utput), l(ocal) */
        var[nvar].type = strstr(p, "<Integer") && strstr(p, "<Integer") < end ? 'I' : 'R';
        ++nvar;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], id);
    if (!(lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 1;
    }
    {
        LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2SetInteger) LOAD(fmi2GetReal)
        LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
        snprintf(path, sizeof path, "file://%s/resources", argv[1]);
        c = fmi2Instantiate("native_host", fmi2CoSimulation, guid, path, &cb, fmi2False, fmi2True);
        if (!c)
            return 1;
        for (i = 4; i < argc; ++i) { /* parameters name=value */
            char *eq = strchr(argv[i], '=');
            int v;
            if (!eq)
                return 2;
            *eq = 0;
            if ((v = find(argv[i])) < 0) {
                fprintf(stderr, "unknown variable %s\n", argv[i]);
                return 2;
            }
            if (var[v].type == 'I') {
                fmi2Integer x = atoi(eq + 1);
                CHECK(fmi2SetInteger(c, &var[v].vr, 1, &x));
            } else {
                fmi2Real x = atof(eq + 1);
                CHECK(fmi2SetReal(c, &var[v].vr, 1, &x));
            }
        }
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(c));
        CHECK(fmi2ExitInitializationMode(c));

        in = fopen(argv[2], "r");
        out = fopen(argv[3], "w");
        if (!in || !out || !fgets(line, sizeof line, in))
            return 1;
        for (p = strtok(line, ",\r\n"); p; p = strtok(NULL, ",\r\n")) /* header: time, inputs... */
            if (strcmp(p, "time") != 0) {
                if ((cols[ncol] = find(p)) < 0 || var[cols[ncol]].causality != 'i') {
                    fprintf(stderr, "%s is not an input\n", p);
                    return 2;
                }
                ++ncol;
            }
        fprintf(out, "time");
        for (i = 0; i < nvar; ++i)
            if (var[i].causality == 'o')
                fprintf(out, ",\"%s\"", var[i].name);
        fprintf(out, "\n");
        if (!fgets(line, sizeof line, in))
            return 1;
        t = strtod(strtok(line, ","), NULL);
        for (i = 0; i < ncol; ++i)
            row[i] = strtod(strtok(NULL, ",\r\n"), NULL);
        for (;;) {
            int more = fgets(line, sizeof line, in) != NULL;
            if (more) {
                t_next = strtod(line, NULL);
                dt = t_next - t;
            }
            for (i = 0; i < ncol; ++i)
                CHECK(fmi2SetReal(c, &var[cols[i]].vr, 1, &row[i]));
            CHECK(fmi2DoStep(c, t, dt, fmi2True));
            fprintf(out, "%.17g", t);
            for (i = 0; i < nvar; ++i)
                if (var[i].causality == 'o') {
                    fmi2Real y;
                    CHECK(fmi2GetReal(c, &var[i].vr, 1, &y));
                    fprintf(out, ",%.17g", y);
                }
            fprintf(out, "\n");
            if (!more)
                break;
            strtok(line, ",");
            for (i = 0; i < ncol; ++i)
                row[i] = strtod(strtok(NULL, ",\r\n"), NULL);
            t = t_next;
        }
        fclose(in);
        fclose(out);
        CHECK(fmi2Terminate(c));
        fmi2FreeInstance(c);
    }
    dlclose(lib);
    free(md);
    return 0;
}
