// The asymmetric trapezoid (paper Fig. 6b), each side with its own timing and amplitude:
// starting start_ms into the cycle, a linear ramp to duty_permille over rise_ms, a hold until
// on_ms (ramp included), a linear fall over fall_ms (0 = step). Integer arithmetic only,
// evaluated from the board clock.
#pragma once
#include <stdint.h>

namespace iw {

struct SideGait {
  uint32_t start_ms = 0, rise_ms = 2000, on_ms = 4000, fall_ms = 0;
  uint16_t duty_permille = 750;
};

struct Gait {
  uint32_t period_ms = 12000;
  SideGait side[2] = {SideGait{0, 2000, 4000, 0, 750}, SideGait{2000, 2000, 4000, 0, 750}};
};

// The paper's form: both sides alike, the second `phase_ms` after the first; direction +1
// leads with the left side, -1 with the right.
Gait symmetric_gait(uint32_t rise_ms, uint32_t on_ms, uint32_t fall_ms, uint32_t phase_ms,
                    uint32_t period_ms, uint16_t duty_permille, int direction);

// True when every side satisfies docs/protocol.md's constraints: 0 < rise <= on,
// start + on + fall <= period, duty <= 1000.
bool gait_valid(const Gait& g);

// Duty (permille) of `side` (0 left, 1 right) at `t_ms` into the cycle, 0 <= t_ms < period.
uint16_t gait_duty(const Gait& g, uint32_t t_ms, int side);

// Duty of one side's trapezoid at t_ms after its own start (exact integer rounding).
uint16_t trapezoid_duty(const SideGait& s, uint32_t t_ms);

}  // namespace iw
