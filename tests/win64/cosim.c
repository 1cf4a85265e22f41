/* A minimal FMI 2.0 co-simulation master for the Windows binary under Wine (tests/test_fmu_win64.py):
   loads DLL, instantiates it on the resource folder URI, and for STEPS steps of DT seconds sets the
   real input VR_IN to amplitude * sin(2 pi f t) and prints the real output VR_OUT after each step. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <windows.h>

typedef void (*Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Logger logger;
    void *(*allocate)(size_t, size_t);
    void (*release)(void *);
    void (*step_finished)(void *, int);
    void *environment;
} Callbacks;

static void log_message(void *env, const char *name, int status, const char *category, const char *format, ...) {
    va_list args;
    (void)env;
    va_start(args, format);
    fprintf(stderr, "[%s %d %s] ", name, status, category);
    vfprintf(stderr, format, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define NEED(type, name) type name = (type)(void *)GetProcAddress(lib, #name); \
    if (!name) { fprintf(stderr, "missing export %s\n", #name); return 3; }

typedef void *(*Instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef int (*Setup)(void *, int, double, double, int, double);
typedef int (*Call)(void *);
typedef int (*Reals)(void *, const unsigned *, size_t, double *);
typedef int (*DoStep)(void *, double, double, int);
typedef void (*Free)(void *);

int main(int argc, char **argv) {
    if (argc != 10) {
        fprintf(stderr, "usage: cosim DLL GUID RESOURCE_URI VR_IN VR_OUT STEPS DT AMPLITUDE FREQUENCY\n");
        return 2;
    }
    HMODULE lib = LoadLibraryA(argv[1]);
    if (!lib) { fprintf(stderr, "LoadLibrary(%s) failed: %lu\n", argv[1], GetLastError()); return 3; }
    NEED(Instantiate, fmi2Instantiate) NEED(Setup, fmi2SetupExperiment) NEED(Call, fmi2EnterInitializationMode)
    NEED(Call, fmi2ExitInitializationMode) NEED(Reals, fmi2SetReal) NEED(Reals, fmi2GetReal)
    NEED(DoStep, fmi2DoStep) NEED(Call, fmi2Terminate) NEED(Free, fmi2FreeInstance)
    unsigned input = (unsigned)atoi(argv[4]), output = (unsigned)atoi(argv[5]);
    int steps = atoi(argv[6]);
    double dt = atof(argv[7]), amplitude = atof(argv[8]), frequency = atof(argv[9]);
    Callbacks callbacks = {log_message, calloc, free, NULL, NULL};
    void *fmu = fmi2Instantiate("wine", 1, argv[2], argv[3], &callbacks, 0, 0);
    if (!fmu) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    if (fmi2SetupExperiment(fmu, 0, 0.0, 0.0, 0, 0.0) || fmi2EnterInitializationMode(fmu)
        || fmi2ExitInitializationMode(fmu)) { fprintf(stderr, "initialization failed\n"); return 5; }
    for (int k = 0; k < steps; k++) {
        double t = k * dt, u = amplitude * sin(2.0 * 3.14159265358979323846 * frequency * t), y = 0.0;
        if (fmi2SetReal(fmu, &input, 1, &u) || fmi2DoStep(fmu, t, dt, 1) || fmi2GetReal(fmu, &output, 1, &y)) {
            fprintf(stderr, "step %d failed\n", k);
            return 6;
        }
        printf("%.17g\n", y);
    }
    fmi2Terminate(fmu);
    fmi2FreeInstance(fmu);
    return 0;
}
