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
from scipy import ndimage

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


# -- finding the sync LEDs in a video ---------------------------------------------------------
#: the least brightness step (8-bit levels) between an LED's dark and lit states
LED_MIN_CONTRAST = 40
#: frames the LED search reads from the start of a video (20 s at 30 fps: over a gait period)
LED_SEARCH_FRAMES = 600
#: round changing blobs followed through the second pass, the most changed first
LED_MAX_CANDIDATES = 64


@dataclass(frozen=True)
class LedSearch:
    """What find_led_discs found: the discs (x, y, r) px, left to right in the image, or none
    (with the reason), and how many round blobs changed enough to be considered."""

    discs_px: tuple
    candidates: int
    frames: int
    reason: str


def _brightest(img: np.ndarray) -> np.ndarray:
    """Grey as it is; a colour frame's brightest channel (an LED of any colour saturates one)."""
    return img if img.ndim == 2 else img.max(axis=2)


def find_led_discs(frames, count: int = 2) -> LedSearch:
    """The sync LEDs of a video: fixed, round discs whose pixels all switch together between a
    dark and a lit level. A marker's path changes brightness too, but only the part of it the
    marker covers is lit at a time; a lighting flicker is not a small disc.

    `frames()` returns a fresh iterator over the same frames each call (two passes: the
    per-pixel brightness range, then, for each round blob of range >= LED_MIN_CONTRAST, the
    fraction of its pixels above their mid-level in every frame). A blob is an LED when it was
    seen lit (>= 80% of its pixels) and dark (<= 20%) and is rarely in between (the mean of
    min(f, 1 - f) below 0.1). Returns exactly `count` discs, or none with the reason."""
    lo = hi = None
    n = 0
    for img in frames():
        g = _brightest(np.asarray(img))
        if lo is None or hi is None:
            lo, hi = g.copy(), g.copy()
        elif g.shape != lo.shape:
            return LedSearch((), 0, n, f"the frame size changed at frame {n}")
        else:
            np.minimum(lo, g, out=lo)
            np.maximum(hi, g, out=hi)
        n += 1
    if n < 2 or lo is None or hi is None:
        return LedSearch((), 0, n, "fewer than two frames to compare")
    rng = hi.astype(np.int16) - lo.astype(np.int16)
    mask = rng >= LED_MIN_CONTRAST
    lab, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    blobs = []
    for i, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        h, w = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        ys, xs = np.nonzero(lab[sl] == i)
        area = ys.size
        # round: square box, and the blob fills most of the disc it spans
        if area < 4 or area > 0.01 * mask.size or not 0.6 <= w / h <= 1 / 0.6 \
                or area < 0.6 * np.pi * (0.5 * max(w, h)) ** 2:
            continue
        ys, xs = ys + sl[0].start, xs + sl[1].start
        mid = 0.5 * (lo[ys, xs].astype(float) + hi[ys, xs])
        blobs.append((ys, xs, mid))
    if not blobs:
        return LedSearch((), 0, n, f"no round blob changed by {LED_MIN_CONTRAST} levels or more")
    # the second pass reads every candidate in every frame: the LED_MAX_CANDIDATES that
    # changed most (an LED's step is the largest of its surroundings)
    blobs.sort(key=lambda b: -float(np.mean(rng[b[0], b[1]])))
    blobs = blobs[:LED_MAX_CANDIDATES]
    lit: list[list[float]] = [[] for _ in blobs]
    for img in frames():
        g = _brightest(np.asarray(img))
        for (ys, xs, mid), f in zip(blobs, lit, strict=True):
            f.append(float(np.mean(g[ys, xs] > mid)))
    found = []
    for (ys, xs, _), f in zip(blobs, lit, strict=True):
        fr = np.array(f)
        if fr.max() >= 0.8 and fr.min() <= 0.2 and np.mean(np.minimum(fr, 1 - fr)) < 0.1:
            wts = rng[ys, xs].astype(float)
            # the radius at half the step: the anti-aliased rim belongs half to the disc
            half = int(np.count_nonzero(wts >= 0.5 * wts.max()))
            found.append((float(np.average(xs, weights=wts)), float(np.average(ys, weights=wts)),
                          float(np.sqrt(half / np.pi))))
    if len(found) != count:
        return LedSearch((), len(blobs), n,
                         f"{len(found)} discs switched on and off together where {count} sync "
                         f"LEDs were expected (of {len(blobs)} round blobs that changed); give "
                         "them as --leds")
    found.sort()
    return LedSearch(tuple(found), len(blobs), n,
                     f"{count} discs switched on and off together in {n} frames")
