#include "waveform.h"

namespace iw {

bool gait_valid(const Gait& g) {
  if (g.rise_ms == 0 || g.rise_ms > g.on_ms || g.period_ms == 0) return false;
  if (g.duty_permille > 1000) return false;
  if (g.direction != 1 && g.direction != -1) return false;
  uint64_t end = uint64_t(g.phase_ms) + g.on_ms + g.fall_ms;
  return end <= g.period_ms;
}

uint16_t trapezoid_duty(const Gait& g, uint32_t t) {
  const uint32_t a = g.duty_permille;
  if (t < g.rise_ms) return uint16_t((uint64_t(a) * t + g.rise_ms / 2) / g.rise_ms);
  if (t < g.on_ms) return uint16_t(a);
  if (t < g.on_ms + g.fall_ms) {
    uint32_t left = g.on_ms + g.fall_ms - t;
    return uint16_t((uint64_t(a) * left + g.fall_ms / 2) / g.fall_ms);
  }
  return 0;
}

uint16_t gait_duty(const Gait& g, uint32_t t_ms, int side) {
  // with direction -1 the right side leads
  bool leads = (side == 0) == (g.direction == 1);
  if (leads) return trapezoid_duty(g, t_ms);
  if (t_ms < g.phase_ms) return 0;
  return trapezoid_duty(g, t_ms - g.phase_ms);
}

}  // namespace iw
