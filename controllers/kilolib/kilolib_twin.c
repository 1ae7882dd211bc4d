/*
 * kilolib for kilotwin: the Kilobot interface of kilolib.h, driven by the twin.
 *
 * Every module loads its own copy of the compiled program (its own globals).
 * The program's main() runs as a coroutine on its own stack: the twin resumes
 * it at the module's ticks and it hands control back when it waits (the end
 * of a loop pass, or delay()). Callbacks (message receive/transmit) run when
 * the twin calls them, between ticks' program runs, like the robot's
 * interrupts. Nothing here reads a clock or the host: same seed, same run.
 * The twin's side of the interface is the kt_* functions (controllers/c_program.py).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <link.h>
#include <pthread.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/time.h>
#include <time.h>
#include <ucontext.h>
#include <unistd.h>

#include "kilolib.h"

#define KT_API __attribute__((visibility("default")))

/* Bits of the change mask every kt_* call returns (reset after each call). */
enum {
    KT_MOTORS = 1,   /* set_motors was called: kt_out.left / right */
    KT_SPINUP = 2,   /* spinup_motors was called */
    KT_COLOR = 4,    /* set_color was called: kt_out.color */
    KT_LOG = 8,       /* the log has text: kt_log_take */
    KT_FINISHED = 16, /* main() returned: the program does nothing more */
    KT_CRASHED = 32   /* the program crashed or overran its budget: kt_crash_signal */
};

/* kt_guard.c's process-wide state (one per process, shared by every module's copy). */
typedef struct {
    sigjmp_buf *current;
    long budget_us;
    timer_t timer;
} kt_guard_t;

/* What the program set, read by the twin when the change mask says so. */
typedef struct {
    uint8_t left, right, color;
} kt_out_t;
KT_API kt_out_t kt_out;

volatile uint32_t kilo_ticks;
volatile uint16_t kilo_tx_period = 3906;
uint16_t kilo_uid;
uint8_t kilo_turn_left, kilo_turn_right, kilo_straight_left, kilo_straight_right;

static void kt_no_rx(message_t *msg, distance_measurement_t *dist) {
    (void)msg;
    (void)dist;
}
static message_t *kt_no_tx(void) { return NULL; }
static void kt_no_tx_success(void) {}

message_rx_t kilo_message_rx = kt_no_rx;
message_tx_t kilo_message_tx = kt_no_tx;
message_tx_success_t kilo_message_tx_success = kt_no_tx_success;

extern int main(void);

/* --- the program's coroutine ------------------------------------------------------ */
static ucontext_t kt_host_ctx, kt_prog_ctx;
static void *kt_stack;
static size_t kt_stack_size;
static int kt_changes;
static int kt_in_program;   /* 1 while the coroutine runs (delay may wait) */
static int kt_running;      /* main() started and has not returned */
static uint32_t kt_wake;    /* first tick at which the coroutine is resumed */
static uint64_t kt_prog_us; /* the program's clock: tick time plus its delays */
static uint32_t kt_period_us;
static uint64_t kt_hard_state;
static kt_guard_t *kt_guard;
static sigjmp_buf kt_jump;
static int kt_crash; /* what stopped the program (KT_STOP_* | value); 0 while it is alive */

/* kt_crash: a fault's signal number (1..64; SIGVTALRM: the CPU budget), or one of these
 * kinds ORed with the call's value (exit status, signal): c_program.py's crash_cause
 * and its _EXIT.._SLEEP (the kind is code >> 8). */
enum {
    KT_STOP_EXIT = 0x100,    /* exit(status) */
    KT_STOP_UEXIT = 0x200,   /* _exit / _Exit / syscall(SYS_exit...)(status) */
    KT_STOP_QEXIT = 0x300,   /* quick_exit(status) */
    KT_STOP_ABORT = 0x400,   /* abort() */
    KT_STOP_RAISE = 0x500,   /* raise / kill / pthread_kill / ... of this process (signal) */
    KT_STOP_SLEEP = 0x600    /* sleep / usleep / nanosleep / pause / sigsuspend */
};

/* The real timer_settime (the program's own calls reach the wrapper below, refused). */
int __real_timer_settime(timer_t timer, int flags, const struct itimerspec *t,
                         struct itimerspec *old);

static void kt_budget(long us) {
    struct itimerspec t = {{0, 0}, {us / 1000000, us % 1000000 * 1000}};
    __real_timer_settime(kt_guard->timer, 0, &t, NULL);
}

/* Program code runs between these: a crash or an overrun jumps back to the END, marks
 * the program dead and the call returns normally (the twin then reports the crash). */
#define KT_GUARD_BEGIN                                  \
    if (kt_crash == 0) {                                \
        int kt_sig = sigsetjmp(kt_jump, 0);             \
        if (kt_sig == 0) {                              \
            kt_guard->current = &kt_jump;               \
            kt_budget(kt_guard->budget_us);
#define KT_GUARD_END                                    \
        } else {                                        \
            kt_crash = kt_sig;                          \
            kt_running = 0;                             \
            kt_in_program = 0;                          \
            kt_changes |= KT_CRASHED;                   \
        }                                               \
        kt_budget(0);                                   \
        kt_guard->current = NULL;                       \
    }

static void kt_entry(void) {
    main();
    kt_running = 0;
    kt_changes |= KT_FINISHED;
}

/* Back to the twin; returns when the twin resumes the program at a tick >= kt_wake. */
static void kt_wait(uint32_t wake_tick) {
    kt_wake = wake_tick;
    kt_in_program = 0;
    swapcontext(&kt_prog_ctx, &kt_host_ctx);
    kt_in_program = 1;
}

static void kt_resume(void) {
    KT_GUARD_BEGIN
    kt_in_program = 1;
    swapcontext(&kt_host_ctx, &kt_prog_ctx);
    kt_in_program = 0;
    KT_GUARD_END
}

/* The signal that stopped the program: 0 while it runs, SIGVTALRM for the CPU budget. */
KT_API int kt_crash_signal(void) { return kt_crash; }

/* Set the module up (before main runs): uid, calibration, tick period, random seed. */
KT_API int kt_init(uint16_t uid, uint8_t straight_left, uint8_t straight_right, uint8_t turn_left,
                   uint8_t turn_right, uint32_t tick_period_us, uint64_t seed,
                   uint32_t stack_bytes, kt_guard_t *guard) {
    if (kt_stack != NULL || tick_period_us == 0 || guard == NULL) return -1; /* once */
    /* the stack, between two inaccessible pages: an overflow (below) or a write past
     * its top faults, it does not overwrite the twin's memory */
    size_t page = (size_t)sysconf(_SC_PAGESIZE);
    stack_bytes = (uint32_t)((stack_bytes + page - 1) / page * page);
    char *base = mmap(NULL, stack_bytes + 2 * page, PROT_READ | PROT_WRITE,
                      MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (base == MAP_FAILED) return -2;
    if (mprotect(base, page, PROT_NONE) != 0 ||
        mprotect(base + page + stack_bytes, page, PROT_NONE) != 0) {
        munmap(base, stack_bytes + 2 * page);
        return -3;
    }
    kt_stack = base + page;
    kt_stack_size = stack_bytes;
    kt_guard = guard;
    kilo_uid = uid;
    kilo_straight_left = straight_left;
    kilo_straight_right = straight_right;
    kilo_turn_left = turn_left;
    kilo_turn_right = turn_right;
    kt_period_us = tick_period_us;
    kt_hard_state = seed;
    getcontext(&kt_prog_ctx);
    kt_prog_ctx.uc_stack.ss_sp = kt_stack;
    kt_prog_ctx.uc_stack.ss_size = stack_bytes;
    kt_prog_ctx.uc_link = &kt_host_ctx;
    makecontext(&kt_prog_ctx, kt_entry, 0);
    return 0;
}

/* The change mask in the low 8 bits, the tick at which the program runs next above them
 * (UINT32_MAX once main has returned), so the twin need not call in before then. */
static int64_t kt_report(void) {
    int64_t changes = kt_changes;
    kt_changes = 0;
    uint32_t wake = kt_running ? kt_wake : UINT32_MAX;
    return changes | ((int64_t)wake << 8);
}

/* The first tick: run main() until it waits (kilo_start runs setup, then waits). */
KT_API int64_t kt_setup(uint32_t ticks) {
    kilo_ticks = ticks;
    kt_prog_us = (uint64_t)ticks * kt_period_us;
    kt_running = 1;
    kt_resume();
    return kt_report();
}

/* A tick: resume the program if it is due. */
KT_API int64_t kt_tick(uint32_t ticks) {
    kilo_ticks = ticks;
    if (kt_running && ticks >= kt_wake) kt_resume();
    return kt_report();
}

/* --- the IR reception's two readings -------------------------------------------------
 * kilolib keeps each robot's calibration in EEPROM: the high- and low-gain readings of a
 * message sent from 0, 0.5, ..., 6.5 cm beyond body contact (kilolib.c kilo_irhigh,
 * kilo_irlow; estimate_distance). No robot's table is published, so the twin has one of its
 * own (ASSUMPTION: its shape only; docs/kilolib.md): each step a multiple of 5 readings,
 * so that the readings it makes from a distance (kt_gains, the table read linearly, and
 * past its end along its last step) come back through kilolib's estimate_distance as that
 * same distance, to the millimetre, for every channel estimate 33..255 mm. */
uint16_t kilo_irhigh[14] = {1015, 980, 940, 895, 845, 790, 730, 670, 610, 555, 505, 460, 420, 410};
uint16_t kilo_irlow[14] = {700, 660, 620, 580, 540, 500, 460, 420, 380, 340, 300, 260, 220, 180};

/* The readings a message sent from distance_mm (the channel's estimate) gives; 0 or less:
 * from above (the ARK's overhead emitter), saturated, as at contact. */
static distance_measurement_t kt_gains(int distance_mm) {
    distance_measurement_t d;
    if (distance_mm <= 0) {
        d.low_gain = d.high_gain = 1023;
        return d;
    }
    int x = distance_mm < 33 ? 0 : distance_mm > 255 ? 222 : distance_mm - 33; /* mm beyond contact */
    int i = x / 5 < 13 ? x / 5 : 12; /* segment i .. i + 1 (the last one past the table) */
    int rest = x - 5 * i;
    d.high_gain = (int16_t)(kilo_irhigh[i] + (kilo_irhigh[i + 1] - kilo_irhigh[i]) * rest / 5);
    d.low_gain = (int16_t)(kilo_irlow[i] + (kilo_irlow[i + 1] - kilo_irlow[i]) * rest / 5);
    if (d.low_gain < 0) d.low_gain = 0;
    return d;
}

/* A message received at tick `ticks`: kilo_ticks is the module's count at that tick, as
 * the robot's timer interrupt keeps it while main() is inside delay(). Types from BOOT up
 * are kilolib's own system messages, never handed to the program (kilolib.c
 * process_message); the twin acts on none of them. */
KT_API int kt_message_rx(const uint8_t *data, uint8_t type, int16_t distance_mm, uint32_t ticks) {
    if (type >= BOOT) return 0;
    message_t msg;
    distance_measurement_t dist = kt_gains(distance_mm);
    kilo_ticks = ticks;
    memcpy(msg.data, data, sizeof msg.data);
    msg.type = type;
    msg.crc = message_crc(&msg);
    KT_GUARD_BEGIN
    kilo_message_rx(&msg, &dist);
    KT_GUARD_END
    int changes = kt_changes;
    kt_changes = 0;
    return changes;
}

/* 1: a message to offer, its 9 data bytes then its type copied to out (10 bytes); 0: none;
 * -1: a message with a wrong crc. */
KT_API int kt_message_tx(uint8_t *out, int *changes, uint32_t ticks) {
    message_t *volatile msg = NULL;
    volatile int rc = 0;
    kilo_ticks = ticks;
    KT_GUARD_BEGIN
    msg = kilo_message_tx();
    if (msg != NULL) { /* the program's memory: read inside the guard */
        if (msg->crc != message_crc(msg)) rc = -1;
        else memcpy(out, msg->data, sizeof msg->data), out[9] = msg->type, rc = 1;
    }
    KT_GUARD_END
    *changes = kt_changes;
    kt_changes = 0;
    return kt_crash ? 0 : rc;
}

KT_API int kt_message_tx_success(uint32_t ticks) {
    kilo_ticks = ticks;
    KT_GUARD_BEGIN
    kilo_message_tx_success();
    KT_GUARD_END
    int changes = kt_changes;
    kt_changes = 0;
    return changes;
}

/* kilo_tx_period as the program left it (timer counts; 3906 unless it wrote another). */
KT_API uint16_t kt_tx_period(void) { return kilo_tx_period; }

/* --- state: this copy's writable data and the program's stack ------------------------- */
/* The object's writable memory (.data, .bss: every global of the program and of this file)
 * outside its read-only-after-relocation part, found from its program headers. */
static uintptr_t kt_data_lo, kt_data_hi;

static int kt_find_data(struct dl_phdr_info *info, size_t size, void *unused) {
    (void)size;
    (void)unused;
    uintptr_t me = (uintptr_t)&kt_out, lo = 0, hi = 0, relro_end = 0;
    int mine = 0;
    for (int i = 0; i < info->dlpi_phnum; ++i) {
        const ElfW(Phdr) *ph = &info->dlpi_phdr[i];
        uintptr_t a = info->dlpi_addr + ph->p_vaddr, b = a + ph->p_memsz;
        if (ph->p_type == PT_LOAD && a <= me && me < b) mine = 1;
        if (ph->p_type == PT_LOAD && (ph->p_flags & PF_W)) lo = a, hi = b;
        if (ph->p_type == PT_GNU_RELRO) relro_end = b;
    }
    if (!mine) return 0;
    uintptr_t page = (uintptr_t)sysconf(_SC_PAGESIZE);
    relro_end &= ~(page - 1); /* the loader protects whole pages of it */
    kt_data_lo = relro_end > lo ? relro_end : lo;
    kt_data_hi = hi;
    return 1;
}

/* Bytes of a saved state: the data, then the stack once there is one (kt_init). */
KT_API size_t kt_state_size(void) {
    if (kt_data_hi == 0) dl_iterate_phdr(kt_find_data, NULL);
    return (kt_data_hi - kt_data_lo) + (kt_stack != NULL ? kt_stack_size : 0);
}

KT_API void kt_state_save(uint8_t *out) {
    size_t data = kt_data_hi - kt_data_lo;
    memcpy(out, (void *)kt_data_lo, data);
    if (kt_stack != NULL) memcpy(out + data, kt_stack, kt_stack_size);
}

/* Put back a state saved from this same copy, of n bytes (between calls only). A state
 * saved before kt_init leaves the stack mapped but unused (kt_init maps a new one). */
KT_API void kt_state_load(const uint8_t *in, size_t n) {
    size_t data = kt_data_hi - kt_data_lo;
    uintptr_t lo = kt_data_lo, hi = kt_data_hi;
    if (n > data && kt_stack != NULL) memcpy(kt_stack, in + data, n - data);
    memcpy((void *)lo, in, data); /* every static, these included, takes its saved value */
    kt_data_lo = lo, kt_data_hi = hi;
}

/* Unmap the program's stack (the twin calls it when the module's copy is dropped). */
KT_API void kt_free(void) {
    if (kt_stack == NULL) return;
    size_t page = (size_t)sysconf(_SC_PAGESIZE);
    munmap((char *)kt_stack - page, kt_stack_size + 2 * page);
    kt_stack = NULL;
}

/* --- log (printf) ------------------------------------------------------------------ */
#define KT_LOG_BYTES 16384
/* At most this many bytes of log per second of the module's clock (a burst of one
 * second's worth at most); a printf over it is dropped unformatted and counted. */
#define KT_LOG_RATE 4096
static char kt_log[KT_LOG_BYTES];
static size_t kt_log_len;
static unsigned long kt_log_dropped;      /* bytes dropped for a full buffer */
static unsigned long kt_log_over_rate;    /* printf calls dropped for the rate cap */
static uint64_t kt_log_tokens, kt_log_at_us;
static int kt_log_started;

static int kt_vprintf(const char *format, va_list args) {
    uint64_t now = (uint64_t)kilo_ticks * kt_period_us;
    if (!kt_log_started) kt_log_started = 1, kt_log_tokens = KT_LOG_RATE, kt_log_at_us = now;
    if (now > kt_log_at_us) {
        uint64_t more = (now - kt_log_at_us) * KT_LOG_RATE / 1000000u;
        if (more > 0) {
            kt_log_tokens = kt_log_tokens + more > KT_LOG_RATE ? KT_LOG_RATE : kt_log_tokens + more;
            kt_log_at_us = now;
        }
    }
    if (kt_log_tokens == 0) { /* over the cap: not even formatted (a flood costs no time) */
        kt_log_over_rate += 1;
        kt_changes |= KT_LOG;
        return 0;
    }
    char line[512];
    int n = vsnprintf(line, sizeof line, format, args);
    if (n < 0) return n;
    size_t len = (size_t)n < sizeof line ? (size_t)n : sizeof line - 1;
    if (len > kt_log_tokens) {
        kt_log_over_rate += 1;
        kt_log_tokens = 0;
    } else if (kt_log_len + len > KT_LOG_BYTES) {
        kt_log_dropped += len;
    } else {
        memcpy(kt_log + kt_log_len, line, len);
        kt_log_len += len;
        kt_log_tokens -= len;
    }
    kt_changes |= KT_LOG;
    return n;
}

int kt_printf(const char *format, ...) {
    va_list args;
    va_start(args, format);
    int n = kt_vprintf(format, args);
    va_end(args);
    return n;
}

/* ARGoS-Kilobot's debug_info_set / debug_info_get (debug.h): the last value of each field
 * (up to KT_DEBUG_FIELDS of them), a change logged as "FIELD = VALUE". */
#define KT_DEBUG_FIELDS 64
static const char *kt_debug_name[KT_DEBUG_FIELDS];
static double kt_debug_value[KT_DEBUG_FIELDS];
static int kt_debug_count;

static int kt_debug_find(const char *field) {
    for (int k = 0; k < kt_debug_count; ++k)
        if (kt_debug_name[k] == field || strcmp(kt_debug_name[k], field) == 0) return k;
    return -1;
}

void kt_debug_set(const char *field, double value) {
    int k = kt_debug_find(field);
    if (k >= 0 && kt_debug_value[k] == value) return;
    if (k < 0 && kt_debug_count < KT_DEBUG_FIELDS) k = kt_debug_count++, kt_debug_name[k] = field;
    if (k < 0) { /* no room to tell a change from a repeat: said once, then not logged */
        static int kt_debug_full_said;
        if (!kt_debug_full_said)
            kt_printf("debug_info_set: more than %d fields; %s and later ones are not kept\n",
                      KT_DEBUG_FIELDS, field);
        kt_debug_full_said = 1;
        return;
    }
    kt_debug_value[k] = value;
    if (value == (double)(long long)value && value > -1e15 && value < 1e15)
        kt_printf("%s = %lld\n", field, (long long)value);
    else
        kt_printf("%s = %.9g\n", field, value);
}

double kt_debug_get(const char *field) {
    int k = kt_debug_find(field);
    return k < 0 ? 0.0 : kt_debug_value[k];
}

/* printf calls dropped for the rate cap since the last call; resets the count. */
KT_API unsigned long kt_log_take_over_rate(void) {
    unsigned long n = kt_log_over_rate;
    kt_log_over_rate = 0;
    return n;
}

/* Copy the log (at most cap bytes) to out and empty it; its length. */
KT_API size_t kt_log_take(char *out, size_t cap, unsigned long *dropped) {
    size_t len = kt_log_len < cap ? kt_log_len : cap;
    memcpy(out, kt_log, len);
    memmove(kt_log, kt_log + len, kt_log_len - len);
    kt_log_len -= len;
    *dropped = kt_log_dropped;
    kt_log_dropped = 0;
    return len;
}

/* --- the kilolib interface --------------------------------------------------------- */
void kilo_init(void) {}

void kilo_start(void (*setup)(void), void (*loop)(void)) {
    if (setup != NULL) setup();
    kt_wait(kilo_ticks); /* setup is done: loop starts at this same tick */
    for (;;) {
        uint64_t before_us = kt_prog_us;
        loop();
        if (kt_prog_us == before_us) { /* no time passed in this pass: wait for the next tick */
            kt_wait(kilo_ticks + 1);
            kt_prog_us = (uint64_t)kilo_ticks * kt_period_us;
        }
    }
}

/* Wait us microseconds of the module's clock. kilolib's delay() busy-waits while timer 0
 * goes on counting (kilolib.c delay, TIMER0_COMPA_vect), so when it returns kilo_ticks
 * counts the ticks that came during it: the program resumes at the last tick at or before
 * the wait's end (a 1000 ms wait from a tick sees 30 ticks, 984 ms), and its own clock
 * keeps the rest, so that waits shorter than a tick add up. */
void kt_delay_us(uint64_t us) {
    if (!kt_in_program) return; /* in a callback: the robot would stall its interrupt */
    kt_prog_us += us;
    uint64_t wake = kt_prog_us / kt_period_us;
    if (wake > kilo_ticks) kt_wait((uint32_t)wake);
}

void delay(uint16_t ms) { kt_delay_us((uint64_t)ms * 1000u); }

/* CRC-16/CCITT, reflected (polynomial 0x8408, start 0xffff) over data then type:
 * the checksum kilolib's messages carry. */
uint16_t message_crc(const message_t *msg) {
    uint16_t crc = 0xffffu;
    for (int i = 0; i < 10; ++i) {
        crc ^= i < 9 ? msg->data[i] : msg->type;
        for (int bit = 0; bit < 8; ++bit) crc = (crc & 1u) ? (crc >> 1) ^ 0x8408u : crc >> 1;
    }
    return crc;
}

/* kilolib's estimate (kilolib.c estimate_distance), rewritten: the high-gain reading where
 * it is below 900 (far), the low-gain one where the high gain is above 700 (near), a blend
 * of the two between; each read off its table as a line between the two entries it falls
 * between, in mm beyond contact; 33 mm added (the body's diameter). */
static uint8_t kt_table_mm(const uint16_t *table, int reading, int past_end) {
    int i = past_end;
    for (int k = 1; k < 14; ++k)
        if (reading > table[k]) {
            i = k;
            break;
        }
    if (i == 255) return 90; /* weaker than the table's last entry: kilolib's 9 cm */
    double slope = (table[i] - table[i - 1]) / 0.5; /* readings per cm */
    double at_zero = (double)table[i] - slope * (i * 0.5);
    double mm = ((double)reading - at_zero) * 10.0;
    return (uint8_t)((int)mm / (int)slope);
}

uint8_t estimate_distance(const distance_measurement_t *d) {
    uint8_t high = 255, low = 255;
    if (d->high_gain < 900) high = d->high_gain > kilo_irhigh[0] ? 0 : kt_table_mm(kilo_irhigh, d->high_gain, 13);
    if (d->high_gain > 700) low = d->low_gain > kilo_irlow[0] ? 0 : kt_table_mm(kilo_irlow, d->low_gain, 255);
    if (low != 255 && high != 255)
        return (uint8_t)(33 + ((double)high * (900.0 - d->high_gain) + (double)low * (d->high_gain - 700.0)) / 200.0);
    return (uint8_t)(33 + (low != 255 ? low : high));
}

/* splitmix64 over the module's seed (drawn from its own random stream). */
uint8_t rand_hard(void) {
    uint64_t z = (kt_hard_state += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return (uint8_t)((z ^ (z >> 31)) >> 56);
}

/* kilolib's software generator (kilolib.c rand_soft / rand_seed): an 8-bit xorshift
 * (<< 3, >> 5) stirred by a counter, the seed starting at 0xaa in every module;
 * rand_seed sets the seed, not the counter. */
static uint8_t kt_soft_seed = 0xaa, kt_soft_accumulator = 0;

uint8_t rand_soft(void) {
    kt_soft_seed ^= (uint8_t)(kt_soft_seed << 3);
    kt_soft_seed ^= (uint8_t)(kt_soft_seed >> 5);
    kt_soft_seed ^= (uint8_t)(kt_soft_accumulator++ >> 2);
    return kt_soft_seed;
}

void rand_seed(uint8_t seed) { kt_soft_seed = seed; }

/* The light sensor reads the scenario's lamps ([[lights]]; 0 without), set by the twin
 * before each call into the program; battery and temperature are fixed readings. */
static int16_t kt_light;
KT_API void kt_set_light(int16_t reading) { kt_light = reading; }
int16_t get_ambientlight(void) { return kt_light; }
int16_t get_voltage(void) { return 700; }
int16_t get_temperature(void) { return 292; }

void set_motors(uint8_t left, uint8_t right) {
    kt_out.left = left;
    kt_out.right = right;
    kt_changes |= KT_MOTORS;
}

void spinup_motors(void) { kt_changes |= KT_SPINUP; }

void set_color(uint8_t color) {
    kt_out.color = color;
    kt_changes |= KT_COLOR;
}

/* --- what a program may not do to the process ------------------------------------------
 * c_build.py links every program with -Wl,--wrap=NAME for each of these, so that the
 * program's (and only the program's) calls to NAME land here. Inside program code each
 * ends the module's program, as a fault does (KT_GUARD_END), instead of the process;
 * the twin reports it as program-crashed. A call made by inline assembly, or through
 * a pointer from dlsym, does not come here (docs/kilolib.md). */
#define KT_WRAPPED(ret, name, ...) \
    ret __real_##name(__VA_ARGS__); \
    ret __wrap_##name(__VA_ARGS__)

static const int kt_guarded[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGVTALRM};

__attribute__((noreturn)) void __real__exit(int status);

/* End the program's run now: back to its KT_GUARD_BEGIN with `code` (never 0). Outside
 * program code (a constructor or destructor the loader runs) there is no guard: the
 * process stops, saying why. */
static __attribute__((noreturn)) void kt_stop(int code) {
    if (kt_guard != NULL && kt_guard->current == &kt_jump) {
        kt_guard->current = NULL;
        siglongjmp(kt_jump, code);
    }
    static const char why[] =
        "kilotwin: a Kilobot program ended the process outside its calls "
        "(in a constructor or destructor?)\n";
    (void)!write(2, why, sizeof why - 1);
    __real__exit(70);
}

static int kt_is_self(pid_t pid) { return pid == 0 || pid == -1 || pid == getpid() || pid == -getpgrp(); }

KT_WRAPPED(void, exit, int status) { kt_stop(KT_STOP_EXIT | (status & 0xff)); }
KT_WRAPPED(void, _Exit, int status) { kt_stop(KT_STOP_UEXIT | (status & 0xff)); }
void __wrap__exit(int status) { kt_stop(KT_STOP_UEXIT | (status & 0xff)); }
KT_WRAPPED(void, quick_exit, int status) { kt_stop(KT_STOP_QEXIT | (status & 0xff)); }
KT_WRAPPED(void, abort, void) { kt_stop(KT_STOP_ABORT | SIGABRT); }

KT_WRAPPED(int, raise, int sig) {
    if (sig <= 0 || sig >= 65) return errno = EINVAL, -1;
    kt_stop(KT_STOP_RAISE | sig);
}

KT_WRAPPED(int, kill, pid_t pid, int sig) {
    if (sig == 0) return __real_kill(pid, 0);
    if (sig < 0 || sig >= 65) return errno = EINVAL, -1;
    if (kt_is_self(pid)) kt_stop(KT_STOP_RAISE | sig);
    return errno = EPERM, -1; /* another process: a Kilobot signals none */
}

KT_WRAPPED(int, killpg, pid_t group, int sig) {
    if (sig == 0) return __real_killpg(group, 0);
    if (sig < 0 || sig >= 65) return errno = EINVAL, -1;
    if (group == 0 || group == getpgrp()) kt_stop(KT_STOP_RAISE | sig);
    return errno = EPERM, -1;
}

KT_WRAPPED(int, sigqueue, pid_t pid, int sig, const union sigval value) {
    if (sig == 0) return __real_sigqueue(pid, 0, value);
    if (sig < 0 || sig >= 65) return errno = EINVAL, -1;
    if (kt_is_self(pid)) kt_stop(KT_STOP_RAISE | sig);
    return errno = EPERM, -1;
}

KT_WRAPPED(int, pthread_kill, pthread_t thread, int sig) {
    if (sig == 0) return __real_pthread_kill(thread, 0);
    if (sig < 0 || sig >= 65) return EINVAL;
    kt_stop(KT_STOP_RAISE | sig); /* every thread is the twin's */
}

KT_WRAPPED(int, tgkill, pid_t tgid, pid_t tid, int sig) {
    if (sig == 0) return __real_tgkill(tgid, tid, 0);
    if (sig < 0 || sig >= 65) return errno = EINVAL, -1;
    if (tgid == getpid()) kt_stop(KT_STOP_RAISE | sig);
    return errno = EPERM, -1;
}

/* The guard's signals stay deliverable: a program may block others, not these. */
static const sigset_t *kt_unguarded(const sigset_t *set, sigset_t *copy) {
    if (set == NULL) return NULL;
    *copy = *set;
    for (size_t k = 0; k < sizeof kt_guarded / sizeof kt_guarded[0]; ++k)
        sigdelset(copy, kt_guarded[k]);
    return copy;
}

KT_WRAPPED(int, sigprocmask, int how, const sigset_t *set, sigset_t *old) {
    sigset_t copy;
    return __real_sigprocmask(how, how == SIG_UNBLOCK ? set : kt_unguarded(set, &copy), old);
}

KT_WRAPPED(int, pthread_sigmask, int how, const sigset_t *set, sigset_t *old) {
    sigset_t copy;
    return __real_pthread_sigmask(how, how == SIG_UNBLOCK ? set : kt_unguarded(set, &copy), old);
}

/* Handlers are the process's, shared by every module and the twin: a program may read
 * them, not change them. */
KT_WRAPPED(int, sigaction, int sig, const struct sigaction *act, struct sigaction *old) {
    if (act != NULL) return errno = EPERM, -1;
    return __real_sigaction(sig, NULL, old);
}

/* signal() and the other ways to set a handler (System V, BSD): refused alike; the BSD
 * masks below are accepted without effect (they have no error return). */
#define KT_NO_HANDLER(name) \
    KT_WRAPPED(sighandler_t, name, int sig, sighandler_t handler) { \
        (void)sig, (void)handler; \
        return errno = EPERM, SIG_ERR; \
    }
KT_NO_HANDLER(signal)
KT_NO_HANDLER(sysv_signal)
KT_NO_HANDLER(__sysv_signal)
KT_NO_HANDLER(bsd_signal)
KT_NO_HANDLER(sigset)
KT_WRAPPED(int, sigignore, int sig) { (void)sig; return errno = EPERM, -1; }
KT_WRAPPED(int, sighold, int sig) { (void)sig; return errno = EPERM, -1; }
KT_WRAPPED(int, sigblock, int mask) { (void)mask; return 0; }
KT_WRAPPED(int, sigsetmask, int mask) { (void)mask; return 0; }

/* Timers that signal the process later, in whatever code runs then (SIGALRM's default
 * ends the process), and a second process that would run the twin on from here: a
 * Kilobot has neither. */
KT_WRAPPED(unsigned int, alarm, unsigned int s) { (void)s; return 0; }
KT_WRAPPED(useconds_t, ualarm, useconds_t us, useconds_t interval) {
    (void)us, (void)interval;
    return 0;
}
KT_WRAPPED(int, setitimer, int which, const struct itimerval *t, struct itimerval *old) {
    (void)which, (void)t, (void)old;
    return errno = EPERM, -1;
}
/* POSIX timers too: a program could disarm the timer of its own CPU budget (kt_budget)
 * and then loop for ever. */
KT_WRAPPED(int, timer_create, clockid_t c, struct sigevent *e, timer_t *t) {
    (void)c, (void)e, (void)t;
    return errno = EPERM, -1;
}
KT_WRAPPED(int, timer_settime, timer_t t, int f, const struct itimerspec *v, struct itimerspec *o) {
    (void)t, (void)f, (void)v, (void)o;
    return errno = EPERM, -1;
}
KT_WRAPPED(int, timer_delete, timer_t t) { (void)t; return errno = EPERM, -1; }
KT_WRAPPED(pid_t, fork, void) { return errno = ENOSYS, -1; }
KT_WRAPPED(pid_t, vfork, void) { return errno = ENOSYS, -1; }

/* Waiting in real time: the CPU budget would never stop it, and the module's clock is
 * the twin's. */
KT_WRAPPED(unsigned int, sleep, unsigned int s) { kt_stop(KT_STOP_SLEEP | 1); (void)s; }
KT_WRAPPED(int, usleep, useconds_t us) { kt_stop(KT_STOP_SLEEP | 2); (void)us; }
KT_WRAPPED(int, nanosleep, const struct timespec *t, struct timespec *rem) {
    (void)t, (void)rem;
    kt_stop(KT_STOP_SLEEP | 3);
}
KT_WRAPPED(int, clock_nanosleep, clockid_t c, int f, const struct timespec *t,
           struct timespec *rem) {
    (void)c, (void)f, (void)t, (void)rem;
    kt_stop(KT_STOP_SLEEP | 4);
}
KT_WRAPPED(int, pause, void) { kt_stop(KT_STOP_SLEEP | 5); }
KT_WRAPPED(int, sigsuspend, const sigset_t *mask) { (void)mask; kt_stop(KT_STOP_SLEEP | 6); }

/* The module never exits: handlers registered for it are accepted and never run (they
 * would run from an unloaded copy at the process's exit). */
KT_WRAPPED(int, atexit, void (*f)(void)) { (void)f; return 0; }
KT_WRAPPED(int, at_quick_exit, void (*f)(void)) { (void)f; return 0; }
KT_WRAPPED(int, on_exit, void (*f)(int, void *), void *arg) { (void)f, (void)arg; return 0; }

/* syscall(2) for the numbers above; every other number as it is. */
KT_WRAPPED(long, syscall, long number, ...) {
    va_list ap;
    va_start(ap, number);
    long a[6];
    for (int k = 0; k < 6; ++k) a[k] = va_arg(ap, long);
    va_end(ap);
    switch (number) {
    case SYS_exit:
    case SYS_exit_group:
        kt_stop(KT_STOP_UEXIT | (int)(a[0] & 0xff));
    case SYS_kill:
        return __wrap_kill((pid_t)a[0], (int)a[1]);
    case SYS_tgkill:
        return __wrap_tgkill((pid_t)a[0], (pid_t)a[1], (int)a[2]);
    case SYS_tkill:
        if (a[1] == 0) break;
        kt_stop(KT_STOP_RAISE | (int)(a[1] & 0x7f));
    case SYS_rt_sigaction:
    case SYS_rt_sigprocmask:
    case SYS_setitimer:
    case SYS_timer_create:
    case SYS_timer_settime:
    case SYS_timer_delete:
        errno = EPERM;
        return -1;
    }
    return __real_syscall(number, a[0], a[1], a[2], a[3], a[4], a[5]);
}

/* printf and its kin from <stdio.h> (a program without debug.h, or one the compiler
 * turned into puts/putchar) go to the module's log, under its cap, as kt_printf does. */
KT_WRAPPED(int, printf, const char *format, ...) {
    va_list args;
    va_start(args, format);
    int n = kt_vprintf(format, args);
    va_end(args);
    return n;
}
KT_WRAPPED(int, __printf_chk, int flag, const char *format, ...) {
    (void)flag;
    va_list args;
    va_start(args, format);
    int n = kt_vprintf(format, args);
    va_end(args);
    return n;
}
KT_WRAPPED(int, vprintf, const char *format, va_list args) { return kt_vprintf(format, args); }
KT_WRAPPED(int, puts, const char *text) { return kt_printf("%s\n", text) < 0 ? EOF : 1; }
KT_WRAPPED(int, putchar, int c) { return kt_printf("%c", c) < 0 ? EOF : (unsigned char)c; }
