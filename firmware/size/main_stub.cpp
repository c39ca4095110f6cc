// Link stub for `make size`: the core with a do-nothing HAL, so the linker keeps exactly the
// code the sketch uses. Not flashed; the real entry point is inchworm/inchworm.ino.
#include "../core/board.h"

namespace {
struct NullHal : iw::Hal {
  void set_duty(int, uint16_t) override {}
  void set_led(int, bool) override {}
  void write(const uint8_t*, size_t) override {}
};
}  // namespace

extern "C" volatile uint32_t g_clock_us;
volatile uint32_t g_clock_us = 0;
extern "C" volatile uint8_t g_rx;
volatile uint8_t g_rx = 0;

int main() {
  static NullHal hal;
  static iw::Retained retained;
  static iw::BoardCore board(hal, 1, retained);
  board.begin(g_clock_us);
  for (;;) {
    board.on_byte(g_rx, g_clock_us);
    board.tick(g_clock_us);
  }
}
