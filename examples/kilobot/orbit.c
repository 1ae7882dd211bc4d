/*
 * orbit.c: a planet circles a star at ORBIT_MM, as in the classic kilolib orbit demo.
 *
 * The module whose kilo_uid is 0 is the star: it stands still and broadcasts. Every
 * other module is a planet: it keeps the star on its left, turning right when closer
 * than ORBIT_MM - BAND_MM, left when farther than ORBIT_MM + BAND_MM, and driving
 * straight in between, so it goes round the star counter-clockwise. The planet logs
 * each distance it hears ("d N", mm). Yellow star, blue planets.
 *     [lattice]
 *     rows = 1
 *     cols = 2
 *     links = "none"
 *     first_id = 0
 *     [start]
 *     positions_m = [[1.0, 1.0], [1.06, 1.0]]
 *     headings_deg = [0.0, 90.0]
 */
#include <kilolib.h>
#include <debug.h>

#ifndef ORBIT_MM
#define ORBIT_MM 60
#endif
#ifndef BAND_MM
#define BAND_MM 5
#endif
#define STAR_ID 0
#define LOST_TICKS 64 /* no word from the star for 2 s: stop */

enum { STOPPED, STRAIGHT, LEFT, RIGHT };

static message_t out;
static uint8_t motion = STOPPED;
static uint8_t distance_mm = 0; /* the star's last estimate; 0: not heard yet */
static uint32_t heard_at;

static void drive(uint8_t next) {
    if (next == motion) return;
    if (motion == STOPPED) spinup_motors();
    motion = next;
    if (next == STRAIGHT) set_motors(kilo_straight_left, kilo_straight_right);
    else if (next == LEFT) set_motors(kilo_turn_left, 0);
    else if (next == RIGHT) set_motors(0, kilo_turn_right);
    else set_motors(0, 0);
}

static void rx(message_t *msg, distance_measurement_t *d) {
    if (msg->type != NORMAL || msg->data[0] != 1) return; /* only the star's word */
    distance_mm = (uint8_t)estimate_distance(d);
    heard_at = kilo_ticks;
    printf("d %u\n", distance_mm);
}

static message_t *tx(void) { return kilo_uid == STAR_ID ? &out : NULL; }

void setup(void) {
    out.type = NORMAL;
    out.data[0] = 1; /* "I am the star" */
    out.crc = message_crc(&out);
    set_color(kilo_uid == STAR_ID ? RGB(1, 1, 0) : RGB(0, 0, 1));
}

void loop(void) {
    if (kilo_uid == STAR_ID) return;
    if (distance_mm == 0 || kilo_ticks - heard_at > LOST_TICKS) {
        drive(STOPPED);
    } else if (distance_mm < ORBIT_MM - BAND_MM) {
        drive(RIGHT);
    } else if (distance_mm > ORBIT_MM + BAND_MM) {
        drive(LEFT);
    } else {
        drive(STRAIGHT);
    }
}

int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_start(setup, loop);
    return 0;
}
