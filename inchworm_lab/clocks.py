"""The project's clock maps: one clock against another.

* `ClockSync`: the board's µs against the host's ns, fitted live from the telemetry's arrival
  stamps, as the line under every stamp nearest them (the driver keeps one; a replay refits
  one from the recorded telemetry). Every board time in a session goes to the session clock
  through it.
* `match_edges` -> `TimeMap`: a camera's video time against the board's time from the same
  LED's edges seen in the frames and reported by the board (fitted by least squares over
  matched edge pairs; the pairing tries each board edge as the partner of the first video
  edge and keeps the offset that matches the most edges within `tol_s`, so a missing or
  extra edge on either side is tolerated). The run's camera latency and `track
  --board-edges` both come from it.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from .errors import InchwormError

#: ClockSync refits after this many new samples (once it holds 4x as many)
REFIT_EVERY = 10


class ClockError(InchwormError, RuntimeError):
    """A clock map that cannot be made yet (too few samples, a clock that did not move)."""


class ClockSync:
    """Board µs against host ns: offset and drift over the recent samples, the line under
    them all nearest them (`lower_line`: each sample's host stamp is late by the transport
    delay, never early).

    Thread-safe (the reader thread adds while others fit). A board time that goes backwards
    without wrapping is a board reset: the model starts again from the samples after it."""

    def __init__(self, keep: int = 2000) -> None:
        self.samples: deque[tuple[int, int]] = deque(maxlen=keep)
        self._last_raw: int | None = None
        self._wraps = 0
        self.resets = 0
        self._lock = threading.Lock()
        self._version = 0                     # samples added or cleared so far
        #: (version, resets, model) of the last fit
        self._fitted: tuple[int, int, tuple[int, int, float, float]] | None = None

    def unwrap(self, raw_us: int) -> int:
        with self._lock:
            if self._last_raw is not None and raw_us < self._last_raw:
                if raw_us < self._last_raw - (1 << 31):
                    self._wraps += 1          # the 32-bit µs counter wrapped (71.6 min)
                else:                         # time went back: the board restarted
                    self._wraps = 0
                    self.samples.clear()
                    self._version += 1
                    self.resets += 1
            self._last_raw = raw_us
            return raw_us + (self._wraps << 32)

    def add(self, board_us: int, host_ns: int) -> None:
        with self._lock:
            self.samples.append((board_us, host_ns))
            self._version += 1

    def _model(self) -> tuple[int, int, float, float]:
        """(host ns, board µs) of the first sample, the fitted offset (ns) and slope (ns/µs)
        relative to it: fitted on differences, so nanosecond epochs keep their precision;
        refitted once REFIT_EVERY samples came since the last fit (at once while the window
        is short, or after a reset): a run asks for it every frame, and a refit over the
        window's 2,000 samples cost a frame's budget, while ten more samples move a map fitted
        on hundreds by far less than their jitter."""
        with self._lock:
            version, resets = self._version, self.resets
            fit = self._fitted
            if fit is not None and fit[1] == resets and (
                    fit[0] == version or (version - fit[0] < REFIT_EVERY
                                          and len(self.samples) >= 4 * REFIT_EVERY)):
                return fit[2]
            samples = list(self.samples)
        if len(samples) < 2:
            raise ClockError("not enough telemetry to estimate the board clock")
        b0, h0 = samples[0]
        b = np.array([s[0] - b0 for s in samples], dtype=float)
        h = np.array([s[1] - h0 for s in samples], dtype=float)
        if np.ptp(b) == 0:
            raise ClockError("the board clock has not advanced between telemetry samples")
        slope, intercept = lower_line(b, h)
        model = (h0, b0, intercept, slope)
        with self._lock:
            if self._version == version:
                self._fitted = (version, resets, model)
        return model

    def fit(self) -> tuple[float, float]:
        """(host_ns at board_us = 0, drift in ppm of the board clock against the host)."""
        h0, b0, intercept, slope = self._model()
        return h0 + intercept - slope * b0, (slope / 1000.0 - 1.0) * 1e6

    def to_host_ns(self, board_us: int) -> int:
        h0, b0, intercept, slope = self._model()
        return h0 + int(round(intercept + slope * (board_us - b0)))

    def host_ns_or_none(self, board_us: int) -> int | None:
        """to_host_ns, or None while there is no map yet (a cycle that cannot be placed)."""
        try:
            return self.to_host_ns(board_us)
        except ClockError:
            return None


def lower_line(b: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    """(slope, intercept) of the line under every sample (b, h) that is nearest them in all:
    the edge of their lower convex hull over the samples' mean b. A host stamp is late by the
    transport and the reader's delay, never early, so the line under all samples with the
    least total delay is the map; unlike a least-squares fit moved down to the least-delayed
    sample, its slope is not tilted by delays that change over the window (a loaded host's
    bursts: a 3.2 s cycle came out 3.17-3.22 s long on the firmware-in-the-loop board).
    Exact where the samples at the window's two ends came without delay."""
    order = np.lexsort((h, b))
    b, h = b[order], h[order]
    keep = np.ones(b.size, bool)
    keep[1:] = b[1:] != b[:-1]  # of equal board times, the earliest host stamp
    b, h = b[keep], h[keep]
    hull: list[int] = []
    for i in range(b.size):  # Andrew's monotone chain, lower half
        while len(hull) >= 2:
            j, k = hull[-2], hull[-1]
            if (b[k] - b[j]) * (h[i] - h[j]) - (h[k] - h[j]) * (b[i] - b[j]) <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    hb = b[hull]
    e = int(np.clip(np.searchsorted(hb, float(np.mean(b)), side="right") - 1, 0, len(hull) - 2))
    j, k = hull[e], hull[e + 1]
    slope = float((h[k] - h[j]) / (b[k] - b[j]))
    return slope, float(h[j] - slope * b[j])


class SyncError(InchwormError, ValueError):
    """LED edges that cannot be matched between the video and the board."""


@dataclass(frozen=True)
class TimeMap:
    """One clock against another from matched events: other_s = scale * own_s + offset_s."""

    scale: float
    offset_s: float
    drift_ppm: float               # (scale - 1) * 1e6
    matched_edges: int
    residual_rms_s: float

    def __call__(self, video_s):
        return self.scale * np.asarray(video_s, float) + self.offset_s


def match_edges(video_s, board_s, tol_s: float = 0.05) -> TimeMap:
    """Map video time to board time from rising edges of the same LED (seconds)."""
    v, b = np.sort(np.asarray(video_s, float)), np.sort(np.asarray(board_s, float))
    if v.size < 2 or b.size < 2:
        raise SyncError(f"need at least 2 LED edges on each side (video {v.size}, "
                         f"board {b.size})")
    best: tuple[float, list[tuple[int, int]]] | None = None
    for first in range(min(b.size, 8)):
        offset = b[first] - v[0]
        pairs = _pairs(v + offset, b, tol_s)
        if best is None or len(pairs) > len(best[1]):
            best = (offset, pairs)
    assert best is not None  # b.size >= 2: the loop ran
    offset, pairs = best
    if len(pairs) < 2:
        raise SyncError("LED edges do not match: check that the video and the board log are "
                         "of the same run")
    for _ in range(3):  # refit and re-pair with the refined map
        vi = np.array([v[i] for i, _ in pairs])
        bj = np.array([b[j] for _, j in pairs])
        scale, off = np.polyfit(vi, bj, 1)
        pairs = _pairs(scale * v + off, b, tol_s)
    vi = np.array([v[i] for i, _ in pairs])
    bj = np.array([b[j] for _, j in pairs])
    scale, off = np.polyfit(vi, bj, 1)
    res = bj - (scale * vi + off)
    return TimeMap(float(scale), float(off), (float(scale) - 1.0) * 1e6, len(pairs),
                   float(np.sqrt(np.mean(res ** 2))))


def _pairs(v_mapped: np.ndarray, b: np.ndarray, tol_s: float) -> list[tuple[int, int]]:
    j = np.clip(np.searchsorted(b, v_mapped), 1, b.size - 1)
    nearest = np.where(np.abs(b[j - 1] - v_mapped) <= np.abs(b[j] - v_mapped), j - 1, j)
    out, used = [], set()
    for i, k in enumerate(nearest):
        if abs(b[k] - v_mapped[i]) <= tol_s and k not in used:
            used.add(int(k))
            out.append((i, int(k)))
    return out
