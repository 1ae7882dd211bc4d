/*
 * avr/pgmspace.h for kilotwin: tables a program keeps in flash (PROGMEM) are ordinary
 * constants here, read with the same pgm_read_* names.
 */
#ifndef KILOTWIN_AVR_PGMSPACE_H
#define KILOTWIN_AVR_PGMSPACE_H

#include <stdint.h>
#include <string.h>

#define PROGMEM
#define PSTR(s) (s)
#define pgm_read_byte(address) (*(const uint8_t *)(address))
#define pgm_read_word(address) (*(const uint16_t *)(address))
#define pgm_read_dword(address) (*(const uint32_t *)(address))
#define pgm_read_float(address) (*(const float *)(address))
#define memcpy_P memcpy
#define strcpy_P strcpy
#define strlen_P strlen

#endif /* KILOTWIN_AVR_PGMSPACE_H */
