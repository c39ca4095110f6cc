"""What the coils do under a command: the board's integer trapezoid, millisecond by
millisecond exactly as the firmware computes it (sim.gait_duty), through each side's SMA
response (model/sma.py), from cold.

This is the chain a prediction "from the commanded gait" needs: command -> duty -> A(t) ->
locomotion. The response is exact at every board millisecond (the lag's update is exact for a
duty held over the millisecond); the Gait handed to the model interpolates it linearly between
knots every `knot_ms` and at every corner of the command, and states the largest deviation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..model.gait import Gait
from ..model.params import RobotParams
from ..model.sma import knots_of, respond
from .protocol import GaitCommand
from .sim import gait_duty

KNOT_MS = 20  # the SMA's time constants are 0.35-1.2 s: A(t) is smooth on this scale


@dataclass(frozen=True)
class CommandedActuation:
    """A(t) under a command over `cycles` cycles from cold (or from a given state); times in
    s from the first cycle's start."""

    gait: Gait
    #: largest |A - its piecewise-linear knots| over every board millisecond
    knot_error: float
    cycles: int
    period_s: float
    duty_cap_permille: int

    @property
    def peak(self) -> tuple[float, float]:
        return float(self.gait.a_left.max()), float(self.gait.a_right.max())

    def thinned(self) -> Gait:
        """Every other knot (the corners kept): the same response at twice the knot spacing,
        for an estimate of what the knot spacing costs."""
        g = self.gait
        keep = np.zeros(g.t_s.size, bool)
        keep[::2] = True
        keep[-1] = True
        return Gait.from_samples(g.t_s[keep], g.a_left[keep], g.a_right[keep], g.name)


def duty_table(gait: GaitCommand, duty_cap_permille: int = 1000) -> np.ndarray:
    """(period_ms, 2) duty in permille the board applies during each millisecond of a cycle
    (capped as the board's duty limit caps it)."""
    return np.array([[min(gait_duty(gait, ms, side), duty_cap_permille) for side in (0, 1)]
                     for ms in range(gait.period_ms)], dtype=float)


def command_corners_ms(gait: GaitCommand) -> list[int]:
    """The times (ms into a cycle) where a side's commanded duty changes slope."""
    out = {0, gait.period_ms}
    for s in gait.sides:
        for t in (s.start_ms, s.start_ms + s.rise_ms, s.start_ms + s.on_ms,
                  s.start_ms + s.on_ms + s.fall_ms):
            out.add(min(t, gait.period_ms))
    return sorted(out)


def commanded_actuation(gait: GaitCommand | Sequence[GaitCommand], cycles: int,
                        params: RobotParams, duty_cap_permille: int = 1000,
                        knot_ms: int = KNOT_MS, a0: tuple[float, float] = (0.0, 0.0)
                        ) -> CommandedActuation:
    """The actuation both coils reach under `gait` for `cycles` cycles, or under a gait per
    cycle (a sequence of `cycles` gaits, as a controller sends them), from `a0` (cold)."""
    gaits = [gait] * cycles if isinstance(gait, GaitCommand) else list(gait)
    if len(gaits) != cycles:
        raise ValueError(f"{len(gaits)} gaits for {cycles} cycles")
    table = np.concatenate([duty_table(g, duty_cap_permille) for g in gaits]) / 1000.0
    a = respond(params, table, 1e-3, a0)
    t = np.arange(a.shape[0]) * 1e-3
    starts = np.concatenate([[0], np.cumsum([g.period_ms for g in gaits])])
    corners = np.array([s + c for s, g in zip(starts, gaits, strict=False)
                        for c in command_corners_ms(g)], float) * 1e-3
    g, err = knots_of(t, a, corners, knot_ms * 1e-3, name="commanded")
    return CommandedActuation(g, err, cycles, gaits[0].period_ms / 1000.0, duty_cap_permille)
