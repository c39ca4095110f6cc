// The XIAO SAMD21 model behind xiao_model/Arduino.h (see there for what it models and why).
#include "Arduino.h"

// the XIAO's D0..D10 (variants/XIAO_m0/variant.cpp): port, pin, type, attributes and, for the
// PWM pins the sketch uses, their TCC channel and the PMUX function that routes it
const PinDescription g_APinDescription[] = {
    {PORTA, 2, PIO_ANALOG, PIN_ATTR_ANALOG, -1, 0, 0},
    {PORTA, 4, PIO_ANALOG, PIN_ATTR_PWM | PIN_ATTR_TIMER, 0, 0, PIO_TIMER},
    {PORTA, 10, PIO_ANALOG, PIN_ATTR_DIGITAL | PIN_ATTR_PWM | PIN_ATTR_TIMER_ALT, 0, 2,
     PIO_TIMER_ALT},  // D2: TCC0/WO[2] on function F
    {PORTA, 11, PIO_ANALOG, PIN_ATTR_DIGITAL | PIN_ATTR_PWM | PIN_ATTR_TIMER_ALT, 0, 3,
     PIO_TIMER_ALT},  // D3: TCC0/WO[3] on function F
    {PORTA, 8, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},
    {PORTA, 9, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},
    {PORTB, 8, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},
    {PORTB, 9, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},
    {PORTA, 7, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},  // D8: left LED (digital)
    {PORTA, 5, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},  // D9: right LED (digital)
    {PORTA, 6, PIO_SERCOM_ALT, PIN_ATTR_DIGITAL, -1, 0, 0},
};
static constexpr uint32_t kPins = sizeof(g_APinDescription) / sizeof(g_APinDescription[0]);

namespace {
ModelPort g_port;
ModelTcc g_tcc[3];
ModelPm g_pm;
ModelGclk g_gclk;
ModelWdt g_wdt;
ModelUsb g_usb;
uint32_t g_now = 0;
int g_write_resolution = 8;
bool g_tc_enabled[3] = {};  // wiring_analog.c's `static bool tcEnabled[]` (in .bss)
bool g_last_tx_timed_out = false;  // USBCore.cpp's LastTransmitTimedOut[CDC_ENDPOINT_IN]
uint8_t g_bank[EPX_SIZE];
size_t g_bank_n = 0;
uint32_t g_wdt_fed = 0;
}  // namespace

ModelPort* const PORT = &g_port;
ModelTcc* const TCC0 = &g_tcc[0];
ModelPm* const PM = &g_pm;
ModelGclk* const GCLK = &g_gclk;
ModelWdt* const WDT = &g_wdt;
ModelUsb* const USB = &g_usb;
Serial_ Serial;

namespace model {
uint32_t longest_feed_gap_us = 0;
}

ModelWdtClear::Act& ModelWdtClear::Act::operator=(uint32_t v) {
  if (v == WDT_CLEAR_CLEAR_KEY) {
    if (g_now - g_wdt_fed > model::longest_feed_gap_us) model::longest_feed_gap_us = g_now - g_wdt_fed;
    g_wdt_fed = g_now;
  }
  return *this;
}

namespace model {
Host host;
long wdt_resets = 0;
uint32_t longest_block_us = 0;
long bytes_lost = 0;

void hardware_reset(uint32_t rcause) {
  for (auto& g : g_port.Group) {
    g.dir = g.out = 0;
    memset(g.PINCFG, 0, sizeof(g.PINCFG));
    memset(g.PMUX, 0, sizeof(g.PMUX));
  }
  for (auto& t : g_tcc) t = ModelTcc();
  for (bool& e : g_tc_enabled) e = false;
  g_wdt = ModelWdt();
  g_pm.RCAUSE.reg = rcause;
  g_write_resolution = 8;
  g_last_tx_timed_out = false;
  g_usb = ModelUsb();
  g_bank_n = 0;
  g_wdt_fed = g_now;
}

PinLevel level(uint32_t pin) {
  const PinDescription& d = g_APinDescription[pin];
  const ModelPortGroup& g = g_port.Group[d.ulPort];
  if (g.PINCFG[d.ulPin].bit.PMUXEN) {
    const auto& mux = g.PMUX[d.ulPin >> 1].bit;
    int func = (d.ulPin & 1) ? mux.PMUXO : mux.PMUXE;
    if (d.tcc >= 0 && func == d.tcc_func) {
      const ModelTcc& t = g_tcc[d.tcc];
      if (!t.CTRLA.bit.ENABLE) return {PinLevel::kLow, 0};
      return {PinLevel::kPwm, t.CC[d.tcc_ch].reg};
    }
    return {PinLevel::kLow, 0};  // another peripheral: not driven by this model
  }
  if (g.dir & (1u << d.ulPin)) {
    return {(g.out & (1u << d.ulPin)) ? PinLevel::kHigh : PinLevel::kLow, 0};
  }
  return {PinLevel::kLow, 0};  // an input: the bridge's pull-down holds it low
}

void pwm_update() {
  for (auto& t : g_tcc) {
    for (int c = 0; c < 4; ++c) {
      if (t.ccb_pending[c]) {
        t.CC[c].reg = t.CCB[c].reg;
        t.ccb_pending[c] = false;
      }
    }
  }
}

void usb_frame() {
  ModelUsbEndpoint& ep = g_usb.DEVICE.DeviceEndpoint[CDC_ENDPOINT_IN];
  if (host.reading && ep.EPSTATUS.bit.BK1RDY) {
    host.received.insert(host.received.end(), g_bank, g_bank + g_bank_n);
    g_bank_n = 0;
    ep.EPSTATUS.bit.BK1RDY = 0;
    ep.EPINTFLAG.bit.TRCPT1 = 1;
  }
}

void advance_us(uint32_t us) {
  while (us > 0) {
    uint32_t to_ms = 1000 - g_now % 1000;
    uint32_t step = us < to_ms ? us : to_ms;
    g_now += step;
    us -= step;
    if (g_now % 1000 == 0) {  // a USB frame and (near enough) a PWM period boundary
      usb_frame();
      pwm_update();
    }
    if ((g_wdt.CTRL.reg & WDT_CTRL_ENABLE) && g_now - g_wdt_fed > 250000u) {
      ++wdt_resets;
      g_wdt_fed = g_now;
    }
  }
}

uint32_t now_us() { return g_now; }
}  // namespace model

uint32_t micros() { return g_now; }
uint32_t millis() { return g_now / 1000u; }

int pinPeripheral(uint32_t pin, EPioType type) {
  const PinDescription& d = g_APinDescription[pin];
  ModelPortGroup& g = g_port.Group[d.ulPort];
  if (d.ulPin & 1) g.PMUX[d.ulPin >> 1].bit.PMUXO = uint8_t(type);
  else g.PMUX[d.ulPin >> 1].bit.PMUXE = uint8_t(type);
  g.PINCFG[d.ulPin].bit.PMUXEN = 1;
  return 0;
}

void pinMode(uint32_t pin, uint32_t mode) {
  const PinDescription& d = g_APinDescription[pin];
  ModelPortGroup& g = g_port.Group[d.ulPort];
  uint32_t mask = 1u << d.ulPin;
  switch (mode) {
    case OUTPUT:
      g.PINCFG[d.ulPin].reg = uint8_t(PORT_PINCFG_INEN);  // PMUXEN cleared, as the core
      g.DIRSET.reg = mask;
      break;
    case INPUT_PULLDOWN:
      g.PINCFG[d.ulPin].reg = uint8_t(PORT_PINCFG_INEN | PORT_PINCFG_PULLEN);
      g.DIRCLR.reg = mask;
      g.OUTCLR.reg = mask;
      break;
    default:
      g.PINCFG[d.ulPin].reg = uint8_t(PORT_PINCFG_INEN);
      g.DIRCLR.reg = mask;
  }
}

void digitalWrite(uint32_t pin, uint32_t val) {
  const PinDescription& d = g_APinDescription[pin];
  ModelPortGroup& g = g_port.Group[d.ulPort];
  uint32_t mask = 1u << d.ulPin;
  if ((g.DIRSET.reg & mask) == 0) g.PINCFG[d.ulPin].bit.PULLEN = val == LOW ? 0 : 1;
  if (val == LOW) g.OUTCLR.reg = mask;
  else g.OUTSET.reg = mask;
}

void analogWriteResolution(int res) { g_write_resolution = res; }

static uint32_t map_resolution(uint32_t value, int from, int to) {
  if (from == to) return value;
  return from > to ? value >> (from - to) : value << (to - from);
}

void analogWrite(uint32_t pin, uint32_t value) {
  const PinDescription& d = g_APinDescription[pin];
  if ((d.ulPinAttribute & PIN_ATTR_PWM) && d.tcc >= 0) {
    value = map_resolution(value, g_write_resolution, 16);
    pinPeripheral(pin, EPioType(d.tcc_func));
    ModelTcc& t = g_tcc[d.tcc];
    if (!g_tc_enabled[d.tcc]) {  // first use: configure, then enable
      g_tc_enabled[d.tcc] = true;
      t.CTRLA.bit.ENABLE = 0;
      t.WAVE.reg |= 2;  // NPWM
      t.CC[d.tcc_ch].reg = value;
      t.PER.reg = 0xFFFF;
      t.CTRLA.bit.ENABLE = 1;
    } else {  // buffered: takes effect at the next UPDATE
      t.CCB[d.tcc_ch].reg = value;
      t.ccb_pending[d.tcc_ch] = true;
    }
    return;
  }
  pinMode(pin, OUTPUT);
  digitalWrite(pin, map_resolution(value, g_write_resolution, 8) < 128 ? LOW : HIGH);
}

int Serial_::available() { return int(model::host.to_board.size()); }

int Serial_::read() {
  if (model::host.to_board.empty()) return -1;
  uint8_t b = model::host.to_board.front();
  model::host.to_board.pop_front();
  return b;
}

size_t Serial_::write(const uint8_t* buf, size_t n) {
  // USBDeviceClass::send (USB/USBCore.cpp): a 64-byte bank at a time; while the previous
  // bank has not gone out, a busy wait of up to TX_TIMEOUT_MS = 70 ms; after one timeout
  // every later send gives up at once until a bank goes out
  ModelUsbEndpoint& ep = g_usb.DEVICE.DeviceEndpoint[CDC_ENDPOINT_IN];
  size_t written = 0;
  while (n > 0) {
    if (ep.EPSTATUS.bit.BK1RDY) {
      uint32_t t0 = g_now;
      while (!ep.EPINTFLAG.bit.TRCPT1) {
        if (g_last_tx_timed_out || g_now - t0 >= 70000u) {
          g_last_tx_timed_out = true;
          model::bytes_lost += long(n);
          if (g_now - t0 > model::longest_block_us) model::longest_block_us = g_now - t0;
          return 0;
        }
        model::advance_us(23);  // ~23 cycles per turn of the wait loop, rounded up
      }
      if (g_now - t0 > model::longest_block_us) model::longest_block_us = g_now - t0;
    }
    g_last_tx_timed_out = false;
    size_t len = n > EPX_SIZE ? EPX_SIZE : n;
    memcpy(g_bank, buf, len);
    g_bank_n = len;
    ep.EPINTFLAG.bit.TRCPT1 = 0;
    ep.EPSTATUS.bit.BK1RDY = 1;
    written += len;
    n -= len;
    buf += len;
  }
  return written;
}
