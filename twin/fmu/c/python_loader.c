/* The FMU's own binary: loads the Python it was exported with, then PythonFMU's.
 *
 * PythonFMU's binary (libpythonfmu-export.so, beside this one) calls Python but does
 * not link it: a Python host provides the interpreter, any other FMI host had to
 * preload libpython. This library is what binaries/linux64/MODEL.so is instead. It
 * needs libpython (DT_NEEDED, found through its RUNPATH: the exporting Python's
 * LIBDIR) and PythonFMU's binary ($ORIGIN), so the host's dlopen of it loads both;
 * the host's dlsym of fmi2* finds PythonFMU's functions among its dependencies. Only
 * fmi2Instantiate is its own, and only to prepare Python the first time:
 *
 * - libpython's symbols are made global (dlopen RTLD_NOLOAD | RTLD_GLOBAL), so that
 *   the extension modules Python imports later (they do not link libpython) find them;
 * - where no Python runs yet (a C host), Python is started as the exporting
 *   interpreter would be: program name = its executable (KT_EXECUTABLE), so that its
 *   prefix, virtual environment and site-packages are the exporter's, whatever the
 *   host's working folder or PATH; no signal handlers (the host's stay); the GIL is
 *   released, and Python is finalised at exit (atexit, before the libraries'
 *   destructors: without it numpy's bundled libgfortran aborted in its teardown).
 *
 * Where Python already runs (FMPy, any Python host), nothing is started: the host's
 * interpreter runs the FMU, as before. Built by twin/fmu/build.py at export with
 * -DKT_LIBPYTHON="libpython3.X.so.1.0" -DKT_EXECUTABLE="/path/to/python".
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef void *(*instantiate_fn)(const char *, int, const char *, const char *, const void *,
                                int, int);

static PyThreadState *started = NULL; /* the thread state of the Python started here */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

static void finalize_at_exit(void) {
    void (*finalize_pythonfmu)(void) =
        (void (*)(void))dlsym(RTLD_DEFAULT, "finalizePythonInterpreter");
    if (finalize_pythonfmu != NULL) finalize_pythonfmu(); /* its state first */
    if (started != NULL && Py_IsInitialized()) {
        PyEval_RestoreThread(started);
        Py_FinalizeEx();
    }
    started = NULL;
}

/* 0 when Python runs (already, or started now); else the reason on stderr. */
static int start_python(void) {
    if (dlopen(KT_LIBPYTHON, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) == NULL) {
        fprintf(stderr, "kilotwin FMU: %s is not loaded: %s\n", KT_LIBPYTHON, dlerror());
        return -1;
    }
    if (Py_IsInitialized()) return 0; /* a Python host: its interpreter runs the FMU */
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    PyStatus status = PyConfig_SetBytesString(&config, &config.program_name, KT_EXECUTABLE);
    if (!PyStatus_Exception(status)) status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(status)) {
        fprintf(stderr, "kilotwin FMU: Python (%s) did not start: %s\n", KT_EXECUTABLE,
                status.err_msg ? status.err_msg : "?");
        return -1;
    }
    started = PyEval_SaveThread();
    atexit(finalize_at_exit);
    return 0;
}

fmi2Component fmi2Instantiate(const char *instance, int type, const char *guid,
                              const char *resources, const void *callbacks, int visible,
                              int logging) {
    static instantiate_fn pythonfmu = NULL;
    pthread_mutex_lock(&lock);
    int ready = start_python();
    if (ready == 0 && pythonfmu == NULL) {
        void *lib = dlopen("libpythonfmu-export.so", RTLD_NOW | RTLD_NOLOAD);
        pythonfmu = lib ? (instantiate_fn)dlsym(lib, "fmi2Instantiate") : NULL;
        if (pythonfmu == NULL) fprintf(stderr, "kilotwin FMU: no PythonFMU fmi2Instantiate\n");
    }
    pthread_mutex_unlock(&lock);
    if (ready != 0 || pythonfmu == NULL) return NULL;
    return pythonfmu(instance, type, guid, resources, callbacks, visible, logging);
}
