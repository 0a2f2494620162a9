/* Two FMUs in one process with no Python in it (an in-process master such as fmusim or OMSimulator), for
 * tests/test_c_host.py.
 *
 * usage: two_fmus_host STEPS DT  LIB1.so URI1 GUID1 VR1  LIB2.so URI2 GUID2 VR2
 *
 * dlopens both binaries (RTLD_LOCAL), instantiates both (loggingOn = true), initialises them with their
 * defaults, and only then steps each STEPS times from t_i = i * DT; prints the Real VR of each with %.17g.
 * The second FMU finds the interpreter the first one started (pythonfmu shares it) and its boot module
 * leaves sys.path as the first one set it.  Exit: 0 done, 2 load error, 3 NULL from fmi2Instantiate,
 * 4 an FMI call failed; leaves with _exit (pythonfmu 0.7.0's exit-time double free, docs/fmus.md). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>
#include "fmi2Functions.h"
#include "host_logger.h"


typedef struct {
    fmi2Component c;
    fmi2DoStepTYPE *step;
    fmi2GetRealTYPE *get;
    fmi2ValueReference vr;
} Unit;

#define SYM(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

static int start(Unit *u, const char *so, const char *uri, const char *guid, const char *vr, const char *label) {
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    SYM(fmi2InstantiateTYPE, fmi2Instantiate) SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    SYM(fmi2DoStepTYPE, fmi2DoStep) SYM(fmi2GetRealTYPE, fmi2GetReal)
    u->c = fmi2Instantiate(label, fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2True);
    if (!u->c) { fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", label); return 3; }
    if (fmi2SetupExperiment(u->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        fmi2EnterInitializationMode(u->c) > fmi2Warning || fmi2ExitInitializationMode(u->c) > fmi2Warning) return 4;
    u->step = fmi2DoStep;
    u->get = fmi2GetReal;
    u->vr = (fmi2ValueReference)strtoul(vr, NULL, 10);
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 11) { fprintf(stderr, "usage: %s STEPS DT LIB1 URI1 GUID1 VR1 LIB2 URI2 GUID2 VR2\n", argv[0]); return 2; }
    int steps = atoi(argv[1]), r;
    double dt = atof(argv[2]);
    Unit u[2];
    for (int k = 0; k < 2; k++)
        if ((r = start(&u[k], argv[3 + 4 * k], argv[4 + 4 * k], argv[5 + 4 * k], argv[6 + 4 * k], k ? "second" : "first")))
            return r;
    for (int k = 0; k < 2; k++) {
        for (int i = 0; i < steps; i++)
            if (u[k].step(u[k].c, i * dt, dt, fmi2True) > fmi2Warning) { fprintf(stderr, "fmi2DoStep failed\n"); return 4; }
        double v;
        if (u[k].get(u[k].c, &u[k].vr, 1, &v) > fmi2Warning) return 4;
        printf("%.17g\n", v);
    }
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}
