"""Marker detection on stills and frames: colour (HSV ranges, or learned from a sample) or
brightness masks, blobs as external contours, sub-pixel intensity-weighted centroids, and every
rejected blob reported with the reason. Pixel convention: OpenCV's (x right, y down, the centre
of the top-left pixel at (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: named HSV ranges (OpenCV: H in 0..179, S and V in 0..255); red wraps around H = 0
PRESETS: dict[str, list[tuple[tuple[int, int, int], tuple[int, int, int]]]] = {
    "blue": [((95, 80, 40), (130, 255, 255))],
    "green": [((40, 80, 40), (85, 255, 255))],
    "yellow": [((20, 80, 80), (35, 255, 255))],
    "red": [((0, 100, 60), (8, 255, 255)), ((172, 100, 60), (179, 255, 255))],
}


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
            raise ValueError(f"colour {text!r}: use one of {sorted(PRESETS)}, 'bright:N' or "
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
    if spec.brightness is not None or image.ndim == 2:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        thr = 128 if spec.brightness is None else spec.brightness
        return cv2.threshold(gray, thr - 1, 1, cv2.THRESH_BINARY)[1]
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = np.zeros(image.shape[:2], np.uint8)
    for lo, hi in spec.hsv:
        mask |= cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8))
    return (mask > 0).astype(np.uint8)


def _weights(box: np.ndarray, spec: MarkerSpec) -> np.ndarray:
    """Centroid weights of one blob's box: brightness above half the threshold for grey
    markers, saturation x value for colour markers."""
    if spec.brightness is not None or box.ndim == 2:
        gray = box if box.ndim == 2 else cv2.cvtColor(box, cv2.COLOR_BGR2GRAY)
        thr = 128 if spec.brightness is None else spec.brightness
        return np.clip(gray.astype(np.float32) - 0.5 * thr, 0, None)
    hsv = cv2.cvtColor(box, cv2.COLOR_BGR2HSV)
    return hsv[..., 1].astype(np.float32) * hsv[..., 2].astype(np.float32) / 255.0


def detect(image: np.ndarray, spec: MarkerSpec, roi: tuple[int, int, int, int] | None = None
           ) -> Detection:
    """Markers in `image` (BGR or grey), optionally only inside roi = (x, y, w, h)."""
    if image is None or image.size == 0:
        raise ValueError("empty image")
    x0 = y0 = 0
    if roi is not None:
        x0, y0, w, h = (int(v) for v in roi)
        x0, y0 = max(x0, 0), max(y0, 0)
        image = image[y0:y0 + h, x0:x0 + w]
    mask = candidate_mask(image, spec)
    # external contours: ~25x faster than connectedComponentsWithStats here; each blob's
    # pixels are its filled contour (a hole inside a blob counts as part of it)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    centres, areas, rejected = [], [], []
    for cnt in contours:
        x, y, w, h = cv2.boundingRect(cnt)
        box = (slice(y, y + h), slice(x, x + w))
        sel = np.zeros((h, w), np.uint8)
        cv2.drawContours(sel, [cnt], -1, 1, -1, offset=(-x, -y))
        sel &= mask[box]
        area = int(sel.sum())
        elong = max(w, h) / max(min(w, h), 1)
        reason = None
        if area < spec.min_area_px:
            reason = f"too small ({area} px < {spec.min_area_px})"
        elif area > spec.max_area_px:
            reason = f"too large ({area} px > {spec.max_area_px})"
        elif elong > spec.max_elongation:
            reason = f"elongated ({elong:.1f} > {spec.max_elongation})"
        if reason and area < 2:
            continue  # single noisy pixels are not worth listing
        wts = _weights(image[box], spec) * sel
        total = float(wts.sum())
        if total > 0:
            cx = float(wts.sum(axis=0) @ np.arange(x, x + w)) / total + x0
            cy = float(wts.sum(axis=1) @ np.arange(y, y + h)) / total + y0
        else:
            cx, cy = x + (w - 1) / 2 + x0, y + (h - 1) / 2 + y0
        if reason:
            rejected.append({"centre_px": [cx, cy], "area_px": area, "reason": reason})
            continue
        centres.append((cx, cy))
        areas.append(area)
    c = np.array(centres, float).reshape(-1, 2)
    order = np.lexsort((c[:, 1], c[:, 0])) if c.size else np.arange(0)
    return Detection(c[order], np.array(areas, float)[order], rejected)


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
