/*
 * avr/io.h for kilotwin: a program may include it (most Kilobot programs do, for the
 * debug serial line or out of habit) and compile. The ATmega328P's registers are not
 * here: a program that reads or writes them (PORTB, OCR2A, ADCW, ...) does not compile,
 * and names the register (docs/kilolib.md, "The AVR headers").
 */
#ifndef KILOTWIN_AVR_IO_H
#define KILOTWIN_AVR_IO_H

#include <stdint.h>

#ifndef _BV
#define _BV(bit) (1u << (bit))
#endif

#endif /* KILOTWIN_AVR_IO_H */
