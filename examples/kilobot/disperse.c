/*
 * disperse.c: a swarm that spreads out until no module hears a neighbour nearby.
 *
 * Every module broadcasts; one that heard a module closer than NEAR_MM in the last
 * second walks away from the crowd: it turns for a random time (left or right, as
 * rand_soft says) and then drives straight, and stops as soon as a second passes in
 * which nobody was that close. Red while moving, green when settled. Each second the
 * module logs the nearest distance it heard ("near N", 255: nobody).
 * For free modules (no springs):
 *     [lattice]
 *     rows = 3
 *     cols = 3
 *     links = "none"
 *     [start]
 *     spacing_m = 0.05
 *     kilotwin run my_scenario.toml --program examples/kilobot/disperse.c
 */
#include <kilolib.h>
#include <debug.h>

#ifndef NEAR_MM
#define NEAR_MM 90 /* farther than this from every neighbour: settled */
#endif
#define SECOND 31 /* kilo_ticks */

static message_t out;
static uint8_t nearest = 255; /* the nearest distance heard in this second, mm */
static uint32_t second_end;
static uint32_t turn_end;

static void rx(message_t *msg, distance_measurement_t *d) {
    (void)msg;
    uint8_t mm = (uint8_t)estimate_distance(d);
    if (mm < nearest) nearest = mm;
}

static message_t *tx(void) { return &out; }

void setup(void) {
    out.type = NORMAL;
    out.data[0] = (uint8_t)kilo_uid;
    out.crc = message_crc(&out);
    second_end = kilo_ticks + SECOND;
    set_color(RGB(0, 1, 0));
}

void loop(void) {
    if (kilo_ticks < second_end) {
        if (kilo_ticks == turn_end) { /* the turn is over: straight on */
            set_motors(kilo_straight_left, kilo_straight_right);
        }
        return;
    }
    printf("near %u\n", nearest);
    second_end = kilo_ticks + SECOND;
    if (nearest < NEAR_MM) { /* crowded: a new random turn, then straight */
        uint8_t r = rand_soft();
        spinup_motors();
        if (r & 1)
            set_motors(kilo_turn_left, 0);
        else
            set_motors(0, kilo_turn_right);
        turn_end = kilo_ticks + 5 + (r >> 4); /* 5..20 ticks of turning */
        set_color(RGB(1, 0, 0));
    } else {
        set_motors(0, 0);
        set_color(RGB(0, 1, 0));
    }
    nearest = 255;
}

int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_start(setup, loop);
    return 0;
}
