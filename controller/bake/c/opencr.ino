/* puppetrig baked show player for the ROBOTIS OpenCR 1.0: the hardware layer on its DXL port (Serial3, the
 * board's own half-duplex buffer switched by BDPIN_DXL_DIR), written by `puppetrig bake --target opencr`.
 *
 * Board: Arduino IDE, Boards Manager URL
 *   https://raw.githubusercontent.com/ROBOTIS-GIT/OpenCR/master/arduino/opencr_release/package_opencr_index.json
 * board "OpenCR", no other library (the player speaks Protocol 2.0 itself). Servos on any of the TTL / RS-485
 * DXL connectors, the board powered from 12 V (the DXL ports take their power from it).
 * Inputs: the trigger pin (--trigger pin:N) and PR_STOP_PIN, each a button to ground; 'g' / 's' over USB serial.
 */
#include <Arduino.h>
#include "player.h"

#define DXL_SERIAL Serial3
#ifndef PR_STOP_PIN
#define PR_STOP_PIN -1          /* a stop button to ground on this pin, or -1 for none */
#endif
#define REPLY_TIMEOUT_US 10000u

static pr_player player;        /* static: the core allocates nothing */
static pr_hal hal;

static uint32_t hal_now_us(void *ctx) { (void)ctx; return micros(); }

static int hal_write(void *ctx, const uint8_t *data, size_t n) {
    (void)ctx;
    DXL_SERIAL.write(data, n);
    DXL_SERIAL.flush();         /* every byte out before the direction pin turns the bus round */
    return (int)n;
}

static int hal_read(void *ctx, uint8_t *data, size_t cap) {
    size_t k = 0;
    (void)ctx;
    while (k < cap && DXL_SERIAL.available() > 0) data[k++] = (uint8_t)DXL_SERIAL.read();
    return (int)k;
}

static void hal_direction(void *ctx, int transmit) {
    (void)ctx;
    digitalWrite(BDPIN_DXL_DIR, transmit ? HIGH : LOW);
}

static int hal_input(void *ctx) {
    int bits = 0;
    (void)ctx;
    while (Serial.available() > 0) {
        int c = Serial.read();
        if (c == 'g') bits |= PR_INPUT_GO;
        if (c == 's') bits |= PR_INPUT_STOP;
    }
    if (pr_baked_show.trigger == PR_TRIGGER_PIN && digitalRead(pr_baked_show.trigger_pin) == LOW) bits |= PR_INPUT_GO;
    if (PR_STOP_PIN >= 0 && digitalRead(PR_STOP_PIN) == LOW) bits |= PR_INPUT_STOP;
    return bits;
}

static void hal_event(void *ctx, pr_event event, int32_t value) {
    static const char *const names[] = {"ready", "soft start", "show", "show end", "brake", "on_stop", "fault", "late"};
    (void)ctx;
    Serial.print(names[event]);
    Serial.print(' ');
    Serial.println((long)value);
}

void setup() {
    Serial.begin(115200);
    pinMode(BDPIN_DXL_PWR_EN, OUTPUT);
    digitalWrite(BDPIN_DXL_PWR_EN, HIGH);   /* the DXL ports' power switch */
    pinMode(BDPIN_DXL_DIR, OUTPUT);
    digitalWrite(BDPIN_DXL_DIR, LOW);
    if (pr_baked_show.trigger == PR_TRIGGER_PIN) pinMode(pr_baked_show.trigger_pin, INPUT_PULLUP);
    if (PR_STOP_PIN >= 0) pinMode(PR_STOP_PIN, INPUT_PULLUP);
    DXL_SERIAL.begin(pr_baked_show.baud);
    delay(500);                             /* the servos boot after the power switch */
    hal.ctx = NULL;
    hal.now_us = hal_now_us;
    hal.write = hal_write;
    hal.read = hal_read;
    hal.direction = hal_direction;
    hal.input = hal_input;
    hal.wait_until_us = NULL;               /* busy-wait: nothing else runs */
    hal.event = hal_event;
}

void loop() {
    pr_error err = pr_begin(&player, &pr_baked_show, &hal, REPLY_TIMEOUT_US, 0);
    if (err == PR_OK) err = pr_run(&player);
    Serial.print("stopped: ");
    Serial.println((int)err);
    for (;;) delay(1000);                   /* done (on_stop applied); reset the board to play again */
}
