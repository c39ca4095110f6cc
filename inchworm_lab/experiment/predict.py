"""The model beside the experiment, twice: open-loop from the commanded gait (before the run),
and driven by the A(t) the camera measured (the paper's comparison, Figs. 8-9).

Both use the quasi-static shape-centric model (the paper's assumption, Sec. III-B) with the
robot calibration: the displacement over a piece of the shape path is the line integral
-int K grad(Delta-lambda) . dA (locomotion.Locomotion.qs_legs) along straight legs between
samples of A(t). The open-loop A(t) is the command through the robot's SMA response
(model/command.py), stepped every board millisecond exactly as the firmware's trapezoid.
"""

from __future__ import annotations

import numpy as np

from ..model.command import GaitCommand, commanded_actuation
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


class OpenLoopPrediction:
    """The model's displacement per cycle from what the board is commanded, for a gait that
    may change from one cycle to the next (a controller's): each cycle is predicted from the
    coils' state at its start, carried from the cycle before (from cold at the first), so
    a change from cycle k on recomputes cycles k.. only, and only when they are asked for.
    Computed in pieces, it is the whole run's response computed at once (sma.respond is
    exact for a duty held over each board millisecond)."""

    def __init__(self, loc: Locomotion, gait: GaitCommand, cycles: int, duty_cap: int = 800):
        self.loc, self.duty_cap = loc, duty_cap
        self.gaits = [gait] * cycles
        #: the coils' state at cycle k's start (None: cold): the exact state of either
        #: actuator model (a thermal one carries heat, not only A)
        self._start: list = [None]
        self._mm: list[float] = []

    def set_gait(self, from_cycle: int, gait: GaitCommand) -> None:
        """`gait` from cycle `from_cycle` (1-based) on."""
        k = from_cycle - 1
        self.gaits[k:] = [gait] * (len(self.gaits) - k)
        del self._mm[k:]
        del self._start[k + 1:]

    def cycle_mm(self, k: int) -> float:
        """Cycle k's predicted displacement (mm), 1-based."""
        while len(self._mm) < k:
            i = len(self._mm)
            g = self.gaits[i]
            ca = commanded_actuation(g, 1, self.loc.params, self.duty_cap,
                                     start=self._start[i])
            a = ca.gait
            self._mm.append(float(displacement_between(
                self.loc, a.t_s, a.a_left, a.a_right, np.array([0.0, g.period_ms / 1000.0]))[0]))
            self._start.append(ca.end)
        return self._mm[k - 1]

    def per_cycle(self) -> list[float]:
        return [self.cycle_mm(k) for k in range(1, len(self.gaits) + 1)]
