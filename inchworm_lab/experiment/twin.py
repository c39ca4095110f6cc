"""The simulated rig's physics: the robot the simulated camera films.

It has the shape of the robot calibration (so the camera's shape fit is unbiased) but its own
contact and friction parameters, which the model does not know: prediction and measurement
differ as they do on a bench. Its motion is the quasi-static shape-centric model (the paper's
regime, Sec. III-B) driven by the coils' actual actuation A(t), which the simulated board's
SMA model produces from the duty it commands.
"""

from __future__ import annotations

import numpy as np

from ..model.gait import Leg
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.surrogate import ShapeSurrogate
from ..store import load_surrogate

#: how the hidden robot differs from the calibration (each a factor or an absolute value)
DEFAULT_HIDDEN = {"f_gnd_mm": 0.4, "c_min_mm": 2.5, "mu_low_scale": 0.8, "mu_high_scale": 1.1}


def hidden_params(robot: RobotParams, f_gnd_mm: float, c_min_mm: float, mu_low_scale: float,
                  mu_high_scale: float) -> RobotParams:
    return robot.replace(f_gnd_cm=f_gnd_mm / 10.0, c_min_cm=c_min_mm / 10.0,
                         mu_low_g_per_cm_s=robot.mu_low_g_per_cm_s * mu_low_scale,
                         mu_high_g_per_cm_s=robot.mu_high_g_per_cm_s * mu_high_scale)


class Twin:
    """Integrates the foot position along the actuation path it is given, leg by leg."""

    def __init__(self, params: RobotParams, x_start_mm: float = 15.0,
                 surrogate: ShapeSurrogate | None = None, step_us: int = 10_000):
        self.params = params
        self.loc = Locomotion(params, surrogate or load_surrogate(params))
        self.step_us = step_us
        self.foot_x_mm = x_start_mm
        self.t_us: int | None = None
        self.a = (0.0, 0.0)
        #: (board µs, foot x mm) at every step, for the truth at any time
        self.history: list[tuple[int, float]] = []

    def advance(self, path: list[tuple[int, float, float]]) -> float:
        """Follow the actuation samples (board µs, A_L, A_R), in time order and newer than
        the last call, at `step_us` resolution; returns the foot x (mm) at the last one."""
        pts = [p for p in path if self.t_us is None or p[0] > self.t_us]
        if not pts:
            return self.foot_x_mm
        if self.t_us is None:
            self.t_us, self.a = pts[0][0], (pts[0][1], pts[0][2])
            self.history.append((self.t_us, self.foot_x_mm))
            pts = pts[1:]
        legs, ends = [], []
        t_prev, a_prev = self.t_us, self.a
        for i, (t, al, ar) in enumerate(pts):
            if t - t_prev < self.step_us and i < len(pts) - 1:
                continue  # thin to one leg per step_us, always ending at the last sample
            a = (max(al, 0.0), max(ar, 0.0))
            legs.append(Leg(t_prev / 1e6, t / 1e6, a_prev, a))
            ends.append(t)
            t_prev, a_prev = t, a
        for (dx_cm, _), t in zip(self.loc.qs_legs(legs), ends, strict=True):
            self.foot_x_mm += dx_cm * 10.0
            self.history.append((t, self.foot_x_mm))
        self.t_us, self.a = t_prev, a_prev
        return self.foot_x_mm

    def delta(self, start_us: int, end_us: int) -> float:
        """The foot's displacement (mm) between two board times."""
        a, b = self.foot_at([start_us, end_us])
        return float(b - a)

    def foot_at(self, board_us) -> np.ndarray:
        """The foot x (mm) at board times, linear between steps."""
        h = np.asarray(self.history, float).reshape(-1, 2)
        return np.interp(np.asarray(board_us, float), h[:, 0], h[:, 1])
