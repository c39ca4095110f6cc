"""Marker detection on stills and frames: colour (HSV ranges, or learned from a sample) or
brightness masks; blobs by a compiled strided scan (grey frames) or external contours;
intensity-weighted centroids, then each centre measured by `MarkerSpec.subpixel` (up to a
least-squares disc fit at the noise limit); every rejected blob reported with the reason.
Pixel convention: OpenCV's (x right, y down, the centre of the top-left pixel at (0, 0)).
"""

from __future__ import annotations

import hashlib
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numba import njit

from ..errors import InchwormError
from . import disc
from .disc import FIT_ITERS, FIT_PAD_PX, fit_disc


def drop_stale_kernels(cache_dir: Path, callee: Path, prefix: str = "markers.") -> bool:
    """numba keys a cached kernel on its own source file, but this module's kernels compile
    disc.py's in: when disc.py changes (a `git pull` of an editable install) their cache
    must go. A stamp of disc.py's content beside the cache decides; returns True when it
    dropped files. Best effort: an unwritable cache is left to numba."""
    stamp = cache_dir / f"{prefix}{callee.stem}.stamp"
    digest = hashlib.sha256(callee.read_bytes()).hexdigest()
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return False
        for f in cache_dir.glob(f"{prefix}*.nb[ic]"):
            f.unlink()
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        return False
    return True


_CACHE_CHECKED = False


def _check_kernel_cache() -> None:
    """Drop this module's compiled kernels once per process if disc.py changed: run before
    the first kernel call (not on import, which must have no side effects)."""
    global _CACHE_CHECKED
    if not _CACHE_CHECKED:
        _CACHE_CHECKED = True
        drop_stale_kernels(Path(__file__).parent / "__pycache__", Path(disc.__file__))

#: named HSV ranges (OpenCV: H in 0..179, S and V in 0..255); red wraps around H = 0
PRESETS: dict[str, list[tuple[tuple[int, int, int], tuple[int, int, int]]]] = {
    "blue": [((95, 80, 40), (130, 255, 255))],
    "green": [((40, 80, 40), (85, 255, 255))],
    "yellow": [((20, 80, 80), (35, 255, 255))],
    "red": [((0, 100, 60), (8, 255, 255)), ((172, 100, 60), (179, 255, 255))],
}


def areas_for_radius(radius_px: float) -> tuple[int, int]:
    """The blob areas (px) a marker of this radius may show: from a third of its disc (a
    small, dim marker thresholded near its peak) to three times the disc one pixel wider
    (blur, a bright halo), at least 3 px."""
    disc = np.pi * radius_px ** 2
    return max(3, int(0.35 * disc)), max(12, int(np.ceil(3.0 * np.pi * (radius_px + 1) ** 2)))


class MarkerSpecError(InchwormError, ValueError):
    """A marker specification (colour, sizes, sub-pixel mode) or image that cannot work."""


@dataclass(frozen=True)
class MarkerSpec:
    """What a marker looks like. `hsv` ranges for colour markers, or `brightness` (a grey
    threshold) for bright markers on a dark scene; `count` is the number expected."""

    hsv: tuple = ()
    brightness: int | None = None
    min_area_px: int = 6
    max_area_px: int = 5000
    max_elongation: float = 4.0
    count: int | None = None
    #: how each blob's centre is measured: "centroid" (thresholded intensity-weighted, the
    #: fastest), "refine" (re-centred on the background-subtracted intensity, 2-4x closer to
    #: the noise limit) or "fit" (least-squares fit of an exactly rendered disc over its
    #: surround, at the Cramér-Rao bound where markers are uniform discs)
    subpixel: str = "fit"
    #: the lens' blur (Gaussian sigma, px): with the "fit" subpixel mode each centre is then
    #: fitted as a blurred disc (disc.fit_blurred_disc), unbiased where a sharp disc is not
    blur_px: float = 0.0

    def __post_init__(self):
        if self.subpixel not in SUBPIXEL:
            raise MarkerSpecError(f"subpixel {self.subpixel!r}: use one of {list(SUBPIXEL)}")
        if not (math.isfinite(self.blur_px) and 0.0 <= self.blur_px <= 20.0):
            raise MarkerSpecError(f"blur {self.blur_px!r} px: use 0 (sharp) to 20")

    @classmethod
    def parse(cls, text: str, **kw) -> MarkerSpec:
        """'blue', 'red', 'bright:200' or 'H,S,V-H,S,V'."""
        text = text.strip().lower()
        if text in PRESETS:
            return cls(hsv=tuple(PRESETS[text]), **kw)
        if text.startswith("bright:"):
            return cls(brightness=int(text.split(":", 1)[1]), **kw)
        try:
            lo, hi = (tuple(int(v) for v in part.split(",")) for part in text.split("-"))
            assert len(lo) == len(hi) == 3
        except (ValueError, AssertionError):
            raise MarkerSpecError(f"colour {text!r}: use one of {sorted(PRESETS)}, 'bright:N' or "
                             "'H,S,V-H,S,V' (OpenCV HSV, H 0-179)") from None
        return cls(hsv=((lo, hi),), **kw)

    @classmethod
    def learn(cls, image_bgr: np.ndarray, centres: np.ndarray, radius_px: float = 3.0,
              margin: tuple[int, int, int] = (8, 40, 40), **kw) -> MarkerSpec:
        """An HSV range from the pixels around known marker centres in a sample frame
        (2nd-98th percentiles, widened by `margin`)."""
        hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
        yy, xx = np.mgrid[0:hsv.shape[0], 0:hsv.shape[1]]
        near = np.zeros(hsv.shape[:2], bool)
        for x, y in np.asarray(centres, float):
            near |= (xx - x) ** 2 + (yy - y) ** 2 <= radius_px ** 2
        px = hsv[near].astype(int)
        lo = np.clip(np.percentile(px, 2, axis=0) - margin, 0, [179, 255, 255]).astype(int)
        hi = np.clip(np.percentile(px, 98, axis=0) + margin, 0, [179, 255, 255]).astype(int)
        return cls(hsv=((tuple(lo), tuple(hi)),), **kw)


@dataclass
class Detection:
    centres_px: np.ndarray            # (N, 2) sub-pixel centroids, ordered left to right
    areas_px: np.ndarray              # (N,)
    rejected: list[dict] = field(default_factory=list)

    @property
    def count(self) -> int:
        return int(self.centres_px.shape[0])


def candidate_mask(image: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """Binary (0/1 uint8) mask of candidate marker pixels."""
    if _is_grey(image, spec):
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        return cv2.threshold(gray, _threshold(spec) - 1, 1, cv2.THRESH_BINARY)[1]
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = np.zeros(image.shape[:2], np.uint8)
    for lo, hi in spec.hsv:
        mask |= np.asarray(cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)),
                           np.uint8)
    return (mask > 0).astype(np.uint8)


def _intensity(box: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """What a marker adds to: grey level for grey markers, saturation x value for colour."""
    if _is_grey(box, spec):
        gray = box if box.ndim == 2 else cv2.cvtColor(box, cv2.COLOR_BGR2GRAY)
        return gray.astype(np.float32)
    hsv = cv2.cvtColor(box, cv2.COLOR_BGR2HSV)
    return hsv[..., 1].astype(np.float32) * hsv[..., 2].astype(np.float32) / 255.0


#: MarkerSpec.subpixel -> the code the compiled loops take
SUBPIXEL = {"centroid": 0, "refine": 1, "fit": 2}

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


def _is_grey(image: np.ndarray, spec: MarkerSpec) -> bool:
    """Whether markers in `image` are found by brightness (a grey image, or a threshold set)
    rather than by colour."""
    return spec.brightness is not None or image.ndim == 2


def _weights(box: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """Centroid weights of one blob's box: brightness above half the threshold for grey
    markers, saturation x value for colour markers."""
    return _weights_of(_intensity(box, spec), spec, _is_grey(box, spec))


def _weights_of(inten: np.ndarray, spec: MarkerSpec, grey: bool) -> np.ndarray:
    return np.clip(inten - 0.5 * _threshold(spec), 0, None) if grey else inten


def _threshold(spec: MarkerSpec) -> int:
    """The grey level a bright marker's pixels reach (128 for grey frames without one)."""
    return 128 if spec.brightness is None else spec.brightness


def _blank(image: np.ndarray, x0: int, y0: int, discs) -> np.ndarray:
    """`image` (a view at offset x0, y0) with the discs (x, y, r) that touch it set to 0, on a
    copy only when one does (LED discs are not markers)."""
    h, w = image.shape[:2]
    hit = [(x - x0, y - y0, r) for x, y, r in discs
           if -r <= x - x0 < w + r and -r <= y - y0 < h + r]
    if not hit:
        return image
    image = image.copy()
    for x, y, r in hit:
        cv2.circle(image, (int(round(x)), int(round(y))), int(round(r)), 0, -1)
    return image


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
    if spec.count and found.count < spec.count and spec.hsv and image.ndim == 3:
        # markers too small or dim for their colour range (cores of 3 px in a dark JPEG):
        # the matched-filter detector on the marker's own colour
        small = detect_small(image, spec, x0, y0, blank)
        if small.count >= found.count:
            found = small
    return _deblurred(image, spec, found, (x0, y0))


def _lit_channels(spec: MarkerSpec) -> np.ndarray:
    """Which BGR channels the spec's hue lights (one, or two for yellow)."""
    hues = [0.5 * (lo[0] + hi[0]) for lo, hi in spec.hsv]
    ang = np.deg2rad(2.0 * np.array(hues))  # OpenCV hue is degrees / 2
    h = (np.rad2deg(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360) / 2
    ref = cv2.cvtColor(np.array([[[h, 255, 255]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    return ref >= 0.5 * ref.max()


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


def colour_score(image: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """How much of the marker's colour each pixel carries: the channels its hue lights
    (red: R; yellow: R and G) in excess of the others (red: R - max(G, B)), clipped at 0. A
    colour-distance image that is linear in a marker's coverage over a grey surround and 0 on
    grey, dark or other-coloured surroundings (so a bandpass is not fooled by them)."""
    return np.maximum(_colour_difference(image.astype(np.float32), spec), 0.0)


def _colour_difference(px: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """The lit channels' excess over the others, unclipped (colour_score before the clip),
    of a float BGR image."""
    inside = _lit_channels(spec)
    return px[..., inside].min(axis=2) - px[..., ~inside].max(axis=2)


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


def _rejection(area: int, w: int, h: int, spec: MarkerSpec) -> str | None:
    """Why a blob of `area` px in a w x h box is not a marker (None: it may be one); the
    compiled scan's status codes follow the same rule."""
    elong = max(w, h) / max(min(w, h), 1)
    if area < spec.min_area_px:
        return f"too small ({area} px < {spec.min_area_px})"
    if area > spec.max_area_px:
        return f"too large ({area} px > {spec.max_area_px})"
    if elong > spec.max_elongation:
        return f"elongated ({elong:.1f} > {spec.max_elongation})"
    return None


def _ordered(centres: np.ndarray, areas: np.ndarray, rejected: list) -> Detection:
    """A Detection with its markers ordered left to right (then top to bottom)."""
    order = np.lexsort((centres[:, 1], centres[:, 0])) if centres.size else np.arange(0)
    return Detection(centres[order], areas[order], rejected)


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


def _windows_deblurred(image: np.ndarray, spec: MarkerSpec, out: np.ndarray) -> np.ndarray:
    """detect_windows' centres refitted as blurred discs (with spec.blur_px), the radius
    started from the spec's largest area (areas_for_radius' inverse)."""
    if spec.blur_px <= 0 or spec.subpixel != "fit":
        return out
    r0 = max(math.sqrt(spec.max_area_px / (3.0 * math.pi)) - 1.0, 0.8)
    _refit_blurred(image, spec, out, np.full(len(out), r0))
    return out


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


def draw_overlay(image: np.ndarray, det: Detection) -> np.ndarray:
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for i, (x, y) in enumerate(det.centres_px):
        cv2.circle(out, (int(round(x)), int(round(y))), 6, (0, 255, 0), 1, cv2.LINE_AA)
        cv2.putText(out, str(i), (int(x) + 7, int(y) - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 255, 0), 1, cv2.LINE_AA)
    for r in det.rejected:
        x, y = r["centre_px"]
        cv2.drawMarker(out, (int(round(x)), int(round(y))), (0, 0, 255), cv2.MARKER_TILTED_CROSS,
                       8, 1)
    return out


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
