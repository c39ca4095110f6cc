"""The project's clock maps: one clock against another.

* `match_edges` -> `TimeMap`: a camera's video time against the board's time from the same
  LED's edges seen in the frames and reported by the board (fitted by least squares over
  matched edge pairs; the pairing tries each board edge as the partner of the first video
  edge and keeps the offset that matches the most edges within `tol_s`, so a missing or
  extra edge on either side is tolerated). The run's camera latency and `track
  --board-edges` both come from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InchwormError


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
