/*
 * speaker_listener.c: the module with ID SPEAKER_ID speaks, every other module listens.
 *
 * The speaker sends a message of its own type (SPEECH, a value below kilolib's system
 * types) carrying a count it raises after each message that went on air
 * (kilo_message_tx_success), and blinks blue as it sends. A listener takes only SPEECH
 * messages, shows green while it hears them (red once a second has passed without one),
 * and logs "heard COUNT DISTANCE_MM" for each. One program for both roles, chosen by
 * kilo_uid: give the speaker its ID in the scenario ([lattice] first_id = 0).
 *     kilotwin run my_scenario.toml --program examples/kilobot/speaker_listener.c
 */
#include <kilolib.h>
#include <debug.h>

#ifndef SPEAKER_ID
#define SPEAKER_ID 0
#endif
#define SPEECH 0x21 /* a program's own message type: it travels with the data */

static message_t out;
static uint16_t count;
static uint32_t last_heard;
static uint8_t heard_any;

static void rx(message_t *msg, distance_measurement_t *d) {
    if (msg->type != SPEECH) return;
    printf("heard %u %u\n", msg->data[0] | msg->data[1] << 8, estimate_distance(d));
    last_heard = kilo_ticks;
    heard_any = 1;
}

static message_t *tx(void) {
    if (kilo_uid != SPEAKER_ID) return NULL;
    out.type = SPEECH;
    out.data[0] = count & 0xff;
    out.data[1] = count >> 8;
    out.crc = message_crc(&out);
    return &out;
}

static void sent(void) {
    count++;
    set_color(RGB(0, 0, 1));
}

void setup(void) {}

void loop(void) {
    if (kilo_uid == SPEAKER_ID) {
        delay(100);
        set_color(RGB(0, 0, 0));
    } else {
        uint8_t hearing = heard_any && kilo_ticks - last_heard < TICKS_PER_SEC;
        set_color(hearing ? RGB(0, 1, 0) : RGB(1, 0, 0));
    }
}

int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_message_tx_success = sent;
    kilo_start(setup, loop);
    return 0;
}
