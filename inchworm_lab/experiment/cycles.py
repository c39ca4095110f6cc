"""Gait cycles from the board's LED edges, and the per-cycle comparison (the paper's Figs.
8-9): the displacement the camera measured beside the model's two predictions.

The gait is board-timed: the first cycle starts at the leading side's first LED rising edge,
and each cycle spans exactly its own gait's period (a controller may change the gait from one
cycle to the next: `set_gait`). Board µs go to the session clock through a clock map (the
driver's live one, or one refitted from recorded telemetry in a replay). A cycle is summed up
once a fitted frame lies past its end; the foot position at its bounds is interpolated
between fitted frames.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .. import events as ev
from ..model.command import GaitCommand
from ..model.locomotion import Locomotion
from .control import CycleResult
from .predict import OpenLoopPrediction, displacement_between


class CycleBook:
    def __init__(self, loc: Locomotion, prediction: OpenLoopPrediction,
                 to_host_ns: Callable[[int], int | None],
                 twin_delta: Callable[[int, int], float] | None = None):
        self.loc, self.prediction = loc, prediction
        self.cycles = len(prediction.gaits)
        self.to_host_ns, self.twin_delta = to_host_ns, twin_delta
        self.lead = prediction.gaits[0].lead
        self.first_us: int | None = None
        self.t: list[int] = []
        self.foot: list[float] = []
        self.a: list[tuple[float, float, float, float]] = []   # A_L, A_R and their sigmas
        self.done: list[ev.CycleSummary] = []

    @property
    def gaits(self) -> list[GaitCommand]:
        """The gait of each cycle (index k - 1)."""
        return self.prediction.gaits

    def set_gait(self, from_cycle: int, gait: GaitCommand) -> None:
        """The board runs `gait` from cycle `from_cycle` (1-based) on."""
        if from_cycle <= len(self.done):
            raise ValueError(f"cycle {from_cycle} is over: its gait cannot change")
        self.prediction.set_gait(from_cycle, gait)

    def edge(self, board_us: int, led: int, level: int) -> None:
        if self.first_us is None and led == self.lead and level == 1:
            self.first_us = board_us

    def frame(self, f: ev.Frame) -> None:
        if f.fit_ok:
            self.t.append(f.t_ns)
            self.foot.append(f.foot_x_mm)
            self.a.append((f.a_left, f.a_right, f.sigma_a_left, f.sigma_a_right))

    def bounds_us(self, k: int) -> tuple[int, int]:
        assert self.first_us is not None
        start = self.first_us + 1000 * sum(g.period_ms for g in self.gaits[:k - 1])
        return start, start + 1000 * self.gaits[k - 1].period_ms

    def ready(self, frame_ns: int) -> list[ev.CycleSummary]:
        """Summaries of the cycles the fitted frames now cover (one frame past the end)."""
        out = []
        while self.first_us is not None and len(self.done) < self.cycles:
            k = len(self.done) + 1
            end_ns = self.to_host_ns(self.bounds_us(k)[1])
            if end_ns is None or not self.t or self.t[-1] < end_ns + frame_ns:
                break
            out.append(self.summary(k, complete=True))
        return out

    def partial(self) -> ev.CycleSummary | None:
        """The cycle in progress, up to the last fitted frame (a run that ended inside it)."""
        if self.first_us is None or not self.t or len(self.done) >= self.cycles:
            return None
        return self.summary(len(self.done) + 1, complete=False)

    def _span_ns(self, k: int, complete: bool) -> tuple[int, int]:
        s_ns, e_ns = (self.to_host_ns(b) for b in self.bounds_us(k))
        if s_ns is None or e_ns is None:  # no clock map yet: the cycle cannot be placed
            s_ns = e_ns = self.t[-1] if self.t else 0
        if not complete and self.t:
            e_ns = min(e_ns, self.t[-1])
        return s_ns, e_ns

    def summary(self, k: int, complete: bool) -> ev.CycleSummary:
        s_us, e_us = self.bounds_us(k)
        s_ns, e_ns = self._span_ns(k, complete)
        nan = float("nan")
        measured = predicted = nan
        t = np.array(self.t, dtype=np.int64)
        if t.size >= 2 and t[0] <= s_ns < e_ns:
            rel = (t - s_ns) / 1e9
            span = (e_ns - s_ns) / 1e9
            x = np.array(self.foot)
            measured = float(np.interp(span, rel, x) - np.interp(0.0, rel, x))
            a = np.array(self.a)
            predicted = float(displacement_between(self.loc, rel, a[:, 0], a[:, 1],
                                                   np.array([0.0, span]))[0])
        twin = self.twin_delta(s_us, e_us) if self.twin_delta is not None else nan
        s = ev.CycleSummary(e_ns, k, s_ns, e_ns, measured, self.prediction.cycle_mm(k),
                            predicted, twin, complete)
        self.done.append(s)
        return s

    def result(self, summary: ev.CycleSummary, faults: int) -> CycleResult:
        """What cycle `summary.cycle` did, for a controller: its gait and measured A(t)."""
        k = summary.cycle
        t = np.array(self.t, dtype=np.int64)
        inside = (t >= summary.start_ns) & (t <= summary.end_ns)
        a = np.array(self.a).reshape(-1, 4)[inside]
        return CycleResult(summary, self.gaits[k - 1], (t[inside] - summary.start_ns) / 1e9,
                           a[:, 0], a[:, 1], a[:, 2], a[:, 3], faults, self.cycles - k)
