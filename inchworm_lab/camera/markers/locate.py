"""Finding markers: the whole frame (a compiled strided scan and flood fill for grey frames,
OpenCV's contours for colour), small coloured markers in dark JPEG frames (a matched filter
on the colour score), and the model-predicted windows of a tracked frame; each blob's centre
then measured by refine.py as `MarkerSpec.subpixel` says."""

from __future__ import annotations

import math
import sys
import threading
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from numba import njit

from ...model.kernels import cache as kernel_cache
from .. import disc
from . import choose, refine
from .refine import (
    _deblurred,
    _subpixel,
    _subpixel_in,
    _subpixel_many,
    _windows_deblurred,
)
from .spec import (
    SUBPIXEL,
    Detection,
    MarkerSpec,
    MarkerSpecError,
    _blank,
    _intensity,
    _is_grey,
    _lit_channels,
    _ordered,
    _rejection,
    _threshold,
    _weights,
    _weights_of,
    candidate_mask,
    colour_score,
)

_CACHE_CHECKED = False


def _check_kernel_cache() -> None:
    """The kernels here and in refine.py compile refine's and disc.py's in: once per process,
    before the first kernel call (an import has no side effects), their cached machine code
    is checked against one stamp of those sources and dropped when any changed (the model's
    kernels' cache stamp, model/kernels/cache.py)."""
    global _CACHE_CHECKED
    if not _CACHE_CHECKED:
        _CACHE_CHECKED = True
        kernel_cache.stamp_package([sys.modules[__name__], refine], Path(__file__).parent,
                                  Path(disc.__file__))


def detect(image: np.ndarray, spec: MarkerSpec, roi: tuple[int, int, int, int] | None = None,
           blank: tuple = ()) -> Detection:
    """Markers in `image` (BGR or grey), optionally only inside roi = (x, y, w, h); `blank`
    discs (x, y, r), e.g. the sync LEDs, are ignored. Grey uint8 frames take one compiled
    strided scan (_detect_grey), colour frames OpenCV's contours (_detect_contours)."""
    if image is None or image.size == 0:
        raise MarkerSpecError("empty image")
    _check_kernel_cache()
    x0 = y0 = 0
    if roi is not None:
        x0, y0, w, h = (int(v) for v in roi)
        x0, y0 = max(x0, 0), max(y0, 0)
        image = image[y0:y0 + h, x0:x0 + w]
    if image.ndim == 2 and image.dtype == np.uint8:
        fast = _detect_grey(image, spec, x0, y0, blank)
        if fast is not None:
            return _deblurred(image, spec, fast, (x0, y0))
    found = _detect_contours(image, spec, x0, y0, blank)
    if spec.count and spec.hsv and image.ndim == 3:
        found = choose_set(image, spec, found, x0, y0, blank)
    return _deblurred(image, spec, found, (x0, y0))


#: the matched filter's strongest peaks, per marker wanted, that the set is chosen among
POOL_PEAKS = 6


def choose_set(image: np.ndarray, spec: MarkerSpec, found: Detection, x0: int = 0,
               y0: int = 0, blank: tuple = ()) -> Detection:
    """The spec.count markers of a colour frame (a view at offset x0, y0) chosen as a set
    (choose.py) from the colour range's blobs, and, where those give no clear set (fewer
    than count credible: markers too small or dim for their colour range, cores of 3 px in a
    dark JPEG; or an ambiguous one), from the matched-filter detector's peaks on the marker's
    own colour too. The candidates not chosen that the strength alone would have passed are
    listed as rejected with the reason; an ambiguous set is said so in
    `Detection.ambiguous`."""
    view = _blank(image, x0, y0, blank)
    count = int(spec.count or 0)
    c = found.centres_px - (x0, y0)
    radii = np.sqrt(np.maximum(found.areas_px, 1.0) / np.pi)
    cands = choose.measure(view, spec, c, radii)
    centres, areas = list(map(tuple, found.centres_px)), list(found.areas_px)
    pick = choose.choose(cands, count, choose.bandpass_noise(view, spec, c))
    if pick.ambiguous is not None:
        # the peaks too: a peak within a blob's radius of its centre is that blob, measured
        # by the peak's centroid as detect_small does where the blob is small (the filter is
        # matched to min_area_px), by the blob's own centre where it holds 4 min_area_px or
        # more (the filter splits a marker twice its radius into pieces)
        small = detect_small(image, replace(spec, count=POOL_PEAKS * count), x0, y0, blank)
        if small.count:
            near = np.linalg.norm(found.centres_px[:, None] - small.centres_px[None], axis=2)
            inside = near <= radii[:, None]
            big = found.areas_px >= 4 * spec.min_area_px
            blobs = [i for i in range(found.count) if big[i] or not inside[i].any()]
            peaks = np.flatnonzero(~(inside & big[:, None]).any(axis=0))
            r0 = np.full(len(peaks), max(math.sqrt(spec.min_area_px / math.pi), 1.0))
            sc = small.centres_px[peaks] - (x0, y0)
            cands = [cands[i] for i in blobs] + choose.measure(view, spec, sc, r0)
            centres = [centres[i] for i in blobs] + list(map(tuple, small.centres_px[peaks]))
            areas = [areas[i] for i in blobs] + list(small.areas_px[peaks])
            pick = choose.choose(cands, count, choose.bandpass_noise(
                view, spec, np.array([(k.x, k.y) for k in cands]).reshape(-1, 2)))
    chosen = set(pick.chosen)
    rejected = list(found.rejected)
    # the candidates that would have passed as markers by strength alone: each one not
    # credible at least as strong as the weakest chosen, and the 3 strongest credible ones
    # left out of the set (a long tail of noise peaks is not listed)
    weakest = min((cands[i].contrast for i in chosen), default=0.0)
    left = sorted((i for i in range(len(cands)) if i not in chosen),
                  key=lambda i: -cands[i].contrast)
    listed = [i for i in left if not cands[i].credible and cands[i].contrast >= weakest]
    listed += [i for i in left if cands[i].credible][:3]
    for i in sorted(listed, key=lambda i: -cands[i].contrast):
        k = cands[i]
        why = k.why_not() if not k.credible else "not in the chosen set"
        rejected.append({"centre_px": [float(centres[i][0]), float(centres[i][1])],
                         "area_px": int(areas[i]), "reason": why})
    idx = sorted(chosen)
    det = _ordered(np.array([centres[i] for i in idx], float).reshape(-1, 2),
                   np.array([areas[i] for i in idx], float), rejected)
    det.ambiguous = pick.ambiguous
    return det


#: the matched filter's noise threshold (in robust standard deviations of the filtered image)
SMALL_SIGMAS = 5.0


def detect_small(image: np.ndarray, spec: MarkerSpec, x0: int = 0, y0: int = 0,
                 blank: tuple = ()) -> Detection:
    """Small coloured markers (cores of 3 px and up) in a dark, compressed colour frame:
    the colour score (colour_score) through a bandpass matched to the smallest marker
    (Gaussian of sigma r/2 less a wide background, as trackpy does), local maxima above
    SMALL_SIGMAS robust noise sigmas, the `count` strongest kept. Each centre is the
    intensity-weighted centroid, in a disc, of the marker colour's own channel (bandpassed:
    it holds the marker's white-hot core, which the colour score misses), iterated. A weaker
    peak than the count-th one is listed as rejected (so an ambiguous count shows)."""
    image = _blank(image, x0, y0, blank)
    score = colour_score(image, spec)
    r = max(math.sqrt(spec.min_area_px / math.pi), 1.0)
    sig = max(0.5 * r, 0.7)
    bp = cv2.GaussianBlur(score, (0, 0), sig) - cv2.GaussianBlur(score, (0, 0), 4 * sig + 2)
    vals = bp[bp > 0]
    noise = float(np.median(vals) * 1.4826) if vals.size else 0.0
    size = int(2 * math.ceil(r) + 1)
    peak = (bp == cv2.dilate(bp, np.ones((size, size), np.uint8))) & (bp > SMALL_SIGMAS * noise)
    ys, xs = np.nonzero(peak)
    strength = bp[ys, xs]
    order = np.argsort(-strength)
    keep = order[: spec.count] if spec.count else order
    own = image[..., _lit_channels(spec)].astype(np.float32).min(axis=2)
    bp_own = cv2.GaussianBlur(own, (0, 0), sig) - cv2.GaussianBlur(own, (0, 0), 4 * sig + 2)
    half = int(math.ceil(r)) + 1
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1]
    disc_mask = (xx ** 2 + yy ** 2) <= half ** 2
    centres, areas = [], []
    h, w = bp_own.shape
    for i in keep:
        cx, cy = float(xs[i]), float(ys[i])
        area = 0.0  # a peak at the frame's edge keeps its integer place and no area
        for _ in range(3):
            ix, iy = int(round(cx)), int(round(cy))
            if not (half <= ix < w - half and half <= iy < h - half):
                break
            win = np.maximum(bp_own[iy - half:iy + half + 1, ix - half:ix + half + 1],
                             0) * disc_mask
            tot = win.sum()
            if tot <= 0:
                break
            cx, cy = ix + float((win * xx).sum() / tot), iy + float((win * yy).sum() / tot)
            area = float(np.count_nonzero(win > 0.5 * win.max()))
        centres.append((cx + x0, cy + y0))
        areas.append(area)
    rejected = [{"centre_px": [float(xs[i] + x0), float(ys[i] + y0)], "area_px": 0,
                 "reason": f"weaker than the {spec.count} strongest ({strength[i]:.3g} vs "
                           f"{strength[keep[-1]]:.3g})"}
                for i in order[len(keep):len(keep) + 3]] if spec.count and len(keep) else []
    return _ordered(np.array(centres, float).reshape(-1, 2), np.array(areas, float), rejected)


def _detect_contours(image: np.ndarray, spec: MarkerSpec, x0: int, y0: int,
                     blank: tuple) -> Detection:
    """detect by OpenCV's external contours of the candidate mask, for `image` (a view at
    offset x0, y0)."""
    image = _blank(image, x0, y0, blank)
    mask = candidate_mask(image, spec)
    # external contours: ~25x faster than connectedComponentsWithStats here; each blob's
    # pixels are its filled contour (a hole inside a blob counts as part of it)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    boxes = [cv2.boundingRect(cnt) for cnt in contours]
    centres, areas, rejected = [], [], []
    for i, (cnt, (x, y, w, h)) in enumerate(zip(contours, boxes, strict=True)):
        box = (slice(y, y + h), slice(x, x + w))
        sel = mask[box]
        if any(j != i and x < bx + bw and bx < x + w and y < by + bh and by < y + h
               for j, (bx, by, bw, bh) in enumerate(boxes)):
            # another blob reaches into this box: keep this blob's own pixels only
            own = np.zeros((h, w), np.uint8)
            cv2.drawContours(own, [cnt], -1, 1, -1, offset=(-x, -y))
            sel = sel & own
        area = cv2.countNonZero(sel)
        reason = _rejection(area, w, h, spec)
        if reason and area < 2:
            continue  # single noisy pixels are not worth listing
        m = cv2.moments(_weights(image[box], spec) * sel)
        if m["m00"] > 0:
            cx, cy = m["m10"] / m["m00"] + x + x0, m["m01"] / m["m00"] + y + y0
        else:
            cx, cy = x + (w - 1) / 2 + x0, y + (h - 1) / 2 + y0
        if reason:
            rejected.append({"centre_px": [cx, cy], "area_px": area, "reason": reason})
            continue
        centres.append((cx - x0, cy - y0))
        areas.append(area)
    c = np.array(centres, float).reshape(-1, 2)
    radii = np.sqrt(np.array(areas, float) / np.pi)
    mode = SUBPIXEL[spec.subpixel]
    if mode and image.ndim == 2 and image.dtype == np.uint8:
        _subpixel_many(image, c, radii, mode)  # one compiled pass over all blobs
    elif mode:
        for i in range(len(c)):
            c[i] = _subpixel_in(image, spec, c[i, 0], c[i, 1], radii[i], mode)
    return _ordered(c + (x0, y0), np.array(areas, float), rejected)


#: status codes of _scan_grey's blobs, and the most blobs one frame may hold before detect
#: falls back to OpenCV's contours (a frame of noise above the threshold)
OK, SMALL, LARGE, ELONGATED = 0, 1, 2, 3
MAX_BLOBS = 2048


def scan_stride(spec: MarkerSpec) -> int:
    """The full-frame scan's stride (px): any blob of min_area_px that is round holds an
    axis-aligned square of side sqrt(2 area / pi), so a grid this fine hits it."""
    return max(1, int(np.sqrt(2.0 * spec.min_area_px / np.pi)))


#: per thread, the scan's scratch for the last frame size (a mark per pixel, a fill queue)
_scratch = threading.local()


def _detect_grey(image: np.ndarray, spec: MarkerSpec, x0: int, y0: int, blank: tuple):
    """detect for a grey uint8 image in one compiled pass (_scan_grey); None when the frame
    holds more than MAX_BLOBS blobs (detect then takes the contour path)."""
    h, w = image.shape
    if getattr(_scratch, "shape", None) != (h, w):  # left clean by every scan
        _scratch.shape = (h, w)
        _scratch.seen = np.zeros((h, w), np.uint8)
        _scratch.queue = np.empty(h * w, np.int64)
    discs = np.array([(x - x0, y - y0, r) for x, y, r in blank], float).reshape(-1, 3)
    out = np.empty((MAX_BLOBS, 6))
    stride, thr = scan_stride(spec), _threshold(spec)
    # the grid's rows that hold any pixel at the threshold (a vectorised max per row)
    rows = np.flatnonzero(image[::stride].max(axis=1) >= thr) * stride
    n = _scan_grey(image, thr, stride, rows, spec.min_area_px, spec.max_area_px,
                   spec.max_elongation, SUBPIXEL[spec.subpixel], discs, _scratch.seen,
                   _scratch.queue, out)
    if n < 0:
        return None
    blobs = out[:n]
    keep = blobs[:, 5] == OK
    rejected = []
    for cx, cy, area, bw, bh, _ in blobs[~keep]:
        if area < 2:
            continue  # single noisy pixels are not worth listing
        rejected.append({"centre_px": [cx + x0, cy + y0], "area_px": int(area),
                         "reason": _rejection(int(area), int(bw), int(bh), spec)})
    return _ordered(blobs[keep, :2] + (x0, y0), blobs[keep, 2], rejected)


@njit(cache=True, inline="always")
def _in_discs(x, y, discs):
    """Whether pixel (x, y) lies in one of the discs (rows x, y, r)."""
    for k in range(discs.shape[0]):
        if (x - discs[k, 0]) ** 2 + (y - discs[k, 1]) ** 2 <= discs[k, 2] ** 2:
            return True
    return False


@njit(cache=True)
def _scan_grey(image, thr, stride, rows, min_area, max_area, max_elong, mode, discs, seen,
               queue, out):
    """Blobs of pixels >= thr (8-connected, outside the `discs` (x, y, r)), found from every
    stride-th pixel of the grid rows `rows` and grown by flood fill: each blob's
    intensity-weighted centroid (weights pixel - thr / 2, as _windows_grey), area, box and
    status in a row of `out` (cx, cy, area, w, h, status), its centre then by `mode`
    (_subpixel). Returns the count, or -1 past out's rows. `seen` (zeros, the image's shape)
    is left zero again."""
    h, w = image.shape
    n = 0
    filled = 0  # queue[:filled]: every pixel marked in seen, to clear at the end
    half_thr = 0.5 * thr
    for gy in rows:
        line = image[gy]
        line_seen = seen[gy]
        for gx in range(0, w, stride):
            if line[gx] < thr or line_seen[gx]:
                continue
            if _in_discs(gx, gy, discs):
                continue
            if n == out.shape[0]:
                n = -1
                break
            start = filled
            seen[gy, gx] = 1
            queue[filled] = gy * w + gx
            filled += 1
            head = start
            tw = sx = sy = 0.0
            xmin, xmax, ymin, ymax = gx, gx, gy, gy
            while head < filled:
                q = queue[head]
                head += 1
                y, x = q // w, q % w
                wv = image[y, x] - half_thr
                tw += wv
                sx += wv * x
                sy += wv * y
                xmin, xmax = min(xmin, x), max(xmax, x)
                ymin, ymax = min(ymin, y), max(ymax, y)
                for dy in (-1, 0, 1):
                    yy = y + dy
                    if yy < 0 or yy >= h:
                        continue
                    for dx in (-1, 0, 1):
                        xx = x + dx
                        if (xx < 0 or xx >= w or seen[yy, xx] or image[yy, xx] < thr
                                or _in_discs(xx, yy, discs)):
                            continue
                        seen[yy, xx] = 1
                        queue[filled] = yy * w + xx
                        filled += 1
            area = filled - start
            bw, bh = xmax - xmin + 1, ymax - ymin + 1
            if tw > 0.0:
                cx, cy = sx / tw, sy / tw
            else:  # thr 0 and a black blob: no weights
                cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
            status = OK
            if area < min_area:
                status = SMALL
            elif area > max_area:
                status = LARGE
            elif max(bw, bh) / max(min(bw, bh), 1) > max_elong:
                status = ELONGATED
            elif mode:
                cx, cy = _subpixel(image, cx, cy, math.sqrt(area / math.pi), mode)
            out[n, 0], out[n, 1], out[n, 2] = cx, cy, area
            out[n, 3], out[n, 4], out[n, 5] = bw, bh, status
            n += 1
        if n < 0:
            break
    for i in range(filled):
        q = queue[i]
        seen[q // w, q % w] = 0
    return n


def detect_windows(image: np.ndarray, spec: MarkerSpec, predicted_px: np.ndarray,
                   half_px: int, blank: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """The model-predicted region-of-interest mode: each marker looked for only in a
    (2 half + 1)^2 window around its predicted centre, all windows in one vectorised pass.

    Returns centres (K, 2), in the predictions' order, and a (K,) bool `found`. A marker is not
    found (its row NaN) when its window holds fewer than min_area_px candidate pixels, or when
    candidate pixels touch the window's edge (the marker may be cut off, or a neighbour
    reaches in): the caller then falls back to `detect` on a larger region. Same
    intensity-weighted centroid as `detect`.
    """
    _check_kernel_cache()
    pred = np.ascontiguousarray(predicted_px, dtype=float).reshape(-1, 2)
    k = len(pred)
    size = 2 * half_px + 1
    if blank:
        corner = np.round(pred).astype(int) - half_px
        # only the discs that reach into some window matter
        blank = tuple((x, y, r) for x, y, r in blank
                      if np.any((corner[:, 0] - r <= x) & (x < corner[:, 0] + size + r)
                                & (corner[:, 1] - r <= y) & (y < corner[:, 1] + size + r)))
    if image.ndim == 2 and not blank and image.dtype == np.uint8:  # grey: one compiled pass
        out = np.empty((k, 2))
        found = _windows_grey(image, pred, half_px, _threshold(spec), spec.min_area_px,
                              spec.max_area_px, SUBPIXEL[spec.subpixel], out)
        return _windows_deblurred(image, spec, out), found
    out = np.full((k, 2), np.nan)
    h_img, w_img = image.shape[:2]
    corner = np.round(pred).astype(int) - half_px
    inside = ((corner[:, 0] >= 0) & (corner[:, 1] >= 0) & (corner[:, 0] + size <= w_img)
              & (corner[:, 1] + size <= h_img))
    if not inside.any():
        return out, np.zeros(k, bool)
    c = corner[inside]
    r = np.arange(size)
    ys = c[:, 1, None, None] + r[None, :, None]
    xs = c[:, 0, None, None] + r[None, None, :]
    win = image[ys, xs]  # (n, size, size) or (n, size, size, 3)
    if blank:
        win = win.copy()
        for x, y, rad in blank:
            win[((xs - x) ** 2 + (ys - y) ** 2) <= rad * rad] = 0
    flat = win.reshape(-1, *win.shape[2:])  # the windows stacked as one image
    mask = candidate_mask(flat, spec).reshape(win.shape[:3]).astype(bool)
    inten = _intensity(flat, spec).reshape(win.shape[:3])
    wts = _weights_of(inten, spec, _is_grey(flat, spec)) * mask
    area = mask.sum(axis=(1, 2))
    edge = (mask[:, 0].any(axis=1) | mask[:, -1].any(axis=1) | mask[:, :, 0].any(axis=1)
            | mask[:, :, -1].any(axis=1))
    total = wts.sum(axis=(1, 2))
    good = (area >= spec.min_area_px) & (area <= spec.max_area_px) & ~edge & (total > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (wts.sum(axis=1) @ r) / total + c[:, 0]
        cy = (wts.sum(axis=2) @ r) / total + c[:, 1]
    idx = np.flatnonzero(inside)[good]
    mode = SUBPIXEL[spec.subpixel]
    for j in np.flatnonzero(good) if mode else ():
        x, y = _subpixel(inten[j], cx[j] - c[j, 0], cy[j] - c[j, 1],
                         float(np.sqrt(area[j] / np.pi)), mode)
        cx[j], cy[j] = x + c[j, 0], y + c[j, 1]
    out[idx, 0], out[idx, 1] = cx[good], cy[good]
    found = np.zeros(k, bool)
    found[idx] = True
    return _windows_deblurred(image, spec, out), found


@njit(cache=True)
def _windows_grey(image, pred, half, thr, min_area, max_area, mode, out):
    """detect_windows for a grey uint8 image and a brightness threshold, one loop per window
    (the window of pred[i]: its rounded centre +- half): mask = pixel >= thr, weight =
    (pixel - thr / 2) on the mask; the rows of out are the markers found, NaN elsewhere."""
    k = pred.shape[0]
    size = 2 * half + 1
    found = np.zeros(k, dtype=np.bool_)
    out[:] = np.nan
    h_img, w_img = image.shape
    half_thr = 0.5 * thr
    for i in range(k):
        if not (math.isfinite(pred[i, 0]) and math.isfinite(pred[i, 1])):
            continue  # no prediction
        # np.round's half-to-even, as the other path's corners
        x0 = int(np.round(pred[i, 0])) - half
        y0 = int(np.round(pred[i, 1])) - half
        if x0 < 0 or y0 < 0 or x0 + size > w_img or y0 + size > h_img:
            continue
        area = 0
        edge = False
        tw = 0.0
        sx = 0.0
        sy = 0.0
        for r in range(size):
            for c in range(size):
                v = image[y0 + r, x0 + c]
                if v >= thr:
                    area += 1
                    if r == 0 or c == 0 or r == size - 1 or c == size - 1:
                        edge = True
                    wv = v - half_thr
                    tw += wv
                    sx += wv * c
                    sy += wv * r
        if edge or area < min_area or area > max_area or tw <= 0.0:
            continue
        out[i, 0], out[i, 1] = _subpixel(image, sx / tw + x0, sy / tw + y0,
                                         math.sqrt(area / math.pi), mode)
        found[i] = True
    return found
