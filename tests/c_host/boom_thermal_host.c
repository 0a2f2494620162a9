/* A minimal FMI 2.0 co-simulation host in C (no Python in it), for tests/test_c_host.py.
 *
 * usage: boom_thermal_host LIB.so RESOURCES_URI GUID STEPS DT [set:VR=VALUE ...] [get:VR ...]
 *
 * dlopens the FMU's binaries/linux64/<model>.so, instantiates it with the resources URI, sets up the
 * experiment (t0 = 0), enters initialization, sets every set:VR=VALUE (Real: parameters, and inputs such
 * as rz[k,i], which then stay held), leaves initialization, calls fmi2DoStep STEPS times from
 * t_i = i * DT, and prints each get:VR (Real) on its own line with 17 significant digits (which
 * round-trips a double exactly).  Despite its name it runs any FMU whose variables it sets are Reals.
 * Nothing needs setting up for the boomsim FMUs: their binary loads libpython and finds the build venv by
 * itself (docs/fmus.md).  It instantiates with loggingOn = true: pythonfmu 0.7.0 logs nothing otherwise, not
 * even the reason for a NULL from fmi2Instantiate.
 * Exit status: 0 done, 2 bad arguments or missing symbol, 3 instantiation failed, 4 an FMI call failed. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"
#include "host_logger.h"


#define LOAD(T, f) T *f = (T *)dlsym(lib, #f); if (!f) { fprintf(stderr, "missing %s\n", #f); return 2; }
#define CHECK(call) if ((call) > fmi2Warning) { fprintf(stderr, "%s failed\n", #call); return 4; }

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: %s LIB.so RESOURCES_URI GUID STEPS DT [set:VR=V] [get:VR]\n", argv[0]); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate) LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal) LOAD(fmi2GetRealTYPE, fmi2GetReal) LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2TerminateTYPE, fmi2Terminate) LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    int steps = atoi(argv[4]);
    double dt = atof(argv[5]);
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    for (int a = 6; a < argc; a++) {
        unsigned vr; double value;
        if (strncmp(argv[a], "set:", 4) == 0) {
            if (sscanf(argv[a] + 4, "%u=%lf", &vr, &value) != 2) { fprintf(stderr, "bad %s\n", argv[a]); return 2; }
            fmi2ValueReference ref = vr;
            CHECK(fmi2SetReal(c, &ref, 1, &value))
        }
    }
    CHECK(fmi2ExitInitializationMode(c))
    for (int i = 0; i < steps; i++)
        CHECK(fmi2DoStep(c, i * dt, dt, fmi2True))
    for (int a = 6; a < argc; a++) {
        if (strncmp(argv[a], "get:", 4) == 0) {
            fmi2ValueReference ref = (fmi2ValueReference)strtoul(argv[a] + 4, NULL, 10);
            double value;
            CHECK(fmi2GetReal(c, &ref, 1, &value))
            printf("%.17g\n", value);
        }
    }
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    /* pythonfmu 0.7.0 frees its static interpreter state twice at process exit (C++ exit handlers, then
       the library destructor), which can abort the process after a successful run (docs/fmus.md).  All
       output is written by now: flush it and leave without running the exit handlers. */
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}
