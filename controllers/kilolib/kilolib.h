/*
 * kilolib.h for kilotwin: the Kilobot programming interface, run inside the twin.
 *
 * A Kilobot program written against kilolib compiles against this header
 * unchanged and runs in every module of a kilotwin lattice (docs/kilolib.md).
 * The names, types and values follow kilolib's public interface; what each
 * call does in the twin is written beside it.
 */
#ifndef KILOTWIN_KILOLIB_H
#define KILOTWIN_KILOLIB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* LED colour: each channel 0..3 (two bits each), as set_color() takes it. */
#define RGB(r, g, b) ((uint8_t)(((r) & 3) | (((g) & 3) << 2) | (((b) & 3) << 4)))

/* kilolib's rounded tick rate. The twin's ticks come every 32.8 ms (30.49 Hz),
 * as the robot's timer 0 does; programs that count ticks see real time as a
 * Kilobot does. */
#define TICKS_PER_SEC 31

/* Message types below BOOT reach the program's receive callback. ARK is the
 * twin's type for overhead (ARK) messages: layout in docs/kilolib.md. */
typedef enum {
    NORMAL = 0,
    GPS = 1,
    ARK = 0x7e,
    BOOT = 0x80,
    BOOTPGM_PAGE,
    BOOTPGM_SIZE,
    RESET,
    SLEEP,
    WAKEUP,
    CHARGE,
    VOLTAGE,
    RUN,
    READUID,
    CALIB
} message_type_t;

/* One IR message: 9 payload bytes, its type and its checksum. */
typedef struct {
    uint8_t data[9];
    uint8_t type;
    uint16_t crc;
} message_t;

/* A reception's signal strength: the 10-bit readings of the IR receiver at its high and
 * low gain, as kilolib's. The twin makes them from the channel's distance estimate with
 * its calibration table (kilo_irhigh, kilo_irlow), so that estimate_distance gives that
 * estimate back (docs/kilolib.md). */
typedef struct {
    int16_t low_gain;
    int16_t high_gain;
} distance_measurement_t;

typedef void (*message_rx_t)(message_t *msg, distance_measurement_t *dist);
typedef message_t *(*message_tx_t)(void);
typedef void (*message_tx_success_t)(void);

/* Ticks since the program started (one every 32.8 ms of the module's clock). */
extern volatile uint32_t kilo_ticks;
/* kilolib's transmit period in timer counts (255 a tick): a message is offered at the
 * first tick whose count since the last one went on air passes it, the 16th for kilolib's
 * 3906 (0.525 s). A program may write it (read at each send); left at 3906 the runtime's
 * FirmwareParams.tx_period_ticks holds. */
extern volatile uint16_t kilo_tx_period;
/* This module's ID: its lattice position 1..rows*cols (or the scenario's IDs). */
extern uint16_t kilo_uid;
/* The module's calibrated PWM duties (the robot keeps them in EEPROM). */
extern uint8_t kilo_turn_left;
extern uint8_t kilo_turn_right;
extern uint8_t kilo_straight_left;
extern uint8_t kilo_straight_right;

/* Callbacks the program may set (kilo_init installs ones that do nothing). */
extern message_rx_t kilo_message_rx;
extern message_tx_t kilo_message_tx;
extern message_tx_success_t kilo_message_tx_success;

/* The checksum a message must carry: set msg.crc = message_crc(&msg) after
 * filling data and type. A message with a wrong crc is not sent. */
uint16_t message_crc(const message_t *msg);

/* Distance in mm to the sender of a received message (33 mm: touching), from the two
 * readings and the calibration table, as kilolib computes it. */
uint8_t estimate_distance(const distance_measurement_t *d);
/* The calibration table: readings at 0, 0.5, ..., 6.5 cm beyond contact (kilolib's). */
extern uint16_t kilo_irhigh[14];
extern uint16_t kilo_irlow[14];

/* Wait ms milliseconds of the module's clock. The rest of the twin goes on
 * meanwhile (callbacks still run, kilo_ticks counts on); inside a callback it returns
 * at once. */
void delay(uint16_t ms);
/* The same in microseconds (util/delay.h's _delay_us and _delay_ms come here). */
void kt_delay_us(uint64_t us);

/* Random byte from the module's own seeded stream (hardware noise on the robot). */
uint8_t rand_hard(void);
/* Software pseudo-random byte, kilolib's generator (seed 0xaa in every module);
 * rand_seed() sets its seed. */
uint8_t rand_soft(void);
void rand_seed(uint8_t seed);

/* Sensors the twin does not model return fixed readings: docs/kilolib.md. */
int16_t get_ambientlight(void);
int16_t get_voltage(void);
int16_t get_temperature(void);

/* PWM duties 0..255 of the left and right vibration motors, from this tick on. */
void set_motors(uint8_t left, uint8_t right);
/* Both motors at 255 for 15 ms, then the duties of the next set_motors call. */
void spinup_motors(void);
/* LED colour, built with RGB(r, g, b). */
void set_color(uint8_t color);

/* Start of every program: the twin has set up the module before main runs. */
void kilo_init(void);
/* Runs setup once, then loop over and over; never returns. */
void kilo_start(void (*setup)(void), void (*loop)(void));

/* printf from a program goes to the module's log (program_log/ in the run folder). */
int kt_printf(const char *format, ...) __attribute__((format(printf, 1, 2)));

#ifdef __cplusplus
}
#endif

#endif /* KILOTWIN_KILOLIB_H */
