"""The sync marks in a video: dropped or duplicated frames, and where the sync LEDs are.
(Video time against board time from the LEDs' edges is `clocks.match_edges`.)"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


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
