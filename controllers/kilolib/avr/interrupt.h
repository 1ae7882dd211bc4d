/*
 * avr/interrupt.h for kilotwin: cli() and sei() do nothing. The twin's callbacks run
 * between the program's own runs, never inside them, so there is nothing to mask. ISR()
 * is not here: the twin has no interrupt vectors, and a program that defines its own
 * interrupt handler does not compile (rather than compile and never run it).
 */
#ifndef KILOTWIN_AVR_INTERRUPT_H
#define KILOTWIN_AVR_INTERRUPT_H

#include "io.h"

#define cli() ((void)0)
#define sei() ((void)0)

#endif /* KILOTWIN_AVR_INTERRUPT_H */
