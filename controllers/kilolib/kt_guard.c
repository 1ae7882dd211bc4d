/*
 * kt_guard.c: catches a Kilobot program's crash or endless call without taking
 * the twin down. Loaded once per process (controllers/c_program.py); every
 * module's copy of a program enters its code through KT_GUARD_BEGIN/END
 * (kilolib_twin.c), which point the running thread's guard at the copy's jump
 * buffer and arm a budget of that thread's CPU time. A fault (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) or
 * the budget's SIGVTALRM inside program code jumps back to the copy's entry,
 * which marks the program dead; outside program code the signal goes to
 * whatever handler was there before (Python's faulthandler, or the default).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <setjmp.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define KT_API __attribute__((visibility("default")))

typedef struct {
    sigjmp_buf *current; /* the jump buffer of the program code running now, or NULL */
    long budget_us;      /* CPU time one call may take before it is stopped */
    timer_t timer;       /* this thread's CPU-time timer: SIGVTALRM to this thread */
} kt_guard_t;

static __thread kt_guard_t guard; /* one per thread: trials in threads do not mix */
static __thread int guard_ready;
static __thread pid_t guard_pid; /* a forked child makes its own timer (none is inherited) */

static const int SIGNALS[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGVTALRM};
#define N_SIGNALS (sizeof SIGNALS / sizeof SIGNALS[0])
static struct sigaction previous[N_SIGNALS];
static int installed;
static __thread void *alt_stack;

static void on_signal(int sig, siginfo_t *info, void *context) {
    (void)info;
    (void)context;
    sigjmp_buf *to = guard_ready ? guard.current : NULL;
    if (to != NULL) {
        guard.current = NULL;
        siglongjmp(*to, sig);
    }
    for (size_t k = 0; k < N_SIGNALS; ++k) /* not ours: the handler before us takes it */
        if (SIGNALS[k] == sig) sigaction(sig, &previous[k], NULL);
    if (sig == SIGABRT || sig == SIGVTALRM) raise(sig);
    /* a fault returns to the faulting instruction, which faults again under that handler */
}

/* --check-memory: AddressSanitizer's report (its runtime preloaded, the programs built
 * with -fsanitize=address) is kept here before ASan aborts, which the guard then catches
 * as a SIGABRT in program code; the twin reads it to name the error and the line. */
#define KT_ASAN_BYTES 16384
static char asan_report[KT_ASAN_BYTES];
static size_t asan_len;

static void on_asan_report(const char *text) {
    size_t n = strlen(text);
    if (n >= KT_ASAN_BYTES) n = KT_ASAN_BYTES - 1;
    memcpy(asan_report, text, n);
    asan_report[n] = 0;
    asan_len = n;
}

/* Copy the last report (at most cap bytes) to out and forget it; its length (0: none). */
KT_API size_t kt_guard_asan_report(char *out, size_t cap) {
    size_t n = asan_len < cap ? asan_len : cap;
    memcpy(out, asan_report, n);
    asan_len = 0;
    return n;
}

/* 1 when the AddressSanitizer runtime is in the process (and now reports here). */
KT_API int kt_guard_asan(void) {
    void (*set_callback)(void (*)(const char *)) =
        (void (*)(void (*)(const char *)))dlsym(RTLD_DEFAULT, "__asan_set_error_report_callback");
    if (set_callback == NULL) return 0;
    set_callback(on_asan_report);
    return 1;
}

/* This thread's guard, set up: the handlers (once per process), an alternate signal
 * stack (a program that overflows its own stack is caught too) and a CPU-time timer.
 * NULL on failure. */
KT_API kt_guard_t *kt_guard_thread(void) {
    if (guard_ready && guard_pid == getpid()) return &guard;
    guard_ready = 0;
    if (alt_stack == NULL) {
        size_t size = 1 << 16;
        alt_stack = malloc(size);
        if (alt_stack == NULL) return NULL;
        stack_t ss = {.ss_sp = alt_stack, .ss_size = size, .ss_flags = 0};
        if (sigaltstack(&ss, NULL) != 0) return NULL;
    }
    if (!installed) {
        struct sigaction sa;
        memset(&sa, 0, sizeof sa);
        sa.sa_sigaction = on_signal;
        sa.sa_flags = SA_SIGINFO | SA_ONSTACK | SA_NODEFER;
        sigemptyset(&sa.sa_mask);
        for (size_t k = 0; k < N_SIGNALS; ++k)
            if (sigaction(SIGNALS[k], &sa, &previous[k]) != 0) return NULL;
        installed = 1;
    }
    struct sigevent sev;
    memset(&sev, 0, sizeof sev);
    sev.sigev_notify = SIGEV_THREAD_ID;
    sev.sigev_signo = SIGVTALRM;
#ifdef sigev_notify_thread_id
    sev.sigev_notify_thread_id = gettid();
#else
    sev._sigev_un._tid = gettid(); /* glibc before 2.37 has no name for it */
#endif
    if (timer_create(CLOCK_THREAD_CPUTIME_ID, &sev, &guard.timer) != 0) return NULL;
    guard.budget_us = 2000000;
    guard_pid = getpid();
    guard_ready = 1;
    return &guard;
}
