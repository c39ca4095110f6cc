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

// Bytes for the host, queued: the USB IN endpoint takes one bank (64 bytes) at a time, and
// Serial.write busy-waits up to 70 ms while the last bank has not gone to the host (the
// core's availableForWrite() always says 63, so it cannot tell). `pump` hands the endpoint
// a bank only when the last one has gone: no write ever waits.
constexpr size_t kTxBuf = 1024;
// a reply always fits: the loop reads no byte while less than this is free
constexpr size_t kReplyRoom = iw::kMaxWire;
// at most this many bytes are read per loop turn, so a flood cannot starve the 1 kHz tick
constexpr int kMaxRxPerTurn = 64;

struct XiaoHal : iw::Hal {
  uint8_t tx[kTxBuf];
  size_t head = 0, count = 0;  // a ring: `count` bytes from `head`
  uint32_t overflows = 0;      // bytes write() had no room for (a reply: never, by the loop)

  size_t free_bytes() const { return kTxBuf - count; }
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
    if (len > free_bytes()) {
      overflows += uint32_t(len);
      return;
    }
    for (size_t i = 0; i < len; ++i) tx[(head + count + i) % kTxBuf] = data[i];
    count += len;
  }
  // telemetry and LED edges may fill half the queue; the other half is for replies
  size_t writable() const override {
    return free_bytes() > kTxBuf / 2 ? free_bytes() - kTxBuf / 2 : 0;
  }
  // One bank to the USB endpoint if the last one has gone; never waits.
  void pump() {
    if (count == 0) return;
    const auto& ep = USB->DEVICE.DeviceEndpoint[CDC_ENDPOINT_IN];
    if (ep.EPSTATUS.bit.BK1RDY && !ep.EPINTFLAG.bit.TRCPT1) return;  // still in flight
    size_t n = count < EPX_SIZE ? count : EPX_SIZE;
    if (head + n > kTxBuf) n = kTxBuf - head;  // the contiguous part; the rest next turn
    Serial.write(tx + head, n);  // one bank, the last one gone: does not wait
    head = (head + n) % kTxBuf;
    count -= n;
  }
  void feed_watchdog() override {
    if (!WDT->STATUS.bit.SYNCBUSY) WDT->CLEAR.reg = WDT_CLEAR_CLEAR_KEY;
  }
};

// The thermal state that must survive a warm reset, in RAM the startup code does not zero
// (.noinit: the linker places it after .bss; see README.md for the check of the map).
// BoardCore trusts it only when its checks agree: after a power-on it is random.
__attribute__((section(".noinit"))) iw::Retained retained;

// Everything else the sketch keeps in RAM from boot (zeroed at every reset, as .bss is).
struct Sketch {
  XiaoHal hal;
  iw::BoardCore board{hal, 0x5844, retained};  // board id: "XD"
  uint32_t last_tick_us = 0;
};
Sketch sketch;
iw::BoardCore& board = sketch.board;

// PM->RCAUSE: the cause of the last reset, one bit set (datasheet 16.8.14)
iw::ResetCause reset_cause() {
  const uint32_t r = PM->RCAUSE.reg;
  if (r & PM_RCAUSE_POR) return iw::kResetPowerOn;
  if (r & (PM_RCAUSE_BOD12 | PM_RCAUSE_BOD33)) return iw::kResetBrownOut;
  if (r & PM_RCAUSE_WDT) return iw::kResetWatchdog;
  if (r & PM_RCAUSE_SYST) return iw::kResetSoftware;  // NVIC_SystemReset: the 1200-baud touch
  if (r & PM_RCAUSE_EXT) return iw::kResetExternal;   // the reset pin (a double tap)
  return iw::kResetUnknown;
}
}  // namespace

// Called by the core's main() before the USB stack starts (it is weak there): the coils are
// off before anything else can happen.
void initVariant() { outputs_off_now(); }

extern "C" void HardFault_Handler(void) {
  outputs_off_now();
  for (;;) {}  // the watchdog resets the board
}

void setup() {
  outputs_off_now();
  for (int s = 0; s < 2; ++s) {
    pinMode(kLedPin[s], OUTPUT);
    digitalWrite(kLedPin[s], LOW);
  }
  analogWriteResolution(10);
  watchdog_begin();
  Serial.begin(115200);  // native USB: the baud rate is ignored
  board.begin(micros(), reset_cause());
}

void loop() {
  XiaoHal& hal = sketch.hal;
  hal.pump();
  // a bounded number of bytes, and none while a reply might not fit: a host that floods
  // the port, or stops reading, cannot starve the tick nor lose a reply
  for (int n = 0; n < kMaxRxPerTurn && hal.free_bytes() >= kReplyRoom && Serial.available() > 0;
       ++n) {
    board.on_byte(uint8_t(Serial.read()), micros());
  }
  uint32_t now = micros();
  if (now - sketch.last_tick_us >= 1000u) {  // 1 kHz supervisor and waveform update
    sketch.last_tick_us = now;
    board.tick(now);
  }
  hal.pump();
}
