"""The SMA coils' response: from the commanded duty to the actuation A it produces.

Each coil is a heater whose shape memory alloy contracts as it warms: a first-order lag with a
short heating and a long cooling time constant and saturation, so A(t) trails the command as in
the paper's Fig. 8 (the shape "follows an almost symmetric trapezoidal pattern" although the
current is stepped off). Used by the simulated board, the simulated scene and the model's
prediction from a commanded gait.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait import Gait


@dataclass
class SmaModel:
    """Actuation A of one SMA coil from its duty: dA/dt = (A_ss - A) / tau, with tau_heat
    while A rises and tau_cool while it falls; A_ss = a_sat * (1 - exp(-duty / d_sat)) /
    (1 - exp(-1 / d_sat)) saturates towards full duty (duty in 0..1)."""

    a_sat: float = 0.75
    d_sat: float = 0.5
    tau_heat_s: float = 0.35
    tau_cool_s: float = 1.2
    a: float = 0.0

    def steady(self, duty: float) -> float:
        return self.a_sat * (1 - math.exp(-duty / self.d_sat)) / (1 - math.exp(-1 / self.d_sat))

    def step(self, duty: float, dt_s: float) -> float:
        target = self.steady(duty)
        tau = self.tau_heat_s if target > self.a else self.tau_cool_s
        self.a = target + (self.a - target) * math.exp(-dt_s / tau)  # exact for constant duty
        return self.a


def sma_actuation(gait, cycles: int, a_max: float, dt_s: float = 1e-3):
    """The actuation the coils really reach under the gait's command: each side's command
    (normalised by a_max, as a PWM duty) through the SMA thermal model
    (fast heating, slow cooling, saturation). Returns a sampled Gait over `cycles`."""
    period = gait.period_s or gait.duration_s
    t = np.arange(int(round(cycles * period / dt_s)) + 1) * dt_s
    cl, cr = gait.at(t)
    out = []
    for cmd in (cl, cr):
        sma = SmaModel(a_sat=a_max)
        out.append(np.array([sma.step(min(c / a_max, 1.0), dt_s) for c in cmd]))
    keep = np.arange(0, t.size, 20)  # 20 ms knots: the lag is smooth on that scale
    return Gait.from_samples(t[keep], out[0][keep], out[1][keep], name="sma-lagged")
