// Seeeduino XIAO (SAMD21) sketch for the SMA inchworm: glue between the Arduino core and the
// portable firmware in ../core (copied next to this file by `make sketch`, see README.md).
// All logic, timing and safety live in BoardCore; this file maps pins, the clock, the USB
// serial port (`Serial`: the native USB CDC port since core 1.8.4) and the watchdog.
#include <Arduino.h>

#include "board.h"

namespace {
// H-bridge inputs (one half-bridge per SMA coil) and the sync LEDs; see README.md.
constexpr int kPwmPin[2] = {2, 3};   // D2 -> IN1 (left SMA), D3 -> IN3 (right SMA)
constexpr int kLedPin[2] = {8, 9};   // D8 left LED, D9 right LED (through 330 ohm)

// Drive one side's H-bridge input low straight through the port registers, whatever the pin
// multiplexer (the PWM timer) was doing; only that side's pin: both coils share TCC0, which
// keeps running for the other side.
void output_off_now(int side) {
  const PinDescription& d = g_APinDescription[kPwmPin[side]];
  PORT->Group[d.ulPort].PINCFG[d.ulPin].bit.PMUXEN = 0;
  PORT->Group[d.ulPort].OUTCLR.reg = 1ul << d.ulPin;
  PORT->Group[d.ulPort].DIRSET.reg = 1ul << d.ulPin;
}

// Both inputs low: for boot and the HardFault handler.
void outputs_off_now() {
  for (int s = 0; s < 2; ++s) output_off_now(s);
}

// The SAMD21 watchdog on the 32 kHz ultra-low-power oscillator: GCLK2 at 1.024 kHz, a
// period of 256 clocks = 250 ms. A hang or a HardFault stops the ticks that feed it; the
// reset that follows leaves the pins as inputs, which the bridge's pull-downs hold low.
void watchdog_begin() {
  GCLK->GENDIV.reg = GCLK_GENDIV_ID(2) | GCLK_GENDIV_DIV(4);  // 32768 / 2^(4+1)
  GCLK->GENCTRL.reg = GCLK_GENCTRL_ID(2) | GCLK_GENCTRL_GENEN | GCLK_GENCTRL_SRC_OSCULP32K |
                      GCLK_GENCTRL_DIVSEL;
  while (GCLK->STATUS.bit.SYNCBUSY) {}
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_ID_WDT | GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK2;
  WDT->CTRL.reg = 0;
  while (WDT->STATUS.bit.SYNCBUSY) {}
  WDT->CONFIG.reg = WDT_CONFIG_PER_256;
  WDT->CTRL.reg = WDT_CTRL_ENABLE;
  while (WDT->STATUS.bit.SYNCBUSY) {}
}

struct XiaoHal : iw::Hal {
  void set_duty(int side, uint16_t permille) override {
    if (permille == 0) {
      output_off_now(side);  // off is a low pin, not a 0% PWM that a glitch could leave on
      return;
    }
    // 10-bit PWM on TCC pins at the core's analogWrite carrier frequency (check it with a
    // scope: README.md's bring-up list); the duty is recomputed every 1 ms by BoardCore::tick
    analogWrite(kPwmPin[side], (uint32_t(permille) * 1023u + 500u) / 1000u);
  }
  void set_led(int led, bool on) override { digitalWrite(kLedPin[led], on ? HIGH : LOW); }
  void write(const uint8_t* data, size_t len) override {
    // never block the 1 kHz loop on a host that stopped reading: drop what does not fit
    int room = Serial.availableForWrite();
    if (room >= int(len)) Serial.write(data, len);
  }
  void feed_watchdog() override {
    if (!WDT->STATUS.bit.SYNCBUSY) WDT->CLEAR.reg = WDT_CLEAR_CLEAR_KEY;
  }
};

XiaoHal hal;
iw::BoardCore board(hal, 0x5844);  // board id: "XD"
uint32_t last_tick_us = 0;
}  // namespace

// Called by the core's main() before the USB stack starts (it is weak there): the coils are
// off before anything else can happen.
void initVariant() { outputs_off_now(); }

extern "C" void HardFault_Handler(void) {
  outputs_off_now();
  for (;;) {}  // the watchdog resets the board
}

void setup() {
  const bool watchdog_reset = (PM->RCAUSE.reg & PM_RCAUSE_WDT) != 0;
  outputs_off_now();
  for (int s = 0; s < 2; ++s) {
    pinMode(kLedPin[s], OUTPUT);
    digitalWrite(kLedPin[s], LOW);
  }
  analogWriteResolution(10);
  watchdog_begin();
  Serial.begin(115200);  // native USB: the baud rate is ignored
  board.begin(micros(), watchdog_reset);
}

void loop() {
  while (Serial.available() > 0) board.on_byte(uint8_t(Serial.read()), micros());
  uint32_t now = micros();
  if (now - last_tick_us >= 1000u) {  // 1 kHz supervisor and waveform update
    last_tick_us = now;
    board.tick(now);
  }
}
