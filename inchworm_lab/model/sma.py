"""The SMA coils' response: from the commanded duty to the actuation A it produces.

Each coil is a heater whose shape memory alloy contracts as it warms: a first-order lag with a
short heating and a long cooling time constant and saturation, so A(t) trails the command as in
the paper's Fig. 8 (the shape "follows an almost symmetric trapezoidal pattern" although the
current is stepped off). Its parameters are each robot's (RobotParams: gain_left/right,
sma_tau_heat_s, sma_tau_cool_s, sma_duty_saturation). Used by the simulated board, the
simulated scene and the model's prediction from a commanded gait (model/command.py).

The update `SmaModel.step` is the exact solution of the lag for a duty held constant over the
step, so a duty that changes once per board millisecond (the firmware's integer trapezoid) is
followed exactly; `respond` does that for both sides at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait import Gait
from .params import RobotParams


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

    @classmethod
    def of(cls, params: RobotParams, side: int) -> SmaModel:
        """The coil of `side` (0 left, 1 right) of a robot, cold."""
        return cls((params.gain_left, params.gain_right)[side], params.sma_duty_saturation,
                   params.sma_tau_heat_s, params.sma_tau_cool_s)

    def steady(self, duty):
        """A_ss of a duty, or of an array of duties."""
        return self.a_sat * (1 - np.exp(-np.asarray(duty, float) / self.d_sat)) / (
            1 - math.exp(-1 / self.d_sat))

    def follow(self, duty, dt_s: float) -> np.ndarray:
        """A after each of the steps, `duty` (n,) held over each in turn (the state moves
        on): `step` unrolled, exact for the lag."""
        target = self.steady(duty).tolist()
        heat, cool = math.exp(-dt_s / self.tau_heat_s), math.exp(-dt_s / self.tau_cool_s)
        a, out = self.a, np.empty(len(target))
        for i, tgt in enumerate(target):
            a = tgt + (a - tgt) * (heat if tgt > a else cool)
            out[i] = a
        self.a = float(a)
        return out

    def step(self, duty: float, dt_s: float) -> float:
        target = self.steady(duty)
        tau = self.tau_heat_s if target > self.a else self.tau_cool_s
        self.a = float(target + (self.a - target) * math.exp(-dt_s / tau))  # exact, duty held
        return self.a


def respond(params: RobotParams, duty: np.ndarray, dt_s: float,
            a0: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A of both coils, from `a0` (cold by default), under `duty` (n, 2) in 0..1, each row
    held for dt_s: (n + 1, 2) values at the step boundaries, exact for the lag model (so a
    run computed in pieces, each from the last one's end, is the run computed at once)."""
    duty = np.asarray(duty, dtype=float)
    out = np.zeros((duty.shape[0] + 1, 2))
    out[0] = a0
    for side in (0, 1):
        coil = SmaModel.of(params, side)
        coil.a = float(a0[side])
        out[1:, side] = coil.follow(duty[:, side], dt_s)
    return out


def knots_of(t_s: np.ndarray, a: np.ndarray, corners: np.ndarray, knot_s: float,
             name: str = "sma-response") -> tuple[Gait, float]:
    """A piecewise-linear Gait through the response samples (t_s, a (n, 2)): knots every
    knot_s plus every `corners` time (where the command's slope changes, so the response's
    kinks are knots). Returns it and the largest deviation of its linear interpolation from
    the samples (the approximation's error in A, checked on every sample)."""
    t = np.asarray(t_s, float)
    grid = t[0] + knot_s * np.arange(int(math.floor((t[-1] - t[0]) / knot_s + 1e-9)) + 1)
    keep_t = np.union1d(np.union1d(grid, np.asarray(corners, float)), t[[0, -1]])
    keep_t = keep_t[(keep_t >= t[0]) & (keep_t <= t[-1])]
    idx = np.unique(np.clip(np.searchsorted(t, keep_t - 1e-12), 0, t.size - 1))
    g = Gait.from_samples(t[idx], a[idx, 0], a[idx, 1], name=name)
    return g, float(np.max(np.abs(np.stack(g.at(t), axis=1) - a)))


def sma_actuation(gait, cycles: int, params: RobotParams, dt_s: float = 1e-3,
                  knot_s: float = 0.02) -> Gait:
    """The actuation the coils reach under an idealised command: each side's command A(t)
    (normalised by the side's gain, as a PWM duty) through the SMA response, sampled every
    dt_s; knots every knot_s and at the command's corners."""
    period = gait.period_s or gait.duration_s
    n = int(round(cycles * period / dt_s))
    t = np.arange(n + 1) * dt_s
    mid = (np.arange(n) + 0.5) * dt_s
    cl, cr = gait.at(mid)
    duty = np.stack([np.minimum(cl / params.gain_left, 1.0),
                     np.minimum(cr / params.gain_right, 1.0)], axis=1)
    a = respond(params, duty, dt_s)
    corners = np.concatenate([gait.t_s + k * period for k in range(cycles)])
    return knots_of(t, a, corners, knot_s, name="sma-lagged")[0]
