/*
 * gradient_hops.c: a hop-count gradient from the module whose kilo_uid is 0.
 *
 * The module with ID 0 holds 0; every other module holds one more than the lowest
 * value it has heard from a near neighbour (estimate_distance under NEIGHBOUR_MM),
 * so that on a lattice each module's value is its number of lattice steps from the
 * seed (in a lattice of 7.1 cm springs every module is heard from 15 cm, so without
 * the cut-off every value would be 1). Values only go down (a module never forgets),
 * as in the classic kilolib gradient. Each change is printed to the module's log
 * ("hops N") and shown on its LED (0 white, 1 red, 2 green, 3 blue, more magenta).
 * The twin numbers modules from 1: give the seed its ID in the scenario,
 *     [lattice]
 *     first_id = 0
 *     kilotwin run my_scenario.toml --program examples/kilobot/gradient_hops.c
 */
#include <kilolib.h>
#include <debug.h>

#ifndef NEIGHBOUR_MM
#define NEIGHBOUR_MM 85 /* between the 4-neighbours' 71 mm and the diagonals' 100 mm */
#endif
#define SEED_ID 0
#define NONE 255

static message_t out;
static uint8_t hops = NONE;

static void show(void) {
    static const uint8_t colours[] = {RGB(1, 1, 1), RGB(1, 0, 0), RGB(0, 1, 0), RGB(0, 0, 1)};
    set_color(hops < 4 ? colours[hops] : RGB(1, 0, 1));
    printf("hops %u\n", hops);
    out.type = NORMAL;
    out.data[0] = hops;
    out.crc = message_crc(&out);
}

static void rx(message_t *msg, distance_measurement_t *d) {
    if (msg->type != NORMAL || estimate_distance(d) >= NEIGHBOUR_MM) return;
    if (msg->data[0] != NONE && msg->data[0] + 1 < hops) {
        hops = msg->data[0] + 1;
        show();
    }
}

static message_t *tx(void) { return hops == NONE ? NULL : &out; }

void setup(void) {
    if (kilo_uid == SEED_ID) {
        hops = 0;
        show();
    }
}

void loop(void) {}

int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_start(setup, loop);
    return 0;
}
