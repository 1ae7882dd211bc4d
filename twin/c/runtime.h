/*
 * runtime.h: twin/c/runtime.c's state (rt_t, field for field twin/compiled_runtime.py's
 * _RtStruct) and its calls, shared with twin/c/window.c (the whole co-simulation step in
 * C), which is compiled together with it.
 */
#ifndef KILOTWIN_RUNTIME_H
#define KILOTWIN_RUNTIME_H
#include <stddef.h>
#include <stdint.h>

#include "channel.h"

#define MSG 9 /* message_t data bytes */

/* The compiled controller interface (rule.c's rc_loop, rc_message_rx, rc_message_tx,
 * rc_ark): loop reports its change mask (bit 0 motors, bit 1 spin-up), the duties
 * (bits 8-15 left, 16-23 right) and the next wake tick (bits 24 and up). */
typedef int64_t (*rt_loop_fn)(void *state, int64_t now, const uint8_t *cal);
typedef void (*rt_rx_fn)(void *state, const uint8_t *data, int32_t distance_mm);
typedef void (*rt_tx_fn)(const void *state, uint8_t *out);
typedef void (*rt_ark_fn)(void *state, int32_t target, int32_t deform);

/* A Kilobot C program's calls (controllers/kilolib/kilolib_twin.c's kt_*, in the module's
 * own loaded copy): the calls into the program return what it changed (KT_* bits). */
typedef int64_t (*kt_tick_fn)(uint32_t ticks);
typedef int (*kt_rx_fn)(const uint8_t *data, uint8_t type, int16_t distance_mm, uint32_t ticks);
typedef int (*kt_tx_fn)(uint8_t *out, int *changes, uint32_t ticks);
typedef int (*kt_tx_ok_fn)(uint32_t ticks);
typedef uint16_t (*kt_period_fn)(void);
typedef size_t (*kt_log_take_fn)(char *out, size_t cap, unsigned long *dropped);
typedef unsigned long (*kt_over_rate_fn)(void);
typedef void (*kt_light_fn)(int16_t reading);
enum { KT_MOTORS = 1, KT_SPINUP = 2, KT_COLOR = 4, KT_LOG = 8, KT_FINISHED = 16, KT_CRASHED = 32 };
#define EV_BAD_CRC 64 /* an event of runtime.c's own: a message not sent for its crc */

/* One module's C program (controllers/c_program.py KilobotProgram.compiled_program; field
 * order is twin/compiled_runtime.py's _ProgStruct): its calls, and what it set that
 * Python has not taken yet (events). */
typedef struct {
    kt_tick_fn tick;
    kt_rx_fn rx;
    kt_tx_fn tx;
    kt_tx_ok_fn tx_success;
    kt_period_fn tx_period;
    kt_log_take_fn log_take;
    kt_over_rate_fn log_over_rate;
    kt_light_fn set_light;
    const uint8_t *out;      /* the copy's kt_out: left, right, color */
    int64_t events;          /* KT_COLOR, KT_LOG, KT_FINISHED, EV_BAD_CRC: for Python */
    int64_t color;           /* kt_out.color at the last KT_COLOR */
    int64_t bad_crc;         /* messages not sent for a wrong crc, not yet counted */
    int64_t over_rate;       /* printf calls dropped for the rate cap, not yet counted */
    int64_t over_rate_noted; /* the cap's note is in the log (once per module) */
    int64_t light;           /* the light reading last handed to it (KilobotProgram._light) */
    char *log;               /* the log as KilobotProgram._take_log writes it (malloc'd) */
    int64_t log_len, log_cap;
} rt_prog_t;

enum { ITEM_IR = 0, ITEM_ARK = 1, ITEM_TX_OK = 2 };
enum { RT_OK = 0, RT_INBOX_FULL = -1, RT_SLOT_FULL = -2 };
#define RT_CRASHED 2 /* rt_ticks' return when a program crashed (error_module); rt_step's -2 */
#define KILOLIB_TX_PERIOD 3906 /* kilolib's default kilo_tx_period (timer counts) */

/* One tick of a slot: its time and its module (unequal clocks sort them by both). */
typedef struct {
    double t_s;
    int64_t m;
} rt_slot_tick_t;

/* The channel's buffers for the fused window (twin/channel.py's _Scratch and the kernel
 * state); field order is twin/compiled_runtime.py's _ChannelStruct. */
typedef struct {
    void *state;
    const double *par, *pos, *range_m;
    bitgen_t *bitgen;
    ch_event_t *events;
    int64_t *sent_s;
    double *sent_t;
    int64_t *air_s, *out, *ready, *reached, *kept_s, *kept_r;
    double *kept_d, *kept_t;
    double *diff; /* cap x n complex: (re, im) pairs */
    double *dist; /* cap x n: numpy's abs of diff, written by the caller */
    double *noise;
    const double *bias, *gain, *est_par;
    int64_t *est;
} rt_channel_t;

/* Field order is twin/compiled_runtime.py's _RtStruct: change both together. */
typedef struct {
    int64_t n, inbox_cap, tx_period_ticks;
    int64_t slot, cursor, n_offers, reported_valid, n_dirty, n_spin, spin_cap, error_module;
    double slot_period_s, tick_period_s, spinup_s, slot_end_s;
    rt_loop_fn loop;
    rt_rx_fn rx;
    rt_tx_fn tx;
    rt_ark_fn ark;
    void **states;          /* each module's controller state */
    const uint8_t *cal;     /* n x 4: straight left, straight right, turn left, turn right */
    const uint8_t *listens; /* n x 32: bit u set = module hears sender ID u when queued */
    const int64_t *order;   /* modules in tick order (phase, index) */
    const double *order_phase_s;
    double *slot_times_s;   /* this slot's ticks, in tick order */
    int64_t *ticks, *wake, *due, *tx_due, *offer_tick, *has_offer, *has_bytes, *left, *right;
    int64_t *rep_left, *rep_right; /* the duties last reported */
    double *now_s, *offer_t_s, *spin_start_s, *spin_end_s;
    uint8_t *tx_bytes; /* n x 9: the message each module offered last */
    int64_t *offers_m;
    double *offers_t_s;
    int64_t *dirty, *in_candidates; /* modules whose motors changed (each once), flags */
    double *spin_t_s;               /* spin-ups still to end: (end, module), spin_cap room */
    int64_t *spin_m;
    int64_t *inbox_n, *inbox_kind, *inbox_a, *inbox_b, *inbox_ref; /* n x inbox_cap */
    uint8_t *inbox_payload;                                        /* n x inbox_cap x 9 */
    int64_t *out_m, *out_left, *out_right;                         /* duty updates */
    rt_channel_t *chan;
    int64_t n_sent, n_offered; /* the window being resolved: sent, offered */
    /* Faults (controllers/faults.py FailedModule around the compiled controller): wake
     * above is the runtime's (own_wake, or the fault tick while the motors still run). */
    int64_t *own_wake;                /* the controller's own wake (set_wake's) */
    int64_t *has_fault, *fault_tick;  /* wrapped; its first tick with the fault */
    int64_t *motors_off, *ir_off;     /* what fails from fault_tick on */
    int64_t *stopped;                 /* the fault's one set_motors(0, 0) made */
    const double *phase_s;            /* each module's first tick (by index) */
    /* Unequal clocks (clock_rate_std > 0): a slot's ticks, listed at its start as
     * TickSchedule.next_slot lists them; equal clocks: slot_m is order, n_slot n. */
    int64_t equal_clocks;
    int64_t n_slot, slot_cap;  /* this slot's ticks; room in slot_m and slot_times_s */
    int64_t *slot_m;           /* this slot's modules, in tick order */
    const double *period_s;    /* each module's own tick period */
    rt_slot_tick_t *slot_sort; /* slot_cap of room to sort them in */
    /* C programs (NULL: none): a module with is_prog[m] runs progs[m] (its state is the
     * copy's own memory); messages carry their kilolib type (-1: a plain controller's). */
    rt_prog_t *progs;
    const int64_t *is_prog;
    int64_t *tx_type, *inbox_type; /* n; n x inbox_cap */
    int64_t crashed, n_events;     /* a program crashed; modules with events (Python looks) */
    const char *over_note;         /* the log's note at the rate cap's first drop */
    const char *drop_note;         /* its note of bytes dropped for a full buffer (%lu) */
    /* Lamps: each module's light reading now (-1: none set); with lights_on a program's
     * loop runs at every tick (KilobotProgram.loop hands the reading over there). */
    int64_t lights_on;
    const int64_t *light;
} rt_t;

int64_t rt_ticks(rt_t *r, double t_s);
int64_t rt_resolve(rt_t *r, int64_t n_sent, const int64_t *sent_s, const double *sent_t,
                   int64_t n_kept, const int64_t *kept_s, const int64_t *kept_r,
                   const int64_t *est_mm);
int64_t rt_push_item(rt_t *r, int64_t m, int64_t kind, int64_t a, int64_t b, int64_t ref,
                     const uint8_t *data, int64_t type);
void rt_free_logs(rt_t *r);
int64_t rt_duty_updates(rt_t *r, double t_s);
int64_t rt_step(rt_t *r, double t_s);
int64_t rt_window_transmit(rt_t *r, double t0);
int64_t rt_window_resolve(rt_t *r, int64_t have_dist);
#endif
