/*
 * move_to_light.c: a module zigzags up the light gradient to the lamp.
 *
 * It turns on one motor (left, or right) and reads get_ambientlight() every
 * SAMPLE_MS; when a reading is lower than the one before, it switches to the other
 * motor. Turning one way while the light grows and the other way once it falls, it
 * makes its way up the gradient (LED: yellow turning left, cyan turning right; each
 * switch printed to the log, "switch LIGHT"). Needs a lamp in the scenario:
 *     [[lights]]
 *     xy_m = [0.8, 1.0]
 */
#include <kilolib.h>
#include <debug.h>

#ifndef SAMPLE_MS
#define SAMPLE_MS 500
#endif

static int16_t last_light;
static uint8_t turning_left = 1;

static void turn(void) {
    spinup_motors();
    if (turning_left) {
        set_motors(kilo_turn_left, 0);
        set_color(RGB(1, 1, 0));
    } else {
        set_motors(0, kilo_turn_right);
        set_color(RGB(0, 1, 1));
    }
}

void setup(void) {
    last_light = get_ambientlight();
    turn();
}

void loop(void) {
    delay(SAMPLE_MS);
    int16_t light = get_ambientlight();
    if (light < last_light) {
        turning_left = !turning_left;
        printf("switch %d\n", light);
        turn();
    }
    last_light = light;
}

int main(void) {
    kilo_init();
    kilo_start(setup, loop);
    return 0;
}
