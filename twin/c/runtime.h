/*
 * runtime.h: twin/c/runtime.c's state (rt_t, field for field twin/compiled_runtime.py's
 * _RtStruct) and its calls, shared with twin/c/window.c (the whole co-simulation step in
 * C), which is compiled together with it.
 */
#ifndef KILOTWIN_RUNTIME_H
#define KILOTWIN_RUNTIME_H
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

enum { ITEM_IR = 0, ITEM_ARK = 1 };
enum { RT_OK = 0, RT_INBOX_FULL = -1, RT_SLOT_FULL = -2 };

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
} rt_t;

int64_t rt_ticks(rt_t *r, double t_s);
int64_t rt_resolve(rt_t *r, int64_t n_sent, const int64_t *sent_s, const double *sent_t,
                   int64_t n_kept, const int64_t *kept_s, const int64_t *kept_r,
                   const int64_t *est_mm);
int64_t rt_push_ark(rt_t *r, int64_t m, int64_t target, int64_t deform, int64_t ref);
int64_t rt_duty_updates(rt_t *r, double t_s);
int64_t rt_step(rt_t *r, double t_s);
int64_t rt_window_transmit(rt_t *r, double t0);
int64_t rt_window_resolve(rt_t *r, int64_t have_dist);
#endif
