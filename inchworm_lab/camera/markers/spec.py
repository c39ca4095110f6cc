"""What a marker looks like: the spec (colour or brightness, sizes, the sub-pixel mode), the
detection it gives, and the pixel-level reading every detector shares (candidate masks,
intensities, centroid weights, the colour score, blanked discs, the rejection rule).
Pixel convention: OpenCV's (x right, y down, the centre of the top-left pixel at (0, 0)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ...errors import InchwormError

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
    #: with MarkerSpec.count on a colour frame, why the set of markers is ambiguous (a
    #: runner-up set scores nearly as well, or fewer than count candidates are credible:
    #: choose.py); None when the set is clear or no count was asked for
    ambiguous: str | None = None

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


def _lit_channels(spec: MarkerSpec) -> np.ndarray:
    """Which BGR channels the spec's hue lights (one, or two for yellow)."""
    hues = [0.5 * (lo[0] + hi[0]) for lo, hi in spec.hsv]
    ang = np.deg2rad(2.0 * np.array(hues))  # OpenCV hue is degrees / 2
    h = (np.rad2deg(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360) / 2
    ref = cv2.cvtColor(np.array([[[h, 255, 255]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    return ref >= 0.5 * ref.max()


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
