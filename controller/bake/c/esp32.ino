/* puppetrig baked show player for an ESP32: the hardware layer on UART2 (GPIO 16 RX, GPIO 17 TX) with a
 * half-duplex direction pin, written by `puppetrig bake --target esp32`.
 *
 * Board: Arduino IDE, the "esp32" core by Espressif (Boards Manager), board "ESP32 Dev Module"; no other
 * library. Wiring to the servos' TTL bus (one wire, 5 V logic on X-series TTL servos, 3.3 V on the ESP32):
 * a 74LVC2G241 / 74HC126-style tri-state buffer, or an RS-485 transceiver (MAX3485) for RS-485 servos:
 *   GPIO 17 (TX) -> buffer A in, enabled while DIR is HIGH -> DATA
 *   DATA -> buffer B in (enabled while DIR is LOW), level-shifted to 3.3 V -> GPIO 16 (RX)
 *   GPIO PR_DIR_PIN -> the buffers' enables (HIGH: transmit), and a common ground with the servo supply.
 * Inputs: the trigger pin (--trigger pin:N) and PR_STOP_PIN, each a button to ground; 'g' / 's' over USB serial.
 */
#include <Arduino.h>
#include "player.h"

#define DXL_SERIAL Serial2
#define DXL_RX_PIN 16
#define DXL_TX_PIN 17
#ifndef PR_DIR_PIN
#define PR_DIR_PIN 4            /* the half-duplex direction pin: HIGH transmits */
#endif
#ifndef PR_STOP_PIN
#define PR_STOP_PIN -1          /* a stop button to ground on this pin, or -1 for none */
#endif
#define REPLY_TIMEOUT_US 10000u

static pr_player player;        /* static: the core allocates nothing */
static pr_hal hal;

static uint32_t hal_now_us(void *ctx) { (void)ctx; return (uint32_t)micros(); }

static int hal_write(void *ctx, const uint8_t *data, size_t n) {
    (void)ctx;
    DXL_SERIAL.write(data, n);
    DXL_SERIAL.flush();         /* every byte out of the UART before the direction pin turns the bus round */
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
    digitalWrite(PR_DIR_PIN, transmit ? HIGH : LOW);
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
    pinMode(PR_DIR_PIN, OUTPUT);
    digitalWrite(PR_DIR_PIN, LOW);
    if (pr_baked_show.trigger == PR_TRIGGER_PIN) pinMode(pr_baked_show.trigger_pin, INPUT_PULLUP);
    if (PR_STOP_PIN >= 0) pinMode(PR_STOP_PIN, INPUT_PULLUP);
    DXL_SERIAL.begin(pr_baked_show.baud, SERIAL_8N1, DXL_RX_PIN, DXL_TX_PIN);
    delay(500);                             /* the servos boot with the supply */
    hal.ctx = NULL;
    hal.now_us = hal_now_us;
    hal.write = hal_write;
    hal.read = hal_read;
    hal.direction = hal_direction;
    hal.input = hal_input;
    hal.wait_until_us = NULL;               /* busy-wait: nothing else runs on this core */
    hal.event = hal_event;
}

void loop() {
    pr_error err = pr_begin(&player, &pr_baked_show, &hal, REPLY_TIMEOUT_US, 0);
    if (err == PR_OK) err = pr_run(&player);
    Serial.print("stopped: ");
    Serial.println((int)err);
    for (;;) delay(1000);                   /* done (on_stop applied); reset the board to play again */
}
