// The asymmetric trapezoid (paper Fig. 6b): per side, linear ramp to the amplitude over
// rise_ms, hold until on_ms, linear fall over fall_ms (0 = step); the second side starts
// phase_ms later. Integer arithmetic only, evaluated from the board clock.
#pragma once
#include <stdint.h>

namespace iw {

struct Gait {
  uint32_t rise_ms = 2000, on_ms = 4000, fall_ms = 0, phase_ms = 2000, period_ms = 12000;
  uint16_t duty_permille = 750;
  int8_t direction = 1;  // +1 left leads, -1 right leads
};

// True when the gait satisfies docs/protocol.md's constraints.
bool gait_valid(const Gait& g);

// Duty (permille) of `side` (0 left, 1 right) at `t_ms` into the cycle, 0 <= t_ms < period.
uint16_t gait_duty(const Gait& g, uint32_t t_ms, int side);

// Duty of one trapezoid starting at 0, at time t_ms since its start (exact integer rounding).
uint16_t trapezoid_duty(const Gait& g, uint32_t t_ms);

}  // namespace iw
