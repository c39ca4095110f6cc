"""Video time against board time: LED edges seen by the camera matched to the LED edges the
board reported, and dropped or duplicated frames.

The mapping board_s = scale * video_s + offset is fitted by least squares over matched edge
pairs; the pairing is chosen by trying each board edge as the partner of the first video edge
and keeping the offset that matches the most edges within `tol_s` (a missing or extra edge on
either side is tolerated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InchwormError


class SyncError(InchwormError, ValueError):
    """LED edges that cannot be matched between the video and the board."""


@dataclass(frozen=True)
class TimeMap:
    scale: float
    offset_s: float
    matched: int
    residual_rms_s: float

    def __call__(self, video_s):
        return self.scale * np.asarray(video_s, float) + self.offset_s

    @property
    def drift_ppm(self) -> float:
        return (self.scale - 1.0) * 1e6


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
    return TimeMap(float(scale), float(off), len(pairs), float(np.sqrt(np.mean(res ** 2))))


def _pairs(v_mapped: np.ndarray, b: np.ndarray, tol_s: float) -> list[tuple[int, int]]:
    j = np.clip(np.searchsorted(b, v_mapped), 1, b.size - 1)
    nearest = np.where(np.abs(b[j - 1] - v_mapped) <= np.abs(b[j] - v_mapped), j - 1, j)
    out, used = [], set()
    for i, k in enumerate(nearest):
        if abs(b[k] - v_mapped[i]) <= tol_s and k not in used:
            used.add(int(k))
            out.append((i, int(k)))
    return out


@dataclass(frozen=True)
class FrameTiming:
    dropped: int                # frames missing from gaps in the timestamps
    duplicated: list[int]       # indices of frames identical to the previous one
    interval_s: float


def frame_timing(t_s, frames=None) -> FrameTiming:
    """Dropped frames from timestamp gaps (> 1.5 median intervals); duplicated frames as
    repeated timestamps or, given the frames, pixel-identical consecutive frames."""
    t = np.asarray(t_s, float)
    dt = np.diff(t)
    if dt.size == 0:
        return FrameTiming(0, [], float("nan"))
    interval = float(np.median(dt[dt > 0])) if np.any(dt > 0) else float("nan")
    gaps = dt[dt > 1.5 * interval]
    dropped = int(np.sum(np.round(gaps / interval) - 1))
    dup = {int(i) + 1 for i in np.flatnonzero(dt <= 0)}
    if frames is not None:
        for i in range(1, len(frames)):
            if np.array_equal(frames[i], frames[i - 1]):
                dup.add(i)
    return FrameTiming(dropped, sorted(dup), interval)
