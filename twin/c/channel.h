/*
 * channel.h: what twin/c/channel.c shares with twin/c/runtime.c (which is compiled
 * together with it): numpy's bit generator, the kernel's enums and its three calls.
 */
#ifndef KILOTWIN_CHANNEL_H
#define KILOTWIN_CHANNEL_H
#include <stdint.h>

/* numpy/random/bitgen.h */
typedef struct {
    void *state;
    uint64_t (*next_uint64)(void *st);
    uint32_t (*next_uint32)(void *st);
    double (*next_double)(void *st);
    uint64_t (*next_raw)(void *st);
} bitgen_t;

/* The window's parameters, in this order (a double array). */
enum { P_DUR, P_BLIND, P_BACKOFF, P_LOSS };
/* What ch_transmit and ch_resolve write to out[]: counters to add to ChannelStats, sizes. */
enum {
    O_BACKOFFS, O_SENT, O_REACHED, O_COLLIDED, O_LOST, O_DELIVERED, /* counters */
    O_N_AIR, O_N_READY, O_N_KEPT, O_BUSY, O_SIZE
};
/* Errors of ch_transmit, before anything changed. */
enum { E_RANGE = -1, E_TIME = -2, E_TWICE = -3, E_ROOM = -4 };

/* An attempt to send: time, sequence number (offer order), sender. */
typedef struct {
    double t;
    int64_t seq, s;
} ch_event_t;

int64_t ch_transmit(void *buf, double t0, double t_end, const double *par,
                    const int64_t *senders, const double *starts, int64_t k, const double *pos,
                    const double *range_m, bitgen_t *bitgen, ch_event_t *events, int64_t *sent_s,
                    double *sent_t, int64_t *air_s, int64_t *out);
void ch_resolve(void *buf, double t_end, const double *par, const double *dist,
                const double *range_m, bitgen_t *bitgen, int64_t *ready_list, int64_t *reached,
                int64_t *kept_s, int64_t *kept_r, double *kept_dist_m, double *kept_t,
                int64_t *out);
void ch_estimates(int64_t n, int64_t n_kept, const int64_t *kept_s, const int64_t *kept_r,
                  const double *kept_dist_m, const double *z, const double *bias,
                  const double *gain, const double *par, int64_t *estimate_mm);
#endif
