/* A minimal FMI 2.0 co-simulation master in C: what a non-Python host does.
 *
 * Usage: fmi2_host UNZIPPED_FMU MODEL_IDENTIFIER GUID STEP_S N_STEPS SEED VR...
 * Loads binaries/linux64/MODEL_IDENTIFIER.so with dlopen, instantiates it, sets the
 * Integer parameter with value reference VR[0] to SEED, initialises, and does N_STEPS
 * steps of STEP_S seconds; after initialisation and after every step it prints the
 * time and the Reals VR[1..] as one line of %.17g numbers. Messages the FMU logs go
 * to stderr. Exit status: 0 on success, 1 on a failed call, 2 on bad usage.
 *
 * A plain host: nothing of Python here, no LD_PRELOAD, no PythonFMU call. The FMU's
 * binary loads the Python it was exported with (twin/fmu/c/python_loader.c) and
 * finalises it at exit. `kilotwin fmu-host FILE.fmu` builds and runs this file; the
 * FMI 2 types it needs are declared below (fmi2Functions.h is not needed).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef const char *fmi2String;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
#define fmi2True 1
#define fmi2False 0
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String,
                   ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
typedef fmi2Component fmi2InstantiateTYPE(fmi2String, fmi2Type, fmi2String, fmi2String,
                                          const fmi2CallbackFunctions *, fmi2Boolean,
                                          fmi2Boolean);
typedef fmi2Status fmi2SetupExperimentTYPE(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,
                                           fmi2Boolean, fmi2Real);
typedef fmi2Status fmi2SetIntegerTYPE(fmi2Component, const fmi2ValueReference *, size_t,
                                      const fmi2Integer *);
typedef fmi2Status fmi2EnterInitializationModeTYPE(fmi2Component);
typedef fmi2Status fmi2ExitInitializationModeTYPE(fmi2Component);
typedef fmi2Status fmi2DoStepTYPE(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status fmi2GetRealTYPE(fmi2Component, const fmi2ValueReference *, size_t,
                                   fmi2Real *);
typedef fmi2Status fmi2TerminateTYPE(fmi2Component);
typedef void fmi2FreeInstanceTYPE(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s] %s (status %d): ", instance ? instance : "?",
            category ? category : "", (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void *need(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "fmi2_host: %s not found: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

#define CHECK(call)                                                        \
    do {                                                                   \
        fmi2Status s_ = (call);                                            \
        if (s_ > fmi2Warning) {                                            \
            fprintf(stderr, "fmi2_host: %s failed (status %d)\n", #call, s_); \
            return 1;                                                      \
        }                                                                  \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: %s DIR MODEL_IDENTIFIER GUID STEP_S N_STEPS SEED VR...\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *identifier = argv[2], *guid = argv[3];
    double step = atof(argv[4]);
    int n_steps = atoi(argv[5]);
    fmi2Integer seed = atoi(argv[6]);
    int n_vr = argc - 7;
    fmi2ValueReference *vr = malloc(sizeof *vr * n_vr);
    fmi2Real *values = malloc(sizeof *values * n_vr);
    for (int k = 0; k < n_vr; k++) vr[k] = (fmi2ValueReference)strtoul(argv[7 + k], NULL, 10);

    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, identifier);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "fmi2_host: cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    fmi2InstantiateTYPE *instantiate = need(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = need(lib, "fmi2SetupExperiment");
    fmi2SetIntegerTYPE *set_integer = need(lib, "fmi2SetInteger");
    fmi2EnterInitializationModeTYPE *enter = need(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = need(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *do_step = need(lib, "fmi2DoStep");
    fmi2GetRealTYPE *get_real = need(lib, "fmi2GetReal");
    fmi2TerminateTYPE *terminate = need(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = need(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c-host", fmi2CoSimulation, guid, resources, &callbacks,
                                  fmi2False, fmi2True);
    if (c == NULL) {
        fprintf(stderr, "fmi2_host: fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(set_integer(c, vr, 1, &seed));
    CHECK(enter(c));
    CHECK(exit_init(c));
    double t = 0.0;
    for (int k = 0; k <= n_steps; k++) {
        if (k > 0) {
            CHECK(do_step(c, t, step, fmi2True));
            t = k * step;
        }
        CHECK(get_real(c, vr + 1, n_vr - 1, values));
        printf("%.17g", t);
        for (int j = 0; j < n_vr - 1; j++) printf(" %.17g", values[j]);
        printf("\n");
    }
    CHECK(terminate(c));
    free_instance(c);
    free(vr);
    free(values);
    return 0;
}
