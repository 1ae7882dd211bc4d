/*
 * util/delay.h for kilotwin: _delay_ms and _delay_us wait on the module's clock, as
 * delay() does. On the robot they spin the CPU while the timer interrupt goes on
 * counting kilo_ticks, which is what delay() does in the twin (kilolib's own delay()
 * is a loop of _delay_ms(1)).
 */
#ifndef KILOTWIN_UTIL_DELAY_H
#define KILOTWIN_UTIL_DELAY_H

#include "../kilolib.h"

#define _delay_ms(ms) kt_delay_us((uint64_t)((double)(ms) * 1000.0))
#define _delay_us(us) kt_delay_us((uint64_t)(double)(us))

#endif /* KILOTWIN_UTIL_DELAY_H */
