/*
 * sync_flash.c: modules that flash at random times come to flash together.
 *
 * Each module flashes its LED white for one tick every PERIOD ticks (about 1.6 s)
 * and tells its neighbours, in every message, how many ticks ago it last flashed.
 * From each message it hears it works out how far ahead of it (or behind) that
 * neighbour is, a value in (-PERIOD / 2, PERIOD / 2]; at its next flash it moves its
 * following flash earlier by half the mean of those differences (a neighbour ahead
 * pulls it forward, one behind holds it back), so the lattice's flashes pull together.
 * The start is random: a module first waits rand_hard() % PERIOD ticks. Each flash is
 * printed to the module's log ("flash TICK"), kilo_ticks at the flash.
 *     kilotwin run straight --size 5x5 --duration 60 --program examples/kilobot/sync_flash.c
 */
#include <kilolib.h>
#include <debug.h>

#ifndef PERIOD
#define PERIOD 50 /* ticks, 1.64 s */
#endif

static message_t out;
static int32_t last_flash;      /* tick of the last flash (before the first: one period before it) */
static int32_t next_flash;      /* tick of the next flash */
static int32_t ahead_sum;       /* neighbours' leads since the last flash, in ticks */
static int16_t ahead_count;

static int32_t since_flash(void) { return (int32_t)kilo_ticks - last_flash; }

static void rx(message_t *msg, distance_measurement_t *d) {
    if (msg->type != NORMAL) return;
    int32_t ahead = (int32_t)msg->data[0] - since_flash(); /* > 0: it flashed before me */
    while (ahead > PERIOD / 2) ahead -= PERIOD;
    while (ahead <= -PERIOD / 2) ahead += PERIOD;
    ahead_sum += ahead;
    ahead_count++;
}

static message_t *tx(void) {
    int32_t since = since_flash();
    out.type = NORMAL;
    out.data[0] = (uint8_t)(since < 0 ? 0 : since > 255 ? 255 : since);
    out.crc = message_crc(&out);
    return &out;
}

void setup(void) {
    next_flash = (int32_t)kilo_ticks + rand_hard() % PERIOD;
    last_flash = next_flash - PERIOD;
}

void loop(void) {
    int32_t now = (int32_t)kilo_ticks;
    if (now >= next_flash) {
        int32_t shift = ahead_count ? ahead_sum / (2 * ahead_count) : 0;
        last_flash = now;
        next_flash = now + PERIOD - shift;
        ahead_sum = 0;
        ahead_count = 0;
        set_color(RGB(3, 3, 3));
        printf("flash %ld\n", (long)now);
    } else if (now == last_flash + 1) {
        set_color(RGB(0, 0, 0));
    }
}

int main(void) {
    kilo_init();
    kilo_message_rx = rx;
    kilo_message_tx = tx;
    kilo_start(setup, loop);
    return 0;
}
