"""What the board is commanded, in the model's terms: the firmware's waveform family (per side:
start, ramp, hold, fall, duty), the duty it applies each board millisecond, and the
actuation A(t) both coils reach through each side's SMA response (model/sma.py).

This is the chain a prediction "from the commanded gait" needs: command -> duty -> A(t) ->
locomotion. The board's simulator and the firmware-in-the-loop tests use the same duty
function (`gait_duty`, integer-rounded as firmware/core/waveform.cpp), so what the firmware
computes is the model's, not the simulator's. The response is exact at every board
millisecond (both SMA models' updates are exact for a duty held over the millisecond); the
Gait handed to the model interpolates it linearly between knots every `knot_ms` and at every
corner of the command, and states the largest deviation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .gait import Gait
from .params import RobotParams
from .sma import CoilState, knots_of, response


@dataclass(frozen=True)
class SideGait:
    """One side's trapezoid, as the board runs it: from start_ms into the cycle, a ramp to
    duty_permille over rise_ms, held until on_ms (ramp included), a fall over fall_ms."""

    start_ms: int = 0
    rise_ms: int = 2000
    on_ms: int = 4000
    fall_ms: int = 0
    duty_permille: int = 750

    def valid(self, period_ms: int) -> bool:
        return (0 < self.rise_ms <= self.on_ms and 0 <= self.duty_permille <= 1000
                and min(self.start_ms, self.fall_ms) >= 0
                and self.start_ms + self.on_ms + self.fall_ms <= period_ms)


@dataclass(frozen=True)
class GaitCommand:
    """The gait as SET_GAIT carries it (docs/protocol.md): integer ms, permille, each side
    its own timing and amplitude (the paper's two sides differ)."""

    period_ms: int = 12000
    left: SideGait = SideGait(0)
    right: SideGait = SideGait(2000)

    @classmethod
    def symmetric(cls, rise_ms: int = 2000, on_ms: int = 4000, fall_ms: int = 0,
                  phase_ms: int = 2000, period_ms: int = 12000, duty_permille: int = 750,
                  direction: int = 1) -> GaitCommand:
        """Both sides alike, the second phase_ms after the first; direction +1 leads with the
        left side, -1 with the right (the paper's asymmetric trapezoid, Fig. 6b)."""
        lead = SideGait(0, rise_ms, on_ms, fall_ms, duty_permille)
        follow = SideGait(phase_ms, rise_ms, on_ms, fall_ms, duty_permille)
        return cls(period_ms, lead, follow) if direction == 1 else cls(period_ms, follow, lead)

    @classmethod
    def from_trapezoid(cls, trap, duty_permille: int) -> GaitCommand:
        """From a model Trapezoid (seconds) at a given duty."""
        def ms(s: float) -> int:
            return int(round(s * 1000))
        return cls.symmetric(ms(trap.rise_time_s), ms(trap.actuation_time_s),
                             ms(trap.fall_time_s), ms(trap.phase_shift_s), ms(trap.period_s),
                             duty_permille, trap.direction)

    @classmethod
    def from_dict(cls, d: dict) -> GaitCommand:
        """From `dataclasses.asdict` of one (a session's metadata, a gait file's tables), or
        the symmetric form sessions of protocol 1 recorded (rise_ms, ..., direction)."""
        if "left" not in d:
            return cls.symmetric(**d)
        return cls(int(d["period_ms"]), SideGait(**d["left"]), SideGait(**d["right"]))

    @property
    def sides(self) -> tuple[SideGait, SideGait]:
        return self.left, self.right

    @property
    def direction(self) -> int:
        """+1 when the left side starts first (or with the right), else -1."""
        return 1 if self.left.start_ms <= self.right.start_ms else -1

    @property
    def lead(self) -> int:
        """The side (0 left, 1 right) whose LED rises at the start of each cycle."""
        return 0 if self.direction == 1 else 1

    def valid(self) -> bool:
        """The constraints the board enforces (it answers BAD_VALUE otherwise)."""
        return self.period_ms > 0 and all(s.valid(self.period_ms) for s in self.sides)

    def values(self) -> tuple:
        return (self.period_ms, *(v for s in self.sides for v in
                                  (s.start_ms, s.rise_ms, s.on_ms, s.fall_ms,
                                   s.duty_permille)))

    @classmethod
    def from_values(cls, values) -> GaitCommand:
        v = list(values)
        return cls(v[0], SideGait(*v[1:6]), SideGait(*v[6:11]))


def trapezoid_duty(s: SideGait, t: int) -> int:
    """One side's duty (permille) t ms after its start, integer-rounded as the firmware."""
    a = s.duty_permille
    if t < s.rise_ms:
        return (a * t + s.rise_ms // 2) // s.rise_ms
    if t < s.on_ms:
        return a
    if t < s.on_ms + s.fall_ms:
        return (a * (s.on_ms + s.fall_ms - t) + s.fall_ms // 2) // s.fall_ms
    return 0


def gait_duty(g: GaitCommand, t_ms: int, side: int) -> int:
    """Duty of `side` (0 left, 1 right) t_ms into the cycle."""
    s = g.sides[side]
    return 0 if t_ms < s.start_ms else trapezoid_duty(s, t_ms - s.start_ms)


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
    #: the coils' state at the end (to continue from: `commanded_actuation(start=...)`)
    end: tuple[CoilState, CoilState] | None = None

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
                        knot_ms: int = KNOT_MS, a0: tuple[float, float] = (0.0, 0.0),
                        start: tuple[CoilState, CoilState] | None = None
                        ) -> CommandedActuation:
    """The actuation both coils reach under `gait` for `cycles` cycles, or under a gait per
    cycle (a sequence of `cycles` gaits, as a controller sends them), in the robot's SMA
    model, from `start` (a state a previous call ended in: exact) or else from the coils at
    rest at `a0` (cold by default; exact for the lag, whose state is A)."""
    gaits = [gait] * cycles if isinstance(gait, GaitCommand) else list(gait)
    if len(gaits) != cycles:
        raise ValueError(f"{len(gaits)} gaits for {cycles} cycles")
    table = np.concatenate([duty_table(g, duty_cap_permille) for g in gaits]) / 1000.0
    r = response(params, table, 1e-3, start or (CoilState(a0[0]), CoilState(a0[1])))
    a = r.a
    t = np.arange(a.shape[0]) * 1e-3
    starts = np.concatenate([[0], np.cumsum([g.period_ms for g in gaits])])
    corners = np.array([s + c for s, g in zip(starts, gaits, strict=False)
                        for c in command_corners_ms(g)], float) * 1e-3
    if params.sma_model == "thermal":
        # and where a side's A starts or stops moving: the thermal model's kinks (its
        # fraction leaves or joins a branch there, inside a command's smooth piece, within
        # the millisecond after the knot)
        moving = np.diff(a, axis=0) != 0.0
        kinks = np.flatnonzero(np.any(moving[1:] != moving[:-1], axis=1)) + 1
        corners = np.union1d(corners, t[np.union1d(kinks, np.minimum(kinks + 1, t.size - 1))])
    g, err = knots_of(t, a, corners, knot_ms * 1e-3, name="commanded")
    return CommandedActuation(g, err, cycles, gaits[0].period_ms / 1000.0, duty_cap_permille,
                              r.end)
