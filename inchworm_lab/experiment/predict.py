"""The model beside the experiment, twice: open-loop from the commanded gait (before the run),
and driven by the A(t) the camera measured (the paper's comparison, Figs. 8-9).

Both use the quasi-static shape-centric model (the paper's assumption, Sec. III-B) with the
robot calibration: the displacement over a piece of the shape path is the line integral
-int K grad(Delta-lambda) . dA (locomotion.Locomotion.qs_legs) along straight legs between
samples of A(t). The open-loop A(t) is the command through the robot's SMA response
(board/response.py), stepped every board millisecond exactly as the firmware's trapezoid.
"""

from __future__ import annotations

import numpy as np

from ..board.protocol import GaitCommand
from ..board.response import commanded_actuation
from ..model.gait import Leg
from ..model.locomotion import Locomotion


def displacement_between(loc: Locomotion, t_s: np.ndarray, a_left: np.ndarray,
                         a_right: np.ndarray, bounds_s: np.ndarray) -> np.ndarray:
    """Quasi-static foot displacement (mm) over each interval [bounds_s[i], bounds_s[i+1]] of
    the piecewise-linear A(t) through the samples (negative A from fit noise clipped to 0)."""
    t = np.asarray(t_s, float)
    al = np.clip(np.asarray(a_left, float), 0.0, None)
    ar = np.clip(np.asarray(a_right, float), 0.0, None)
    edges = np.asarray(bounds_s, float)
    # the samples plus the bounds, each interval's legs in order
    knots = np.union1d(t[(t >= edges[0]) & (t <= edges[-1])], edges)
    kl, kr = np.interp(knots, t, al), np.interp(knots, t, ar)
    legs = [Leg(float(knots[i]), float(knots[i + 1]), (float(kl[i]), float(kr[i])),
                (float(kl[i + 1]), float(kr[i + 1]))) for i in range(knots.size - 1)]
    dx = np.array([v for v, _ in loc.qs_legs(legs)]) * 10.0
    mid = 0.5 * (knots[:-1] + knots[1:])
    which = np.searchsorted(edges, mid) - 1
    return np.bincount(which, dx, minlength=edges.size - 1)[: edges.size - 1]


def open_loop_per_cycle(loc: Locomotion, gait: GaitCommand, cycles: int,
                        duty_cap: int = 800) -> list[float]:
    """The displacement per cycle (mm) the model expects from the commanded gait."""
    g = commanded_actuation(gait, cycles, loc.params, duty_cap).gait
    bounds = np.arange(cycles + 1) * gait.period_ms / 1000.0
    return [float(v) for v in displacement_between(loc, g.t_s, g.a_left, g.a_right, bounds)]
