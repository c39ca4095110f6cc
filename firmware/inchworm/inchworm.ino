// Seeeduino XIAO (SAMD21) sketch for the SMA inchworm: glue between the Arduino core and the
// portable firmware in ../core (copied next to this file by `make sketch`, see README.md).
// All logic, timing and safety live in BoardCore; this file only maps pins and the clock.
#include <Arduino.h>

#include "board.h"

namespace {
// H-bridge inputs (one half-bridge per SMA coil) and the sync LEDs; see README.md.
constexpr int kPwmPin[2] = {2, 3};   // D2 -> IN1 (left SMA), D3 -> IN3 (right SMA)
constexpr int kLedPin[2] = {8, 9};   // D8 left LED, D9 right LED (through 330 ohm)

struct XiaoHal : iw::Hal {
  void set_duty(int side, uint16_t permille) override {
    // 10-bit PWM on TCC pins at the core's analogWrite carrier frequency (not verified on
    // hardware here); the duty itself is recomputed every 1 ms by BoardCore::tick
    analogWrite(kPwmPin[side], (uint32_t(permille) * 1023u + 500u) / 1000u);
  }
  void set_led(int led, bool on) override { digitalWrite(kLedPin[led], on ? HIGH : LOW); }
  void write(const uint8_t* data, size_t len) override { SerialUSB.write(data, len); }
};

XiaoHal hal;
iw::BoardCore board(hal, 0x5844);  // board id: "XD"
uint32_t last_tick_us = 0;
}  // namespace

void setup() {
  for (int s = 0; s < 2; ++s) {
    pinMode(kPwmPin[s], OUTPUT);
    digitalWrite(kPwmPin[s], LOW);  // coils off before anything else
    pinMode(kLedPin[s], OUTPUT);
    digitalWrite(kLedPin[s], LOW);
  }
  analogWriteResolution(10);
  SerialUSB.begin(115200);  // native USB: the baud rate is ignored
  board.begin(micros());
}

void loop() {
  while (SerialUSB.available() > 0) board.on_byte(uint8_t(SerialUSB.read()), micros());
  uint32_t now = micros();
  if (now - last_tick_us >= 1000u) {  // 1 kHz supervisor and waveform update
    last_tick_us = now;
    board.tick(now);
  }
}
