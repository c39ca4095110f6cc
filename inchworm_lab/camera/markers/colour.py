"""Proposing the markers' colour from one frame (`markers --learn`): the named colour whose
`count` most marker-like blobs stand out most."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .locate import detect
from .spec import PRESETS, MarkerSpec, MarkerSpecError, _colour_difference

# -- proposing a colour from one frame (markers --learn) -------------------------------------
#: a marker-like blob: its colour's second moments at most this elongated (sqrt of the
#: eigenvalue ratio; a disc on a pixel grid, JPEG-blurred, reads 1.0-1.45 on the real frames)
LEARN_MAX_ELONGATION = 1.8
#: ... and isolated: the colour on a ring at 2-2.5 radii at most half of that in its core (a
#: piece of a larger patch of the colour is not)
LEARN_MIN_ISOLATION = 0.5
#: ... and distinct: its core's colour excess at least this many 8-bit levels, and at least
#: LEARN_NOISE_SIGMAS robust noise sigmas of the colour difference over the frame (noise
#: peaks of another colour's score reach 4.4 levels at a noise of 2)
LEARN_MIN_LEVEL = 8.0
LEARN_NOISE_SIGMAS = 4.0


@dataclass(frozen=True)
class ColourCandidate:
    """One named colour's showing on a frame: the blobs it found, how many of them look like
    markers (round and isolated), and the count-th best marker's colour excess (0: fewer)."""

    colour: str
    blobs: int
    marker_like: int
    contrast: float
    centres_px: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class ColourProposal:
    colour: str
    centres_px: np.ndarray
    candidates: list[ColourCandidate]


def _shape_of(score: np.ndarray, x: float, y: float, r: float) -> tuple[float, float, float]:
    """(elongation, isolation, core level) of the colour score around a blob."""
    h = max(3, math.ceil(2.5 * r) + 1)
    ix, iy = int(round(x)), int(round(y))
    if ix - h < 0 or iy - h < 0 or ix + h >= score.shape[1] or iy + h >= score.shape[0]:
        return math.inf, 0.0, 0.0  # cut by the frame's edge
    win = score[iy - h:iy + h + 1, ix - h:ix + h + 1].astype(float)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    d = np.hypot(xx - (x - ix), yy - (y - iy))
    core = float(win[d <= max(r, 1.0)].mean())
    ring_px = (d >= 2 * r) & (d <= 2.5 * r + 1)
    ring = float(win[ring_px].mean())
    if core <= 0:
        return math.inf, 0.0, 0.0
    wts = np.clip(win - ring, 0, None) * (d <= 2 * r)
    tot = wts.sum()
    if tot <= 0:
        return math.inf, 0.0, core
    mx, my = (wts * xx).sum() / tot, (wts * yy).sum() / tot
    cov = np.cov(np.stack([xx.ravel() - mx, yy.ravel() - my]), aweights=wts.ravel(), bias=True)
    lo, hi = np.linalg.eigvalsh(cov)
    return math.sqrt(hi / max(lo, 1e-12)), 1.0 - ring / core, core


def propose_colour(image: np.ndarray, count: int, min_area_px: int = 6,
                   max_area_px: int = 5000) -> ColourProposal:
    """The named colour (PRESETS) whose `count` most marker-like blobs are the most distinct:
    each colour's blobs (the colour range, or the small-marker filter where that finds fewer
    than `count`) are kept where round (elongation <= LEARN_MAX_ELONGATION), isolated
    (LEARN_MIN_ISOLATION) and distinct (LEARN_MIN_LEVEL, LEARN_NOISE_SIGMAS) on the colour
    score; among the colours with at least `count` such blobs, the one whose count-th
    strongest is strongest. Raises MarkerSpecError, with every
    colour's showing, where none qualifies."""
    if image is None or image.ndim != 3:
        raise MarkerSpecError("--learn needs a colour image")
    cands = []
    px = image.astype(np.float32)
    for name in PRESETS:
        spec = MarkerSpec.parse(name, count=count, min_area_px=min_area_px,
                                max_area_px=max_area_px)
        det = detect(image, spec)
        diff = _colour_difference(px, spec)
        score = np.maximum(diff, 0.0)  # colour_score
        sigma = 1.4826 * float(np.median(np.abs(diff - np.median(diff))))
        level = max(LEARN_MIN_LEVEL, LEARN_NOISE_SIGMAS * sigma)
        good = []
        for (x, y), a in zip(det.centres_px, det.areas_px, strict=True):
            el, iso, core = _shape_of(score, x, y, max(math.sqrt(max(a, 3.0) / math.pi), 1.2))
            if el <= LEARN_MAX_ELONGATION and iso >= LEARN_MIN_ISOLATION and core >= level:
                good.append((core, x, y))
        good.sort(reverse=True)
        best = good[:count]
        cands.append(ColourCandidate(
            name, det.count, len(good), float(best[-1][0]) if len(good) >= count else 0.0,
            np.array(sorted((x, y) for _, x, y in best), float).reshape(-1, 2)))
    ok = [c for c in cands if c.contrast > 0]
    if not ok:
        table = "; ".join(f"{c.colour}: {c.marker_like} of {c.blobs} blobs marker-like"
                          for c in cands)
        raise MarkerSpecError(f"no colour shows {count} round, isolated markers ({table}); "
                              "check --count and the marker sizes (--min-area/--max-area), "
                              "or give the colour as H,S,V-H,S,V")
    pick = max(ok, key=lambda c: c.contrast)
    return ColourProposal(pick.colour, pick.centres_px, cands)
