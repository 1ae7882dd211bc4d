/*
 * window.c: the twin's whole co-simulation step in C (twin/trial.py Trial._step_at on its
 * usual path), repeated until Python has something to do: the firmware runtime's ticks
 * and duty reports (runtime.c), the IR channel's window at each slot end (channel.c, with
 * the receiver distances computed here as numpy computes them), the duty writes into the
 * model (models/actuation.py MotorDrive.apply_modules), the planar drive's aim (aim.c),
 * mj_step (MuJoCo's own, through the pointer the Python bindings' library gives) and the
 * health checks (twin/world.py World.check_health, as a flag: Python raises).
 *
 * win_run stops before a step that Python must take (a tracker sample is due, the step
 * budget is spent) and inside a step that went wrong (the
 * channel's on-air list needs room, a kernel error, a full inbox, a heading past the aim's
 * range, a failed health check); twin/compiled_window.py says what each code asks of
 * Python. Equal to the Python path to the bit (tests/twin/test_compiled_window.py, the
 * goldens). Compiled with runtime.c, channel.c, aim.c and numpy's libnpyrandom.a.
 */
#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>

#include <mujoco/mujoco.h>

#include "runtime.h"

#define WIN_API __attribute__((visibility("default")))

int64_t aim_write(int64_t n, const double *qpos, const int64_t *yaw_qpos, const double *cos0,
                  const double *sin0, const double *axes, const int64_t *wrap,
                  double *wrap_prm); /* aim.c */

typedef void (*win_mj_step_fn)(const mjModel *m, mjData *d);
typedef mjfLogHandler (*win_set_log_handler_fn)(mjfLogHandler handler);

/* What win_run returns: why it stopped (twin/compiled_window.py's Stop, in this order). */
enum {
    W_BUDGET, W_SAMPLE, W_ROOM, W_KERNEL, W_INBOX, W_HEADING, W_HEALTH, W_SLOT_FULL, W_MUJOCO,
    W_CRASHED
};
#define TIME_TOLERANCE_S 1e-9 /* models/actuation.py: two times this close are one instant */

double random_standard_normal(bitgen_t *bitgen_state); /* numpy's libnpyrandom */
enum { DRIVE_AVERAGED = 0, DRIVE_ROTORS = 1 };
/* The channel counters a window adds (twin/channel.py ChannelStats, in this order). */
enum { S_OFFERED, S_BACKOFFS, S_SENT, S_REACHED, S_COLLIDED, S_LOST, S_DELIVERED, S_SIZE };

/* Field order is twin/compiled_window.py's _WinStruct: change both together. */
typedef struct {
    /* fixed once built */
    int64_t n, n_springs, drive, aim, free_joints, noise_on;
    int64_t friction_stride, gain_stride, bias_stride;
    double timestep_s, cosim_step_s, lift_limit_m, spring_limit_m;
    double dead_duty, span_duty, vibrating_friction, floor_friction;
    double noise_std, noise_period_s; /* the actuation noise (models/noise.py) */
    win_mj_step_fn mj_step;
    win_set_log_handler_fn set_log_handler; /* MuJoCo's mju_setLogHandler */
    const mjModel *m;
    mjData *d;
    const int64_t *bodies;   /* n: each module's body */
    const double *rest_z_m;  /* n: its centre's height at rest (free joints) */
    const int64_t *act;      /* n x 3 drive actuators (averaged), n x 2 motors (rotors) */
    const int64_t *fric_ids; /* n x 3: dofs (planar) or leg geoms (contact) */
    const double *fric_factors;               /* 3 */
    const double *p_left, *p_right, *p_mixed; /* 3 each: drive_twists' terms */
    const double *drag;                       /* 3 */
    double *friction, *gain, *bias;           /* the model's arrays a drive write changes */
    const int64_t *yaw_qpos;                  /* aim.c's arrays (models/drive_aim.py) */
    const double *cos0, *sin0, *axes;
    const int64_t *wrap;
    /* bound at every entry */
    rt_t *rt;
    double *duties;       /* n x 2: World._duties */
    const double *gains;  /* n x 2: MotorDrive.motor_gains */
    double *noise;        /* n x 2: this period's cycle_noise (drawn here too) */
    bitgen_t *bitgen;     /* the motor drive's generator (MotorDrive.rng) */
    double *last;         /* n x 2: the effective duties last written */
    int64_t *vibrating;   /* n: -1 not yet written, 0 off, 1 on */
    double sample_at_s;   /* the tracker samples at t >= this (its time less a nanosecond) */
    double next_draw_s;   /* MotorDrive._next_cycle_s: the next noise draw */
    double chan_time_s;   /* IRChannel.time_s */
    int64_t chan_busy;    /* IRChannel._cbusy */
    /* written by win_run */
    int64_t drive_changed, steps, error_module, drew; /* drive_changed: last or vibrating */
    double runtime_time_s; /* FirmwareRuntime.state.time_s: the last runtime step's time */
    int64_t stats[S_SIZE];
    char mujoco_error[512]; /* what mju_error said (W_MUJOCO) */
} win_t;

/* MotorDrive._switch: module m's drag and floor friction for motors on or off. */
static void switch_drive(win_t *w, int64_t m, int64_t vibrating) {
    w->vibrating[m] = vibrating;
    const int64_t *a = w->act + 3 * m, *k = w->fric_ids + 3 * m;
    for (int i = 0; i < 3; ++i) {
        double drag = vibrating ? w->drag[i] : 0.0;
        w->gain[w->gain_stride * a[i]] = drag;
        w->bias[w->bias_stride * a[i]] = -drag;
    }
    double mu = vibrating ? w->vibrating_friction : w->floor_friction;
    for (int i = 0; i < 3; ++i) w->friction[w->friction_stride * k[i]] = mu * w->fric_factors[i];
}

static double py_max0(double x) { return 0.0 > x ? 0.0 : x; }       /* max(x, 0.0) */
static double py_clip(double x) { return x < 0.0 ? 0.0 : (x > 255.0 ? 255.0 : x); }

/* MotorDrive._write_module: module m's effective (left, right) duty into the model. */
static void write_module(win_t *w, int64_t m, double left, double right) {
    double *ctrl = w->d->ctrl;
    if (w->drive == DRIVE_ROTORS) {
        const int64_t *a = w->act + 2 * m;
        ctrl[a[0]] = py_clip(left);
        ctrl[a[1]] = py_clip(right);
        return;
    }
    double sl = py_max0(left - w->dead_duty) / w->span_duty;
    double sr = py_max0(right - w->dead_duty) / w->span_duty;
    double slr = sl * sr;
    const int64_t *a = w->act + 3 * m;
    for (int i = 0; i < 3; ++i) ctrl[a[i]] = sl * w->p_left[i] + sr * w->p_right[i] - slr * w->p_mixed[i];
    int64_t vibrating = sl + sr > 0;
    if (vibrating != w->vibrating[m]) switch_drive(w, m, vibrating);
}

/* Module m's effective duty (MotorDrive.effective_duties), written where it changed. */
static void apply_module(win_t *w, int64_t m) {
    const double *duty = w->duties + 2 * m, *g = w->gains + 2 * m, *c = w->noise + 2 * m;
    double eff_l = duty[0] * g[0] * c[0], eff_r = duty[1] * g[1] * c[1];
    double *last = w->last + 2 * m;
    if (eff_l == last[0] && eff_r == last[1]) return;
    last[0] = eff_l;
    last[1] = eff_r;
    w->drive_changed = 1;
    write_module(w, m, eff_l, eff_r);
}

static int64_t noise_due(const win_t *w, double t) {
    return w->noise_on && t >= w->next_draw_s - TIME_TOLERANCE_S;
}

/* MotorDrive.apply: this period's noise drawn when due (numpy's standard_normal, clipped
 * at 0), then every module whose effective duty changed written. */
static void apply_all(win_t *w, double t) {
    if (noise_due(w, t)) {
        for (int64_t i = 0; i < 2 * w->n; ++i) {
            double x = 1.0 + w->noise_std * random_standard_normal(w->bitgen);
            w->noise[i] = x > 0.0 ? x : 0.0; /* np.clip(x, 0.0, None) */
        }
        w->next_draw_s =
            (floor((t + TIME_TOLERANCE_S) / w->noise_period_s) + 1.0) * w->noise_period_s;
        w->drew = 1;
    }
    for (int64_t m = 0; m < w->n; ++m) apply_module(w, m);
}

/* World.set_module_duties, then MotorDrive.apply_modules (apply at a noise draw), for the
 * runtime's k updates. */
static void apply_updates(win_t *w, int64_t k, double t) {
    const rt_t *r = w->rt;
    int64_t changed = 0;
    for (int64_t i = 0; i < k; ++i) {
        int64_t m = r->out_m[i];
        double left = (double)r->out_left[i], right = (double)r->out_right[i];
        double *duty = w->duties + 2 * m;
        if (duty[0] == left && duty[1] == right) {
            r->out_m[i] = -1; /* no change: not applied */
            continue;
        }
        duty[0] = left;
        duty[1] = right;
        changed = 1;
    }
    if (!changed) return;
    if (noise_due(w, t)) {
        apply_all(w, t);
        return;
    }
    for (int64_t i = 0; i < k; ++i)
        if (r->out_m[i] >= 0) apply_module(w, r->out_m[i]);
}

/* MotorDrive.step for n physics steps (the planar drive aimed before each); W_HEADING
 * where a hinge lies past the aim's range, else -1. */
static int64_t physics(win_t *w, int64_t n) {
    mjData *d = w->d;
    for (int64_t j = 0; j < n; ++j) {
        if (w->aim) {
            int64_t far = aim_write(w->n, d->qpos, w->yaw_qpos, w->cos0, w->sin0, w->axes,
                                    w->wrap, w->m->wrap_prm);
            if (far >= 0) {
                w->error_module = far;
                return W_HEADING;
            }
        }
        w->mj_step(w->m, d);
    }
    return -1;
}

/* World.step_to(t_s): whole steps, split at the next noise draw, which is applied there. */
static int64_t step_to(win_t *w, double t_s) {
    mjData *d = w->d;
    double t0 = d->time;
    int64_t n = (int64_t)nearbyint((t_s - t0) / w->timestep_s);
    while (n > 0) {
        int64_t chunk = n;
        if (w->noise_on) {
            int64_t to_draw = (int64_t)nearbyint((w->next_draw_s - t0) / w->timestep_s);
            chunk = to_draw < 1 ? 1 : (to_draw < n ? to_draw : n);
        }
        int64_t stop = physics(w, chunk);
        if (stop >= 0) return stop;
        n -= chunk;
        t0 = d->time;
        if (noise_due(w, t0)) apply_all(w, t0);
    }
    return -1;
}

/* CompiledTicks._resolve: the window that ends now, its counters into stats. */
static int64_t window_end(win_t *w) {
    rt_t *r = w->rt;
    rt_channel_t *c = r->chan;
    double t_end = r->slot_end_s;
    int64_t offered = r->n_offers, code, n = w->n;
    if (!offered && !w->chan_busy) { /* nothing on air: the channel has no work */
        w->chan_time_s = t_end;
        code = rt_resolve(r, 0, 0, 0, 0, 0, 0, 0);
    } else {
        const double *xpos = w->d->xpos;
        double *pos = (double *)c->pos;
        for (int64_t m = 0; m < n; ++m) {
            pos[2 * m] = xpos[3 * w->bodies[m]];
            pos[2 * m + 1] = xpos[3 * w->bodies[m] + 1];
        }
        int64_t rows = rt_window_transmit(r, w->chan_time_s);
        if (rows == E_ROOM) return W_ROOM; /* nothing changed: Python grows the list */
        if (rows < 0) return W_KERNEL;
        for (int64_t i = 0; i < rows * n; ++i) { /* numpy's multiply, add and sqrt */
            double re = c->diff[2 * i], im = c->diff[2 * i + 1];
            double d2 = re * re;
            d2 += im * im;
            c->dist[i] = sqrt(d2);
        }
        code = rt_window_resolve(r, rows > 0);
        const int64_t *out = c->out;
        w->stats[S_OFFERED] += offered;
        for (int i = 0; i < O_N_AIR; ++i) w->stats[S_BACKOFFS + i] += out[i];
        w->chan_busy = out[O_BUSY] != 0;
        w->chan_time_s = t_end;
    }
    if (code == RT_INBOX_FULL) return W_INBOX;
    if (code == RT_SLOT_FULL) return W_SLOT_FULL;
    return -1;
}

/* World.check_health's conditions as a flag (1: Python checks, and raises). */
static int64_t unhealthy(const win_t *w) {
    const mjModel *m = w->m;
    const mjData *d = w->d;
    double sum = 0.0;
    for (int i = 0; i < m->nq; ++i) sum += d->qpos[i] * d->qpos[i];
    for (int i = 0; i < m->nv; ++i) sum += d->qvel[i] * d->qvel[i];
    if (!(sum <= 1e300)) return 1; /* NaN, inf, or near overflow */
    if (w->free_joints)
        for (int64_t k = 0; k < w->n; ++k) {
            double z = d->xpos[3 * w->bodies[k] + 2] - w->rest_z_m[k];
            if (!(z <= w->lift_limit_m)) return 1;
        }
    for (int64_t s = 0; s < w->n_springs; ++s)
        if (!(d->ten_length[s] <= w->spring_limit_m)) return 1;
    return 0;
}

/* An mju_error inside mj_step, caught: MuJoCo's own handler would end the process (the
 * Python bindings catch it per call, and turn it into mujoco.FatalError). */
static __thread jmp_buf error_jump;
static __thread char *error_text;
static __thread mjfLogHandler forward_to;

static void on_log(const mjLogMessage *msg) {
    if (msg->level != mjLOG_ERROR) { /* warnings go where they went */
        if (forward_to) forward_to(msg);
        return;
    }
    snprintf(error_text, 512, "%s%s%s", msg->func ? msg->func : "", msg->func ? ": " : "",
             msg->subject);
    longjmp(error_jump, 1);
}

/* Co-simulation steps from the data's time, at most max_steps, until Python must act;
 * why it stopped (W_*). steps counts the steps it finished. */
static int64_t run_steps(win_t *w, int64_t max_steps) {
    rt_t *r = w->rt;
    for (;;) {
        double t = w->d->time;
        /* the caller sampled before this call: as in Python, a step follows each sample */
        if (w->steps && t >= w->sample_at_s) return W_SAMPLE;
        if (w->steps >= max_steps) return W_BUDGET;
        int64_t k;
        while ((k = rt_step(r, t)) < 0) {
            if (k == -2) return W_CRASHED; /* a C program crashed: Python raises */
            int64_t stop = window_end(w);
            if (stop >= 0) return stop;
        }
        w->runtime_time_s = t;
        if (k) apply_updates(w, k, t);
        double t_next = t + w->cosim_step_s;
        int64_t stop = step_to(w, t_next);
        if (stop >= 0) return stop;
        w->steps += 1;
        if ((t_next >= r->slot_end_s || t_next >= w->sample_at_s) && unhealthy(w)) return W_HEALTH;
    }
}

/* run_steps with MuJoCo's errors caught (W_MUJOCO, the words in mujoco_error). */
WIN_API int64_t win_run(win_t *w, int64_t max_steps) {
    w->steps = 0;
    w->mujoco_error[0] = 0;
    error_text = w->mujoco_error;
    forward_to = w->set_log_handler(on_log);
    volatile int64_t code = W_MUJOCO;
    if (setjmp(error_jump) == 0) code = run_steps(w, max_steps);
    w->set_log_handler(forward_to);
    return code;
}

/* sizeof(win_t) and sizeof(rt_t), which twin/compiled_window.py checks against its
 * ctypes mirrors when it loads this library. */
WIN_API int64_t win_struct_sizes(int64_t which) {
    return which == 0 ? (int64_t)sizeof(win_t) : (int64_t)sizeof(rt_t);
}

/* A step that only advances the time: bench/twin_overhead.py --no-physics puts it in
 * place of mj_step, to time the twin's own work (the modules stand still). */
WIN_API void win_time_only_step(const mjModel *m, mjData *d) { d->time += m->opt.timestep; }
