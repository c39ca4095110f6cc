"""Gaits: closed paths A(t) in actuation space, as piecewise-linear knot lists.

Every gait (the paper's asymmetric trapezoid, its idealised form with a fall time, or measured
samples) is reduced to knots (t_s, A_L, A_R) with linear interpolation between them; two knots at
the same time are a step (the SMA current switched off). The solvers integrate leg by leg.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InchwormError


class GaitError(InchwormError, ValueError):
    """A gait specification that cannot be realised."""


@dataclass(frozen=True)
class Leg:
    """A straight segment of the gait in shape space; t1 == t0 for a step."""

    t0_s: float
    t1_s: float
    a0: tuple[float, float]
    a1: tuple[float, float]

    @property
    def is_step(self) -> bool:
        return self.t1_s == self.t0_s

    @property
    def moves(self) -> bool:
        """Whether the shape changes along the leg (a hold does not)."""
        return tuple(self.a0) != tuple(self.a1)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A at the leg fraction s in [0, 1]."""
        s = np.asarray(s, dtype=float)
        return (self.a0[0] + s * (self.a1[0] - self.a0[0]),
                self.a0[1] + s * (self.a1[1] - self.a0[1]))


def leg_ends(legs: list[Leg]) -> tuple[np.ndarray, np.ndarray]:
    """The legs' start and end A as (L, 2) contiguous arrays (as the compiled kernels read
    them)."""
    a0 = np.ascontiguousarray([leg.a0 for leg in legs], dtype=float).reshape(-1, 2)
    a1 = np.ascontiguousarray([leg.a1 for leg in legs], dtype=float).reshape(-1, 2)
    return a0, a1


@dataclass(frozen=True)
class Gait:
    """A piecewise-linear A(t); `period_s` set when it is one cycle of a periodic gait."""

    t_s: np.ndarray
    a_left: np.ndarray
    a_right: np.ndarray
    period_s: float | None = None
    name: str = "gait"

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        al = np.asarray(self.a_left, dtype=float)
        ar = np.asarray(self.a_right, dtype=float)
        if not (t.ndim == al.ndim == ar.ndim == 1 and t.size == al.size == ar.size >= 2):
            raise GaitError("a gait needs matching 1-D arrays of at least two knots")
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(al)) or not np.all(
                np.isfinite(ar)):
            raise GaitError("gait knots must be finite")
        if np.any(np.diff(t) < 0):
            raise GaitError("gait knot times must be non-decreasing")
        if np.any(al < 0) or np.any(ar < 0):
            raise GaitError("actuation amplitudes must be >= 0")
        if self.period_s is not None:
            if not np.isclose(t[-1] - t[0], self.period_s, rtol=0, atol=1e-12):
                raise GaitError("a periodic gait's knots must span exactly one period")
            if not (np.isclose(al[0], al[-1], atol=1e-12) and np.isclose(ar[0], ar[-1],
                                                                           atol=1e-12)):
                raise GaitError("a periodic gait must end where it starts in shape space")
        for name, v in (("t_s", t), ("a_left", al), ("a_right", ar)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def legs(self) -> list[Leg]:
        t, al, ar = self.t_s, self.a_left, self.a_right
        out = []
        for i in range(t.size - 1):
            a0, a1 = (float(al[i]), float(ar[i])), (float(al[i + 1]), float(ar[i + 1]))
            if a0 == a1 and t[i] == t[i + 1]:
                continue
            out.append(Leg(float(t[i]), float(t[i + 1]), a0, a1))
        return out

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """A(t), right-continuous at steps; periodic gaits wrap around."""
        t = np.asarray(t_s, dtype=float)
        if self.period_s is not None:
            t = self.t_s[0] + np.mod(t - self.t_s[0], self.period_s)
        # right-continuous: use the last knot at a repeated time
        idx = np.searchsorted(self.t_s, t, side="right")
        idx = np.clip(idx, 1, self.t_s.size - 1)
        t0, t1 = self.t_s[idx - 1], self.t_s[idx]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(t1 > t0, (t - t0) / (t1 - t0), 1.0)
        w = np.clip(w, 0.0, 1.0)
        return (self.a_left[idx - 1] + w * (self.a_left[idx] - self.a_left[idx - 1]),
                self.a_right[idx - 1] + w * (self.a_right[idx] - self.a_right[idx - 1]))

    def mirrored(self) -> Gait:
        """Swap the sides: the phase order reversed, which by the robot's mirror symmetry
        moves it the opposite way (this is what the firmware's direction flag does)."""
        return Gait(self.t_s, self.a_right, self.a_left, self.period_s, self.name + "-mirrored")

    def time_reversed(self) -> Gait:
        """Traverse the same shape-space loop backwards: A_rev(t) = A(T - t)."""
        t = self.t_s[-1] + self.t_s[0] - self.t_s[::-1]
        return Gait(t, self.a_left[::-1], self.a_right[::-1], self.period_s,
                    self.name + "-time-reversed")

    def repeat(self, cycles: int) -> Gait:
        if self.period_s is None:
            raise GaitError("only a periodic gait can be repeated")
        if cycles < 1:
            raise GaitError("cycles must be >= 1")
        n = self.t_s.size
        t = np.concatenate([self.t_s[: n - 1] + k * self.period_s for k in range(cycles)]
                           + [self.t_s[-1:] + (cycles - 1) * self.period_s])
        al = np.concatenate([self.a_left[: n - 1]] * cycles + [self.a_left[-1:]])
        ar = np.concatenate([self.a_right[: n - 1]] * cycles + [self.a_right[-1:]])
        return Gait(t, al, ar, None, f"{self.name}x{cycles}")

    @classmethod
    def from_samples(cls, t_s, a_left, a_right, name: str = "sampled") -> Gait:
        """A measured A(t): linear between samples (negatives from fit noise are an error)."""
        return cls(np.asarray(t_s, float), np.asarray(a_left, float),
                   np.asarray(a_right, float), None, name)


@dataclass(frozen=True)
class Trapezoid:
    """The paper's asymmetric trapezoid (Fig. 6b): per side, ramp up over rise_time_s, hold
    until actuation_time_s, then drop over fall_time_s (0: a step, the current cut off). The
    second side starts phase_shift_s after the first. direction +1 leads with the left SMA,
    -1 with the right (the mirrored gait)."""

    actuation_time_s: float = 4.0
    rise_time_s: float = 2.0
    phase_shift_s: float = 2.0
    period_s: float = 12.0
    amplitude: float = 0.75
    fall_time_s: float = 0.0
    direction: int = 1

    def __post_init__(self) -> None:
        vals = (self.actuation_time_s, self.rise_time_s, self.phase_shift_s, self.period_s,
                self.amplitude, self.fall_time_s)
        if not all(np.isfinite(v) for v in vals):
            raise GaitError("trapezoid parameters must be finite")
        if self.rise_time_s <= 0 or self.actuation_time_s <= 0 or self.period_s <= 0:
            raise GaitError("rise, actuation time and period must be > 0")
        if self.fall_time_s < 0 or self.phase_shift_s < 0 or self.amplitude < 0:
            raise GaitError("fall time, phase shift and amplitude must be >= 0")
        if self.rise_time_s > self.actuation_time_s:
            raise GaitError(f"rise time ({self.rise_time_s} s) exceeds the actuation time "
                            f"({self.actuation_time_s} s)")
        end = self.phase_shift_s + self.actuation_time_s + self.fall_time_s
        if end > self.period_s + 1e-12:
            raise GaitError(f"the second side is still on at {end} s, after the period "
                            f"({self.period_s} s): lengthen the period or shorten the phases")
        if self.direction not in (1, -1):
            raise GaitError("direction must be +1 or -1")

    def side(self, start_s: float) -> list[tuple[float, float]]:
        a, r, on, f = self.amplitude, self.rise_time_s, self.actuation_time_s, self.fall_time_s
        return [(start_s, 0.0), (start_s + r, a), (start_s + on, a), (start_s + on + f, 0.0)]

    def gait(self) -> Gait:
        first, second = self.side(0.0), self.side(self.phase_shift_s)
        t, a, b = _merge(first, second, self.period_s)
        g = Gait(t, a, b, self.period_s, "trapezoid")
        return g if self.direction == 1 else g.mirrored()


def _merge(p: list[tuple[float, float]], q: list[tuple[float, float]], period: float):
    """Merge two piecewise-linear signals (knots may repeat a time for a step) on [0, period]."""
    def limits(knots, t):
        """(left limit, right limit) of the signal at time t."""
        ts = [k[0] for k in knots]
        vs = [k[1] for k in knots]
        at = [i for i, x in enumerate(ts) if x == t]
        if at:  # a knot time: a step when several knots share it
            return vs[at[0]], vs[at[-1]]
        if t < ts[0]:
            return vs[0], vs[0]
        if t > ts[-1]:
            return vs[-1], vs[-1]
        lo = max(i for i, x in enumerate(ts) if x <= t)
        hi = min(i for i, x in enumerate(ts) if x >= t)
        w = (t - ts[lo]) / (ts[hi] - ts[lo])
        v = vs[lo] + w * (vs[hi] - vs[lo])
        return v, v

    times = sorted({k[0] for k in p} | {k[0] for k in q} | {0.0, period})
    out_t, out_a, out_b = [], [], []
    for t in times:
        (a_minus, a_plus), (b_minus, b_plus) = limits(p, t), limits(q, t)
        out_t.append(t)
        out_a.append(a_minus)
        out_b.append(b_minus)
        if (a_plus, b_plus) != (a_minus, b_minus):
            out_t.append(t)
            out_a.append(a_plus)
            out_b.append(b_plus)
    return np.array(out_t), np.array(out_a), np.array(out_b)
