/* The host's stand-in for an Arduino core's main: its serial ports, and setup() once (loop() would play forever). */
#include "Arduino.h"

HardwareSerial Serial, Serial2, Serial3;
void setup();
void loop();

int main() {
    setup();
    return 0;
}
