/* Just enough of the Arduino API (OpenCR and ESP32 cores) for the baked sketches to compile and link on the
 * host: every call the sketches make, with the cores' signatures, doing nothing. Not a board: it checks that the
 * sketches are valid C++ against that API and link with the C core (extern "C"), nothing about timing or pins. */
#ifndef PUPPETRIG_ARDUINO_STUB_H
#define PUPPETRIG_ARDUINO_STUB_H

#include <stddef.h>
#include <stdint.h>

#define HIGH 1
#define LOW 0
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2
#define SERIAL_8N1 0x800001c
#define BDPIN_DXL_PWR_EN 31     /* OpenCR variant.h */
#define BDPIN_DXL_DIR 84

static inline unsigned long micros(void) { return 0; }
static inline void delay(unsigned long ms) { (void)ms; }
static inline void pinMode(uint8_t pin, uint8_t mode) { (void)pin; (void)mode; }
static inline void digitalWrite(uint8_t pin, uint8_t value) { (void)pin; (void)value; }
static inline int digitalRead(uint8_t pin) { (void)pin; return HIGH; }

class HardwareSerial {
public:
    void begin(unsigned long baud) { (void)baud; }
    void begin(unsigned long baud, uint32_t config, int8_t rx, int8_t tx) { (void)baud; (void)config; (void)rx; (void)tx; }
    int available() { return 0; }
    int read() { return -1; }
    size_t write(const uint8_t *data, size_t n) { (void)data; return n; }
    void flush() {}
    size_t print(const char *text) { (void)text; return 0; }
    size_t print(char c) { (void)c; return 1; }
    size_t println(long value) { (void)value; return 0; }
    size_t println(int value) { (void)value; return 0; }
};

extern HardwareSerial Serial, Serial2, Serial3;  /* defined in main.cpp, as a core defines them */

#endif
