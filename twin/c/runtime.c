/*
 * runtime.c: the firmware runtime's per-step work (twin/firmware.py,
 * FirmwareRuntime.advance and duty_updates) compiled, for lattices whose every
 * module runs a controller with a compiled interface (rule-c: controllers/c/rule.c).
 * Equal to the Python runtime to the bit: the same ticks in the same order, the same
 * wake and transmit rules, the same deliveries, the same duty reports
 * (tests/twin/test_compiled_runtime.py). twin/compiled_runtime.py owns every array
 * below (numpy) and moves the state between them and the Python runtime's fields.
 *
 * At a window's end rt_ticks returns 1 and the window is resolved in two calls around
 * one numpy call: rt_window_transmit (channel.c's carrier sense and transmissions, and
 * the complex differences from each sender on air to every module), numpy's abs of
 * those (the reference's receiver distances, to the bit), rt_window_resolve (channel.c's
 * receptions, numpy's own normals from libnpyrandom, the estimates, then rt_resolve).
 * This object is compiled with channel.c and numpy's libnpyrandom.a.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "runtime.h"

double random_standard_normal(bitgen_t *bitgen_state); /* numpy's libnpyrandom */

#define RT_API __attribute__((visibility("default")))
#define TIMER_COUNTS_PER_TICK 255 /* kilolib timer 0: counts added per tick */

static void update_due(rt_t *r, int64_t m) {
    int64_t wake = r->wake[m], tx = r->tx_due[m];
    r->due[m] = r->has_offer[m] ? wake : (wake < tx ? wake : tx);
}

static void mark_dirty(rt_t *r, int64_t m) {
    if (!r->in_candidates[m]) {
        r->in_candidates[m] = 1;
        r->dirty[r->n_dirty++] = m;
    }
}

/* Make room in the spin-up list when duty_updates has not been called for a while (the
 * FMU's duty override): an entry that ended by t is popped at the next call anyway, so
 * a module already changed needs none and any other one only its earliest; what
 * the next call reports is unchanged. At most 2 n entries stay (room is 3 n). */
static void compact_spins(rt_t *r, double t) {
    int64_t kept = 0;
    for (int64_t j = 0; j < r->n_spin; ++j) {
        int64_t m = r->spin_m[j], keep = 1;
        double e = r->spin_t_s[j];
        if (e <= t) {
            if (r->in_candidates[m]) keep = 0;
            for (int64_t i = 0; keep && i < r->n_spin; ++i)
                if (i != j && r->spin_m[i] == m && r->spin_t_s[i] <= t &&
                    (r->spin_t_s[i] < e || (r->spin_t_s[i] == e && i < j)))
                    keep = 0; /* an earlier entry of the same module stays */
        }
        if (keep) {
            r->spin_t_s[kept] = e;
            r->spin_m[kept] = m;
            ++kept;
        }
    }
    r->n_spin = kept;
}

/* FailedModule._fw at tick k: from the fault tick on a motors_off module's motors are
 * dead, and the first ARK, loop or transmit callback there stops them, once
 * (set_motors(0, 0): a change); a delivery (message_rx) never makes the stop. */
static int motors_dead(rt_t *r, int64_t m, int64_t k, int *changed) {
    if (!r->has_fault[m] || !r->motors_off[m] || k < r->fault_tick[m]) return 0;
    if (!r->stopped[m]) {
        r->stopped[m] = 1;
        r->left[m] = r->right[m] = 0;
        *changed = 1;
    }
    return 1;
}

/* FailedModule's ir_off from the fault tick on: no transmit offer, no reception. */
static int ir_dead(const rt_t *r, int64_t m, int64_t k) {
    return r->has_fault[m] && r->ir_off[m] && k >= r->fault_tick[m];
}

/* FailedModule.next_wake_tick: the controller's own, or the fault's start while the
 * motors still run. */
static int64_t fault_wake(const rt_t *r, int64_t m) {
    int64_t wake = r->own_wake[m], start = r->fault_tick[m];
    return r->motors_off[m] && !r->stopped[m] && start < wake ? start : wake;
}

/* Module m's message (in tx_bytes) offered at its tick k, time t, for this window. */
static void offer(rt_t *r, int64_t m, int64_t k, double t) {
    r->has_offer[m] = 1;
    r->has_bytes[m] = 1;
    r->offer_tick[m] = k;
    r->offer_t_s[m] = t;
    r->offers_m[r->n_offers] = m;
    r->offers_t_s[r->n_offers] = t;
    r->n_offers += 1;
}

/* The end of module m's tick k at time t (note_motors, then the count and the first tick
 * due): a motor change is marked for the duty reports, with its spin-up's end. */
static void end_tick(rt_t *r, int64_t m, int64_t k, double t, int changed) {
    if (changed) {
        mark_dirty(r, m);
        if (r->spin_end_s[m] > t) {
            if (r->n_spin == r->spin_cap) compact_spins(r, t);
            r->spin_t_s[r->n_spin] = r->spin_end_s[m];
            r->spin_m[r->n_spin] = m;
            r->n_spin += 1;
        }
    }
    r->ticks[m] = k + 1;
    update_due(r, m);
}

/* FirmwareRuntime._tick for a started module whose controller declares its wake. */
static void tick(rt_t *r, int64_t m, double t) {
    int64_t k = r->ticks[m];
    void *st = r->states[m];
    int changed = 0, fault = (int)r->has_fault[m];
    r->now_s[m] = t;
    int64_t n_box = r->inbox_n[m];
    if (n_box) {
        int64_t base = m * r->inbox_cap;
        for (int64_t i = base; i < base + n_box; ++i) {
            if (r->inbox_kind[i] == ITEM_IR) {
                if (!(fault && ir_dead(r, m, k)))
                    r->rx(st, r->inbox_payload + MSG * i, (int32_t)r->inbox_a[i]);
            } else {
                if (fault) motors_dead(r, m, k, &changed); /* FailedModule.ark_rx: stop first */
                if (r->inbox_a[i] >= 0 || r->inbox_b[i] >= 0)
                    r->ark(st, (int32_t)r->inbox_a[i], (int32_t)r->inbox_b[i]);
            }
        }
        r->inbox_n[m] = 0;
        if (fault) r->wake[m] = fault_wake(r, m); /* asked again after the deliveries */
    }
    if (k >= r->wake[m]) {
        int dead = fault && motors_dead(r, m, k, &changed);
        int64_t report = r->loop(st, k, r->cal + 4 * m);
        r->wake[m] = r->own_wake[m] = report >> 24;
        if (report & 0xFF) { /* set_motors (and spinup_motors): nothing on dead motors */
            if ((report & 2) && !dead) { /* spinup_motors(): full duty from now for spinup_s */
                r->spin_start_s[m] = t;
                r->spin_end_s[m] = t + r->spinup_s;
            }
            r->left[m] = dead ? 0 : (report >> 8) & 0xFF;
            r->right[m] = dead ? 0 : (report >> 16) & 0xFF;
            changed = 1;
        }
    }
    if (!r->has_offer[m] && k >= r->tx_due[m] && !(fault && ir_dead(r, m, k))) {
        if (fault) motors_dead(r, m, k, &changed); /* FailedModule.message_tx's firmware */
        r->tx(st, r->tx_bytes + MSG * m);
        offer(r, m, k, t);
    }
    if (fault) r->wake[m] = fault_wake(r, m);
    end_tick(r, m, k, t, changed);
}

/* --- C programs (controllers/c_program.py KilobotProgram, in runtime.c's loop) ------- */
static int log_append(rt_prog_t *p, const char *text, size_t len) {
    if (p->log_len + (int64_t)len > p->log_cap) {
        int64_t cap = p->log_cap ? p->log_cap : 4096;
        while (cap < p->log_len + (int64_t)len) cap *= 2;
        char *grown = realloc(p->log, (size_t)cap);
        if (grown == NULL) return -1;
        p->log = grown;
        p->log_cap = cap;
    }
    memcpy(p->log + p->log_len, text, len);
    p->log_len += (int64_t)len;
    return 0;
}

/* Free every program's log memory (the Python side has taken the text). */
RT_API void rt_free_logs(rt_t *r) {
    for (int64_t m = 0; r->progs && m < r->n; ++m) {
        free(r->progs[m].log);
        r->progs[m].log = NULL;
        r->progs[m].log_len = r->progs[m].log_cap = 0;
    }
}

/* KilobotProgram._take_log: the copy's log text, a note of bytes dropped for a full
 * buffer, and the rate cap's note at its first drop; 1 when memory ran out. */
static int take_log(const rt_t *r, rt_prog_t *p) {
    char buf[16384], note[128];
    unsigned long dropped = 0;
    size_t n = p->log_take(buf, sizeof buf, &dropped);
    int bad = log_append(p, buf, n);
    if (dropped) {
        int k = snprintf(note, sizeof note, r->drop_note, dropped);
        bad |= log_append(p, note, (size_t)k);
    }
    unsigned long over = p->log_over_rate();
    if (over) {
        p->over_rate += (int64_t)over;
        if (!p->over_rate_noted) {
            p->over_rate_noted = 1;
            bad |= log_append(p, r->over_note, strlen(r->over_note));
        }
    }
    return bad;
}

/* KilobotProgram._apply after a call into module m's program at tick time t: the motors
 * ((0, 0) on dead ones, still a change), a spin-up, the LED, the log; 1 when the program
 * crashed (or the log's memory ran out), which ends the ticks (crashed). */
static int program_changes(rt_t *r, int64_t m, double t, int changes, int dead, int *changed) {
    if (!changes) return 0;
    rt_prog_t *p = r->progs + m;
    if (changes & KT_MOTORS) {
        r->left[m] = dead ? 0 : p->out[0];
        r->right[m] = dead ? 0 : p->out[1];
        *changed = 1;
    }
    if ((changes & KT_SPINUP) && !dead) {
        r->spin_start_s[m] = t;
        r->spin_end_s[m] = t + r->spinup_s;
        *changed = 1;
    }
    if (changes & KT_COLOR) p->color = p->out[2];
    int bad = (changes & KT_LOG) ? take_log(r, p) : 0;
    int64_t events = changes & (KT_COLOR | KT_LOG | KT_FINISHED);
    if (events) {
        r->n_events += !p->events;
        p->events |= events;
    }
    if ((changes & KT_CRASHED) || bad) {
        r->crashed = (changes & KT_CRASHED) ? 1 : 2;
        r->error_module = m;
        return 1;
    }
    return 0;
}

/* FirmwareRuntime._tick for module m running a C program (a fault around it included):
 * its inbox (messages with their type, ARK messages as kilolib bytes, transmit
 * successes), the program when its wake is due, a transmit offer. 1: it crashed (the
 * tick stops at that call, as the Python runtime's raise stops it). */
static int tick_program(rt_t *r, int64_t m, double t) {
    int64_t k = r->ticks[m];
    rt_prog_t *p = r->progs + m;
    uint32_t now = (uint32_t)k;
    int changed = 0, fault = (int)r->has_fault[m], crash = 0;
    r->now_s[m] = t;
    int64_t n_box = r->inbox_n[m], base = m * r->inbox_cap;
    for (int64_t i = base; i < base + n_box && !crash; ++i) {
        const uint8_t *data = r->inbox_payload + MSG * i;
        if (r->inbox_kind[i] == ITEM_IR) { /* FailedModule.message_rx: never the stop */
            if (fault && ir_dead(r, m, k)) continue;
            int dead = fault && r->motors_off[m] && k >= r->fault_tick[m];
            int64_t type = r->inbox_type[i] < 0 ? 0 : r->inbox_type[i]; /* MESSAGE_NORMAL */
            int c = p->rx(data, (uint8_t)type, (int16_t)r->inbox_a[i], now);
            crash = program_changes(r, m, t, c, dead, &changed);
        } else if (r->inbox_kind[i] == ITEM_ARK) { /* FailedModule.ark_rx: the stop first */
            int dead = fault && motors_dead(r, m, k, &changed);
            if (r->inbox_a[i]) { /* one of the message's kilolib messages (encode_ark) */
                int c = p->rx(data, (uint8_t)r->inbox_type[i], 0, now);
                crash = program_changes(r, m, t, c, dead, &changed);
            }
        } else { /* message_tx_success */
            int dead = fault && motors_dead(r, m, k, &changed);
            crash = program_changes(r, m, t, p->tx_success(now), dead, &changed);
        }
    }
    r->inbox_n[m] = 0;
    if (crash) return 1; /* the Python runtime raises there: the tick goes no further */
    if (r->lights_on && r->light[m] >= 0 && r->light[m] != p->light) {
        p->set_light((int16_t)r->light[m]); /* KilobotProgram.loop: the lamps' reading */
        p->light = r->light[m];
    }
    if (k >= r->wake[m]) { /* FailedModule.loop makes the stop at every tick */
        int dead = fault && motors_dead(r, m, k, &changed);
        if (k >= r->own_wake[m]) { /* KilobotProgram.loop: its own wake */
            int64_t report = p->tick(now);
            r->own_wake[m] = report >> 8;
            crash = program_changes(r, m, t, (int)(report & 0xFF), dead, &changed);
        }
    }
    if (crash) return 1;
    if (!r->has_offer[m] && k >= r->tx_due[m] && !(fault && ir_dead(r, m, k))) {
        int dead = fault && motors_dead(r, m, k, &changed), c = 0;
        uint8_t out[MSG + 1];
        int rc = p->tx(out, &c, now);
        if (program_changes(r, m, t, c, dead, &changed)) return 1;
        if (rc == 1) {
            memcpy(r->tx_bytes + MSG * m, out, MSG);
            r->tx_type[m] = out[MSG];
            offer(r, m, k, t);
        } else if (rc == -1) {
            p->bad_crc += 1;
            r->n_events += !p->events;
            p->events |= EV_BAD_CRC;
        }
    }
    r->wake[m] = fault ? fault_wake(r, m) : r->own_wake[m];
    end_tick(r, m, k, t, changed);
    return 0;
}

/* Every tick of the current slot at or before t_s, in tick order; 1 when t_s reaches
 * the slot's end (the caller resolves the window, then calls rt_resolve), else 0;
 * RT_CRASHED when a program crashed (error_module; Python raises). */
RT_API int64_t rt_ticks(rt_t *r, double t_s) {
    int64_t n = r->n_slot, i = r->cursor;
    while (i < n && r->slot_times_s[i] <= t_s) {
        int64_t m = r->slot_m[i];
        if (r->ticks[m] < r->due[m] && !r->inbox_n[m] &&
            !(r->lights_on && r->progs && r->is_prog[m])) {
            r->ticks[m] += 1; /* nothing due: loop() is idle, as the controller promised */
            if (r->progs && r->is_prog[m]) r->now_s[m] = r->slot_times_s[i]; /* Python's tick */
        } else if (r->progs && r->is_prog[m]) {
            if (tick_program(r, m, r->slot_times_s[i])) {
                r->cursor = i + 1;
                return RT_CRASHED;
            }
        } else {
            tick(r, m, r->slot_times_s[i]);
        }
        ++i;
    }
    r->cursor = i;
    return t_s >= r->slot_end_s;
}

static int64_t hears(const rt_t *r, int64_t m, uint8_t sender_id) {
    return (r->listens[32 * m + (sender_id >> 3)] >> (sender_id & 7)) & 1;
}

static int by_time_then_module(const void *a, const void *b) {
    const rt_slot_tick_t *x = a, *y = b;
    if (x->t_s != y->t_s) return x->t_s < y->t_s ? -1 : 1;
    return (x->m > y->m) - (x->m < y->m);
}

/* TickSchedule.next_slot with unequal clocks: every module's ticks before the new slot's
 * end (phase + k period, one rounding each), sorted by (time, module). RT_SLOT_FULL (the
 * module in error_module) past slot_cap, which compiled_runtime.py makes a bound. */
static int64_t next_slot_unequal(rt_t *r) {
    double end = r->slot_end_s;
    int64_t count = 0;
    for (int64_t m = 0; m < r->n; ++m) {
        int64_t k = r->ticks[m];
        double t = r->phase_s[m] + (double)k * r->period_s[m];
        while (t < end) {
            if (count == r->slot_cap) {
                r->error_module = m;
                return RT_SLOT_FULL;
            }
            r->slot_sort[count].t_s = t;
            r->slot_sort[count].m = m;
            ++count;
            ++k;
            t = r->phase_s[m] + (double)k * r->period_s[m];
        }
    }
    qsort(r->slot_sort, (size_t)count, sizeof *r->slot_sort, by_time_then_module);
    for (int64_t i = 0; i < count; ++i) {
        r->slot_times_s[i] = r->slot_sort[i].t_s;
        r->slot_m[i] = r->slot_sort[i].m;
    }
    r->n_slot = count;
    return RT_OK;
}

/* FirmwareRuntime._resolve_slot, _deliver and _next_slot: restart the transmit clocks
 * of the messages sent; hand each delivery to its receiver now, or queue it behind
 * what waits in its inbox; then list the next slot's ticks. RT_INBOX_FULL (the
 * module in error_module) when an inbox has no room; RT_SLOT_FULL as next_slot_unequal. */
RT_API int64_t rt_resolve(rt_t *r, int64_t n_sent, const int64_t *sent_s, const double *sent_t,
                          int64_t n_kept, const int64_t *kept_s, const int64_t *kept_r,
                          const int64_t *est_mm) {
    for (int64_t i = 0; i < n_sent; ++i) {
        int64_t s = sent_s[i], period = r->tx_period_ticks;
        int prog = r->progs && r->is_prog[s];
        if (prog) { /* KilobotProgram.tx_period_ticks: kilo_tx_period as it is now */
            uint16_t counts = r->progs[s].tx_period();
            if (counts != KILOLIB_TX_PERIOD) period = counts / TIMER_COUNTS_PER_TICK + 1;
        }
        double elapsed = floor((sent_t[i] - r->offer_t_s[s]) / r->period_s[s] + 1e-9);
        r->tx_due[s] = r->offer_tick[s] + (int64_t)elapsed + period;
        r->has_offer[s] = 0;
        update_due(r, s);
        if (prog && rt_push_item(r, s, ITEM_TX_OK, 0, 0, -1, NULL, -1) != RT_OK)
            return RT_INBOX_FULL; /* kilo_message_tx_success at its next tick */
    }
    r->n_offers = 0;
    for (int64_t i = 0; i < n_kept; ++i) {
        int64_t s = kept_s[i], m = kept_r[i];
        const uint8_t *data = r->tx_bytes + MSG * s;
        int64_t n_box = r->inbox_n[m];
        if (r->progs && r->is_prog[m]) { /* a program hears every sender, at its tick */
            if (rt_push_item(r, m, ITEM_IR, est_mm[i], 0, -1, data, r->tx_type[s]) != RT_OK)
                return RT_INBOX_FULL;
            continue;
        }
        if (!n_box) {
            if (r->has_fault[m]) { /* FirmwareRuntime._deliver's path for a FailedModule */
                if (!hears(r, m, data[0])) continue;
                r->now_s[m] = r->phase_s[m] + (double)r->ticks[m] * r->period_s[m];
                if (ir_dead(r, m, r->ticks[m])) continue; /* message_rx ignores it */
            }
            r->rx(r->states[m], data, (int32_t)est_mm[i]);
            continue;
        }
        if (!hears(r, m, data[0])) continue; /* message_rx would ignore it (listens_to) */
        int64_t type = r->progs ? r->tx_type[s] : -1;
        if (rt_push_item(r, m, ITEM_IR, est_mm[i], 0, -1, data, type) != RT_OK)
            return RT_INBOX_FULL;
    }
    r->slot += 1;
    r->slot_end_s = (double)(r->slot + 1) * r->slot_period_s;
    r->cursor = 0;
    if (!r->equal_clocks) return next_slot_unequal(r);
    double shift = (double)r->slot * r->tick_period_s; /* phase + k * period, one rounding each */
    for (int64_t i = 0; i < r->n; ++i) r->slot_times_s[i] = r->order_phase_s[i] + shift;
    return RT_OK;
}

/* An item for module m's next tick: kind ITEM_*, its values a and b (a rule ARK
 * message's rc_ark codes: target 0 forward, 1 left, 2 right; deform 0 or 1; -1 none), ref
 * (an ARK message's index on the Python side, else -1), its MSG data bytes (NULL: zeros)
 * and their kilolib type (-1: a plain controller's bytes). RT_INBOX_FULL (error_module)
 * without room. */
RT_API int64_t rt_push_item(rt_t *r, int64_t m, int64_t kind, int64_t a, int64_t b,
                            int64_t ref, const uint8_t *data, int64_t type) {
    int64_t n_box = r->inbox_n[m];
    if (n_box == r->inbox_cap) {
        r->error_module = m;
        return RT_INBOX_FULL;
    }
    int64_t j = m * r->inbox_cap + n_box;
    r->inbox_kind[j] = kind;
    r->inbox_a[j] = a;
    r->inbox_b[j] = b;
    r->inbox_ref[j] = ref;
    if (r->progs) r->inbox_type[j] = type;
    if (data)
        memcpy(r->inbox_payload + MSG * j, data, MSG);
    else
        memset(r->inbox_payload + MSG * j, 0, MSG);
    r->inbox_n[m] = n_box + 1;
    return RT_OK;
}

static void duty_at(const rt_t *r, int64_t m, double t, int64_t *left, int64_t *right) {
    if (r->spin_start_s[m] <= t && t < r->spin_end_s[m]) {
        *left = *right = 255; /* SPINUP_DUTY */
    } else {
        *left = r->left[m];
        *right = r->right[m];
    }
}

/* rt_ticks, then rt_duty_updates when no window ends: the runtime's whole step in one
 * call. -1 when t_s reaches the slot's end (resolve it, then call again), -2 when a
 * program crashed (error_module), else the
 * number of duty updates in out_m / out_left / out_right. */
RT_API int64_t rt_step(rt_t *r, double t_s) {
    int64_t end = rt_ticks(r, t_s);
    if (end == RT_CRASHED) return -2;
    if (end) return -1;
    return rt_duty_updates(r, t_s);
}

/* FirmwareRuntime.duty_updates: the modules whose duties at t_s differ from the last
 * reported (all of them the first time), in out_m / out_left / out_right; how many. */
RT_API int64_t rt_duty_updates(rt_t *r, double t_s) {
    int64_t due_spins = 0;
    for (int64_t j = 0; j < r->n_spin; ++j) due_spins |= r->spin_t_s[j] <= t_s;
    if (!r->n_dirty && !due_spins && r->reported_valid) return 0;
    /* spin-ups that ended, in (end, module) order as the Python heap pops them */
    int64_t n_cand = r->n_dirty;
    for (;;) {
        int64_t best = -1;
        for (int64_t j = 0; j < r->n_spin; ++j) {
            if (r->spin_t_s[j] > t_s) continue;
            if (best < 0 || r->spin_t_s[j] < r->spin_t_s[best] ||
                (r->spin_t_s[j] == r->spin_t_s[best] && r->spin_m[j] < r->spin_m[best]))
                best = j;
        }
        if (best < 0) break;
        int64_t m = r->spin_m[best];
        r->n_spin -= 1;
        r->spin_t_s[best] = r->spin_t_s[r->n_spin];
        r->spin_m[best] = r->spin_m[r->n_spin];
        if (!r->in_candidates[m]) {
            r->in_candidates[m] = 1;
            r->dirty[n_cand++] = m;
        }
    }
    int64_t all = !r->reported_valid, count = all ? r->n : n_cand, n_out = 0;
    for (int64_t i = 0; i < count; ++i) {
        int64_t m = all ? i : r->dirty[i], left, right;
        duty_at(r, m, t_s, &left, &right);
        if (all || left != r->rep_left[m] || right != r->rep_right[m]) {
            r->rep_left[m] = left;
            r->rep_right[m] = right;
            r->out_m[n_out] = m;
            r->out_left[n_out] = left;
            r->out_right[n_out] = right;
            ++n_out;
        }
    }
    for (int64_t i = 0; i < n_cand; ++i) r->in_candidates[r->dirty[i]] = 0;
    r->n_dirty = 0;
    r->reported_valid = 1;
    return n_out;
}

/* The window that ends now, first half: channel.c's carrier sense and transmissions on
 * this slot's offers (from t0, the channel's time), then diff[j n + i] = z(air_s[j]) -
 * z(i) for every transmission on air, as the reference's numpy subtraction. Returns the
 * rows the caller turns into distances (0: none needed), or ch_transmit's error
 * (E_ROOM: grow the channel's state and call again; nothing changed). */
RT_API int64_t rt_window_transmit(rt_t *r, double t0) {
    rt_channel_t *c = r->chan;
    int64_t n = r->n;
    int64_t n_sent = ch_transmit(c->state, t0, r->slot_end_s, c->par, r->offers_m,
                                 r->offers_t_s, r->n_offers, c->pos, c->range_m, c->bitgen,
                                 c->events, c->sent_s, c->sent_t, c->air_s, c->out);
    if (n_sent < 0) return n_sent;
    r->n_sent = n_sent;
    r->n_offered = r->n_offers;
    int64_t n_air = c->out[O_N_AIR];
    if (!c->out[O_N_READY]) return 0;
    for (int64_t j = 0; j < n_air; ++j) {
        const double *a = c->pos + 2 * c->air_s[j];
        double *row = c->diff + 2 * n * j;
        for (int64_t i = 0; i < n; ++i) {
            row[2 * i] = a[0] - c->pos[2 * i];
            row[2 * i + 1] = a[1] - c->pos[2 * i + 1];
        }
    }
    return n_air;
}

/* Second half: receptions (with the distances when have_dist), numpy's normals for the
 * estimates, the estimates, then rt_resolve's deliveries and the next slot. */
RT_API int64_t rt_window_resolve(rt_t *r, int64_t have_dist) {
    rt_channel_t *c = r->chan;
    if (c->out[O_N_AIR])
        ch_resolve(c->state, r->slot_end_s, c->par, have_dist ? c->dist : NULL, c->range_m,
                   c->bitgen, c->ready, c->reached, c->kept_s, c->kept_r, c->kept_d, c->kept_t,
                   c->out);
    int64_t n_kept = c->out[O_N_KEPT];
    if (n_kept) {
        for (int64_t i = 0; i < n_kept; ++i) c->noise[i] = random_standard_normal(c->bitgen);
        ch_estimates(r->n, n_kept, c->kept_s, c->kept_r, c->kept_d, c->noise, c->bias, c->gain,
                     c->est_par, c->est);
    }
    return rt_resolve(r, r->n_sent, c->sent_s, c->sent_t, n_kept, c->kept_s, c->kept_r, c->est);
}

/* sizeof(rt_t) and sizeof(rt_prog_t), which twin/compiled_runtime.py checks against its
 * ctypes mirrors when it loads this library. */
RT_API int64_t rt_struct_sizes(int64_t which) {
    return which == 0 ? (int64_t)sizeof(rt_t) : (int64_t)sizeof(rt_prog_t);
}
