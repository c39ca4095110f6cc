// A pin-level model of the Seeed XIAO SAMD21 under the Arduino core, for host tests of the
// real sketch (firmware/inchworm/inchworm.ino, included by test_xiao.cpp). Only what the sketch
// and the core functions it calls touch is modelled, and modelled as the vendored core
// (../../shared/vendor/seeed-xiao-samd21) and the SAMD21 datasheet do it:
//
// * PORT: DIR, OUT, PINCFG (PMUXEN, INEN, PULLEN), PMUX; the DIRSET/DIRCLR/OUTSET/OUTCLR
//   write-only registers act on DIR and OUT, as the hardware's (reading DIRSET reads DIR).
// * pinMode / digitalWrite / pinPeripheral / analogWrite as wiring_digital.c,
//   wiring_private.c and wiring_analog.c: analogWrite on a TCC pin sets the pin's PMUX to
//   the timer function and PMUXEN, configures and enables the TCC on its first use (CC
//   written, PER = 0xFFFF) and afterwards writes the buffered CCB (copied to CC at the
//   timer's next update, `model::pwm_update`).
// * A pin's level: PMUXEN and the TCC's function selected -> the TCC channel's output (its
//   compare value against PER, or low while the TCC is disabled); else an output pin drives
//   OUT; else the pin floats and the H-bridge's pull-down holds it low.
// * Serial (USB CDC, Serial_ in USB/CDC.cpp): availableForWrite() returns 63 always, as the
//   core's does; write() is USBDeviceClass::send: a 64-byte IN bank, and when the previous
//   bank has not gone to the host, a busy wait of up to 70 ms (TX_TIMEOUT_MS) that advances
//   the model clock. The host takes a waiting bank once per ms frame while it reads.
// * micros(), WDT (a 250 ms period from the sketch's configuration: a missed feed resets),
//   PM->RCAUSE, GCLK (accepted, not modelled), USB->DEVICE endpoint status for CDC IN.
#pragma once
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <deque>
#include <vector>

#define HIGH 0x1
#define LOW 0x0
#define INPUT 0x0
#define OUTPUT 0x1
#define INPUT_PULLUP 0x2
#define INPUT_PULLDOWN 0x3

// -- registers ------------------------------------------------------------------------------
struct ModelReg32 {
  uint32_t reg = 0;
};

// A write-only set/clear register: writing acts on `target`; reading reads `target`.
struct ModelActReg {
  struct Act {
    uint32_t* target;
    bool set;
    Act& operator=(uint32_t v) {
      if (set) *target |= v;
      else *target &= ~v;
      return *this;
    }
    operator uint32_t() const { return *target; }
  } reg;
};

#define PORT_PINCFG_PMUXEN (1u << 0)
#define PORT_PINCFG_INEN (1u << 1)
#define PORT_PINCFG_PULLEN (1u << 2)

struct ModelPortGroup {
  uint32_t dir = 0, out = 0;
  union PinCfg {
    struct {
      uint8_t PMUXEN : 1, INEN : 1, PULLEN : 1, : 3, DRVSTR : 1, : 1;
    } bit;
    uint8_t reg;
  } PINCFG[32];
  union Pmux {
    struct {
      uint8_t PMUXE : 4, PMUXO : 4;
    } bit;
    uint8_t reg;
  } PMUX[16];
  ModelActReg DIRSET{{&dir, true}}, DIRCLR{{&dir, false}}, OUTSET{{&out, true}},
      OUTCLR{{&out, false}};
  ModelPortGroup() { memset(PINCFG, 0, sizeof(PINCFG)); memset(PMUX, 0, sizeof(PMUX)); }
  ModelPortGroup(const ModelPortGroup&) = delete;
  ModelPortGroup& operator=(const ModelPortGroup&) = delete;
};
struct ModelPort {
  ModelPortGroup Group[2];
};

struct ModelTcc {
  struct {
    union {
      struct {
        uint32_t SWRST : 1, ENABLE : 1, : 30;
      } bit;
      uint32_t reg;
    };
  } CTRLA = {};
  ModelReg32 WAVE, PER;
  ModelReg32 CC[4], CCB[4];
  bool ccb_pending[4] = {};
};

struct ModelPm {
  ModelReg32 RCAUSE;
};
#define PM_RCAUSE_POR (1u << 0)
#define PM_RCAUSE_BOD12 (1u << 1)
#define PM_RCAUSE_BOD33 (1u << 2)
#define PM_RCAUSE_EXT (1u << 4)
#define PM_RCAUSE_WDT (1u << 5)
#define PM_RCAUSE_SYST (1u << 6)

struct ModelSync {
  struct {
    uint8_t SYNCBUSY;
  } bit = {0};
};
struct ModelGclk {
  ModelReg32 GENDIV, GENCTRL, CLKCTRL;
  ModelSync STATUS;
};
#define GCLK_GENDIV_ID(x) (uint32_t(x) << 0)
#define GCLK_GENDIV_DIV(x) (uint32_t(x) << 8)
#define GCLK_GENCTRL_ID(x) (uint32_t(x) << 0)
#define GCLK_GENCTRL_GENEN (1u << 16)
#define GCLK_GENCTRL_SRC_OSCULP32K (0x3u << 8)
#define GCLK_GENCTRL_DIVSEL (1u << 20)
#define GCLK_CLKCTRL_ID_WDT (0x03u << 0)
#define GCLK_CLKCTRL_CLKEN (1u << 14)
#define GCLK_CLKCTRL_GEN_GCLK2 (0x2u << 8)

struct ModelWdtClear {
  struct Act {
    Act& operator=(uint32_t v);
  } reg;
};
struct ModelWdt {
  ModelReg32 CTRL, CONFIG;
  ModelSync STATUS;
  ModelWdtClear CLEAR;
};
#define WDT_CONFIG_PER_256 (0x5u << 0)
#define WDT_CTRL_ENABLE (1u << 1)
#define WDT_CLEAR_CLEAR_KEY (0xA5u)

struct ModelUsbEndpoint {
  struct {
    struct {
      uint8_t BK1RDY;
    } bit;
  } EPSTATUS = {{0}};
  struct {
    struct {
      uint8_t TRCPT1;
    } bit;
  } EPINTFLAG = {{0}};
};
struct ModelUsb {
  struct {
    ModelUsbEndpoint DeviceEndpoint[8];
  } DEVICE;
};
#define CDC_ENDPOINT_IN 3
#define EPX_SIZE 64

// -- pins -----------------------------------------------------------------------------------
enum EPortType { NOT_A_PORT = -1, PORTA = 0, PORTB = 1 };
enum EPioType { PIO_NOT_A_PIN = -1, PIO_EXTINT = 0, PIO_ANALOG, PIO_SERCOM, PIO_SERCOM_ALT,
                PIO_TIMER, PIO_TIMER_ALT, PIO_COM, PIO_AC_CLK, PIO_DIGITAL, PIO_INPUT,
                PIO_INPUT_PULLUP, PIO_OUTPUT };
#define PIN_ATTR_DIGITAL (1UL << 0)
#define PIN_ATTR_ANALOG (1UL << 1)
#define PIN_ATTR_TIMER (1UL << 3)
#define PIN_ATTR_TIMER_ALT (1UL << 4)
#define PIN_ATTR_PWM (1UL << 2)

struct PinDescription {
  EPortType ulPort;
  uint32_t ulPin;
  EPioType ulPinType;
  uint32_t ulPinAttribute;
  int tcc;        // the TCC instance of its PWM channel (-1: none) ...
  int tcc_ch;     // ... and the channel (WO[n] mod 4)
  int tcc_func;   // the PMUX function that routes it (PIO_TIMER = E, PIO_TIMER_ALT = F)
};
extern const PinDescription g_APinDescription[];

// -- the core's API ---------------------------------------------------------------------------
uint32_t micros();
uint32_t millis();
void pinMode(uint32_t pin, uint32_t mode);
void digitalWrite(uint32_t pin, uint32_t val);
void analogWrite(uint32_t pin, uint32_t value);
void analogWriteResolution(int res);
int pinPeripheral(uint32_t pin, EPioType type);

class Serial_ {
 public:
  void begin(uint32_t) {}
  int available();
  int read();
  int availableForWrite() { return EPX_SIZE - 1; }  // USB/CDC.cpp: always EP size - 1
  size_t write(const uint8_t* buf, size_t n);
  size_t write(uint8_t c) { return write(&c, 1); }
  explicit operator bool() const { return true; }
};
extern Serial_ Serial;

extern ModelPort* const PORT;
extern ModelTcc* const TCC0;
extern ModelPm* const PM;
extern ModelGclk* const GCLK;
extern ModelWdt* const WDT;
extern ModelUsb* const USB;

// -- the model's own controls (not part of the core) -----------------------------------------
namespace model {
struct PinLevel {
  enum Kind { kLow, kHigh, kPwm } kind;
  uint32_t compare;  // kPwm: the TCC compare value (16-bit, PER = 0xFFFF)
};
// The hardware after a reset: every pin an input without pull, timers off, the watchdog off.
void hardware_reset(uint32_t rcause);
PinLevel level(uint32_t pin);
// The timer's UPDATE event (the end of a PWM period): buffered compare values take effect.
void pwm_update();
void advance_us(uint32_t us);  // the CPU spends time (the loop, a busy wait)
uint32_t now_us();

// The host side of the USB CDC port.
struct Host {
  bool reading = true;             // takes a waiting IN bank once per ms frame
  std::deque<uint8_t> to_board;    // bytes the host has sent, not yet read by the sketch
  std::vector<uint8_t> received;   // what the host has read
};
extern Host host;
void usb_frame();  // one 1 ms USB frame: the host takes the waiting bank if it reads
extern long wdt_resets;     // times the watchdog expired
extern uint32_t longest_block_us;  // the longest time one Serial.write blocked
extern long bytes_lost;     // bytes Serial.write gave up on (timed out)
extern uint32_t longest_feed_gap_us;  // the longest time between two watchdog feeds (ticks)
}  // namespace model
