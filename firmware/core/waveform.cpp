#include "waveform.h"

namespace iw {

Gait symmetric_gait(uint32_t rise_ms, uint32_t on_ms, uint32_t fall_ms, uint32_t phase_ms,
                    uint32_t period_ms, uint16_t duty_permille, int direction) {
  Gait g;
  g.period_ms = period_ms;
  const int lead = direction == 1 ? 0 : 1;
  g.side[lead] = SideGait{0, rise_ms, on_ms, fall_ms, duty_permille};
  g.side[1 - lead] = SideGait{phase_ms, rise_ms, on_ms, fall_ms, duty_permille};
  return g;
}

bool gait_valid(const Gait& g) {
  if (g.period_ms == 0) return false;
  for (const SideGait& s : g.side) {
    if (s.rise_ms == 0 || s.rise_ms > s.on_ms || s.duty_permille > 1000) return false;
    if (uint64_t(s.start_ms) + s.on_ms + s.fall_ms > g.period_ms) return false;
  }
  return true;
}

uint16_t trapezoid_duty(const SideGait& s, uint32_t t) {
  const uint32_t a = s.duty_permille;
  if (t < s.rise_ms) return uint16_t((uint64_t(a) * t + s.rise_ms / 2) / s.rise_ms);
  if (t < s.on_ms) return uint16_t(a);
  if (t - s.on_ms < s.fall_ms) {
    uint32_t left = s.on_ms + s.fall_ms - t;
    return uint16_t((uint64_t(a) * left + s.fall_ms / 2) / s.fall_ms);
  }
  return 0;
}

uint16_t gait_duty(const Gait& g, uint32_t t_ms, int side) {
  const SideGait& s = g.side[side];
  if (t_ms < s.start_ms) return 0;
  return trapezoid_duty(s, t_ms - s.start_ms);
}

}  // namespace iw
