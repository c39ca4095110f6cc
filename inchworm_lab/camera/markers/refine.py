"""A blob's centre measured finely: re-centred on the background-subtracted intensity, or a
least-squares disc fit at the noise limit (disc.fit_disc), or a blurred disc
(disc.fit_blurred_disc) where the lens blurs; compiled where the detectors call it."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import disc
from ..disc import FIT_ITERS, FIT_PAD_PX, fit_disc
from .spec import Detection, MarkerSpec, _intensity, _is_grey

#: refinement: window radius = blob radius + this, background ring this much wider (px), and
#: how many times it re-centres
REFINE_PAD_PX, RING_PX = 0.5, 1.0
REFINE_ITERS = 2


@njit(cache=True)
def _refine(img, cx, cy, r, iters):
    """The centroid of (I - B)+ over the disc of radius r around (cx, cy), B the median of
    the ring r < d <= r + RING_PX, re-centred `iters` times. The thresholded centroid leans
    towards whichever side of the marker's anti-aliased edge is brighter (and loses the
    edge's faint half to the threshold); subtracting the surround and keeping the whole edge
    removes most of that. Unchanged where the ring leaves the image."""
    h, w = img.shape[0], img.shape[1]
    ro = r + RING_PX
    ring = np.empty(int(4 * (ro + 2) * (ro + 2)) + 8)
    for _ in range(iters):
        x0, x1 = int(math.floor(cx - ro)), int(math.ceil(cx + ro))
        y0, y1 = int(math.floor(cy - ro)), int(math.ceil(cy + ro))
        if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h:
            return cx, cy
        n = 0
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                d2 = (x - cx) ** 2 + (y - cy) ** 2
                if r * r < d2 <= ro * ro:
                    ring[n] = img[y, x]
                    n += 1
        if n == 0:
            return cx, cy
        b = np.median(ring[:n])
        tw = 0.0
        sx = 0.0
        sy = 0.0
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                if (x - cx) ** 2 + (y - cy) ** 2 <= r * r:
                    v = img[y, x] - b
                    if v > 0:
                        tw += v
                        sx += v * x
                        sy += v * y
        if tw <= 0:
            return cx, cy
        cx, cy = sx / tw, sy / tw
    return cx, cy


@njit(cache=True)
def _subpixel(img, cx, cy, r, mode):
    """The centre of the blob at centroid (cx, cy), radius r (from its area), by `mode`
    (SUBPIXEL): the centroid itself, _refine, or the disc fit (_refine where the fit
    fails)."""
    if mode == 0:
        return cx, cy
    if mode == 2:
        fx, fy, _, _, _, ok = fit_disc(img, cx, cy, r, FIT_ITERS)
        if ok:
            return fx, fy
    return _refine(img, cx, cy, r + REFINE_PAD_PX, REFINE_ITERS)


def _deblurred(image: np.ndarray, spec: MarkerSpec, det: Detection, offset) -> Detection:
    """With spec.blur_px, each centre refitted as a blurred disc (image a view at `offset`);
    a centre whose fit fails keeps its sharp estimate."""
    if spec.blur_px <= 0 or spec.subpixel != "fit" or not det.count:
        return det
    radii = np.sqrt(np.maximum(det.areas_px, 1.0) / np.pi)
    out = det.centres_px - np.asarray(offset, float)
    _refit_blurred(image, spec, out, radii)
    return Detection(out + np.asarray(offset, float), det.areas_px, det.rejected)


def _fit_intensity(image: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """What the blurred-disc fit reads: the grey level, or a colour marker's intensity."""
    return (image.astype(np.float64) if _is_grey(image, spec)
            else _intensity(image, spec).astype(np.float64))


def _refit_blurred(image: np.ndarray, spec: MarkerSpec, centres: np.ndarray,
                   radii: np.ndarray):
    """disc.fit_blurred_disc of each centre (in place; NaN rows and failed fits left), each on
    the intensity of just the box the fit reads (r + 3 s + 1.5 px around the start, and a
    pixel more): converting the whole frame to float (HSV for colour) cost more than the fits
    of a few markers. A box cut by the frame's edge fails as the fit on the whole frame does."""
    blur = spec.blur_px
    reach = 3.0 * math.sqrt(blur * blur + disc.BOX_VAR) + 1.5
    h, w = image.shape[:2]
    for i in range(centres.shape[0]):
        x, y = centres[i]
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        r = max(radii[i], 0.8)
        bx0, by0 = max(math.floor(x - r - reach) - 1, 0), max(math.floor(y - r - reach) - 1, 0)
        bx1, by1 = min(math.ceil(x + r + reach) + 2, w), min(math.ceil(y + r + reach) + 2, h)
        if bx1 <= bx0 or by1 <= by0:
            continue
        inten = _fit_intensity(image[by0:by1, bx0:bx1], spec)
        fx, fy, _, _, _, ok = disc.fit_blurred_disc(inten, x - bx0, y - by0, r, blur,
                                                    BLUR_ITERS, disc.GL_X, disc.GL_W)
        if ok:
            centres[i] = fx + bx0, fy + by0


#: Gauss-Newton iterations of the blurred-disc fit (it stops at 1e-5 px steps)
BLUR_ITERS = 8


@njit(cache=True)
def _subpixel_many(image, centres, radii, mode):
    """_subpixel of each centre (in place) on a grey image."""
    for i in range(centres.shape[0]):
        x, y = _subpixel(image, centres[i, 0], centres[i, 1], radii[i], mode)
        centres[i, 0], centres[i, 1] = x, y


def _subpixel_in(image: np.ndarray, spec: MarkerSpec, cx: float, cy: float, r: float,
                 mode: int):
    """_subpixel on the intensity of the region of `image` around (cx, cy) it reads."""
    m = int(np.ceil(r + max(RING_PX + REFINE_PAD_PX, FIT_PAD_PX))) + 3
    x0, y0 = max(int(cx) - m, 0), max(int(cy) - m, 0)
    region = _intensity(image[y0:int(cy) + m + 1, x0:int(cx) + m + 1], spec)
    rx, ry = _subpixel(region, cx - x0, cy - y0, r, mode)
    return rx + x0, ry + y0


def _windows_deblurred(image: np.ndarray, spec: MarkerSpec, out: np.ndarray) -> np.ndarray:
    """detect_windows' centres refitted as blurred discs (with spec.blur_px), the radius
    started from the spec's largest area (areas_for_radius' inverse)."""
    if spec.blur_px <= 0 or spec.subpixel != "fit":
        return out
    r0 = max(math.sqrt(spec.max_area_px / (3.0 * math.pi)) - 1.0, 0.8)
    _refit_blurred(image, spec, out, np.full(len(out), r0))
    return out
