/*
 * header_duty/prog.c: drive straight at a fraction DUTY of the calibrated duties, the
 * fraction set in a header of the program's own folder (speed.h), guarded so that
 * `--define DUTY=0.7` wins over it. A program of a .c file and a header travels whole:
 *     kilotwin run straight --size 2x2 --program examples/kilobot/header_duty/prog.c
 *     kilotwin run straight --size 2x2 --program examples/kilobot/header_duty/prog.c --define DUTY=0.7
 */
#include <kilolib.h>
#include "speed.h"
void setup(void) {
    spinup_motors();
    set_motors((uint8_t)(kilo_straight_left * DUTY), (uint8_t)(kilo_straight_right * DUTY));
}
void loop(void) { delay(1000); }
int main(void) { kilo_init(); kilo_start(setup, loop); return 0; }
