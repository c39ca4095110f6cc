"""The simulated scene: side-view frames of the robot rendered from the shape model.

A pinhole camera (with lens distortion) looks perpendicularly at the locomotion plane from
`distance_mm`; world x runs along the ground, z up. The body is a thick curve of the beta
shape, seven bright markers sit at fixed arclength fractions, two sync LEDs above the ground
light with the coils, a tether crosses the scene. The scene is supersampled (`ss` x) and
area-averaged; the markers are discs composited with their exact pixel coverage
(`disc.paint`), centred on the projection of each marker's centre, which is their truth to
rounding. Noise, blur, exposure drift and occlusion are seeded. `studies.synth` writes a
rendered scene to disk; the experiment renders it live as a simulated camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..model.shape_fit import ShapeFitter
from .calibration import CameraCalibration
from .disc import paint


@dataclass(frozen=True)
class SceneCamera:
    width: int = 640
    height: int = 480
    focal_px: float = 900.0
    distance_mm: float = 300.0
    dist_coeffs: tuple = (-0.03, 0.05, 0.0, 0.0, 0.0)
    origin_px: tuple = (60.0, 330.0)  # where world (0, 0) appears (undistorted)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.focal_px, 0, self.width / 2], [0, self.focal_px, self.height / 2],
                         [0, 0, 1.0]])

    def _tvec(self) -> np.ndarray:
        ox, oy = self.origin_px
        d, f = self.distance_mm, self.focal_px
        return np.array([(ox - self.width / 2) * d / f, (oy - self.height / 2) * d / f, d])

    def project(self, xz_mm: np.ndarray) -> np.ndarray:
        """World points (N, 2) = (x, z) mm in the plane -> distorted pixels (N, 2)."""
        p = np.asarray(xz_mm, float).reshape(-1, 2)
        obj = np.column_stack([p[:, 0], -p[:, 1], np.zeros(len(p))])
        px, _ = cv2.projectPoints(obj, np.zeros(3), self._tvec(), self.matrix,
                                  np.array(self.dist_coeffs, float))
        return px.reshape(-1, 2)

    def calibration(self) -> CameraCalibration:
        """The exact calibration of this camera, with its plane mapping (px -> x, z mm)."""
        d, f = self.distance_mm, self.focal_px
        t = self._tvec()
        cx, cy = self.width / 2, self.height / 2
        h = np.array([[d / f, 0, -cx * d / f - t[0]], [0, -d / f, cy * d / f + t[1]], [0, 0, 1]])
        return CameraCalibration((self.width, self.height), self.matrix,
                                 np.array(self.dist_coeffs, float), 0.0, {}, [], {}, (0, 0), 0.0,
                                 h, "synthetic")


@dataclass(frozen=True)
class SceneStyle:
    background: float = 25.0
    body: float = 90.0
    marker: float = 235.0
    led_on: float = 250.0
    body_thickness_mm: float = 3.0
    #: 2 mm dots on the 3 mm body: a ring of body at least 1.5 px wide around each marker at
    #: 640x480 (what the disc fit needs of a uniform surround; see docs/model.md section 8)
    marker_radius_mm: float = 1.0
    led_xz_mm: tuple = ((-8.0, 25.0), (-4.0, 25.0))  # left, right LED
    led_radius_mm: float = 1.0
    tether_x_mm: float | None = None  # a dark vertical tether at this x (occludes markers)
    noise: float = 2.0
    blur_px: float = 0.0
    #: coloured markers ("green", "red", "blue", or a BGR triple) on the grey scene: the
    #: frame is then BGR, as a colour camera films coloured dots; None: bright grey markers
    marker_color: str | tuple | None = None
    exposure_drift: float = 0.0  # relative gain change per second
    ss: int = 4


def body_curve(fitter: ShapeFitter, a_left: float, a_right: float, foot_x_mm: float
               ) -> np.ndarray:
    """The body's centre line (200, 2) on the plane, mm."""
    sig = np.linspace(0, 1, 200)
    d = float(fitter.sur.delta_lambda(a_left, a_right))
    s_end = fitter.params.sigma_min_cm + d
    return np.column_stack([sig * s_end * 10 + foot_x_mm,
                            fitter.shape.height(sig * s_end, a_left, a_right, d) * 10])


def body_region(fitter: ShapeFitter, cam: SceneCamera, style: SceneStyle, a_left: float,
                a_right: float, foot_x_mm: float, margin_px: int = 12,
                curve_mm: np.ndarray | None = None) -> tuple[int, int, int, int]:
    """The frame region (x0, y0, x1, y1) px that holds the body, its markers and the LEDs,
    `margin_px` beyond the body's thickness and the markers' radius, inside the frame."""
    curve = body_curve(fitter, a_left, a_right, foot_x_mm) if curve_mm is None else curve_mm
    pts = np.vstack([curve, np.asarray(style.led_xz_mm, float)])
    uv = cam.project(pts)
    scale = cam.focal_px / cam.distance_mm
    pad = margin_px + scale * max(style.body_thickness_mm / 2, style.marker_radius_mm,
                                  style.led_radius_mm) + 4 * style.blur_px
    lo = np.floor(uv.min(axis=0) - pad).astype(int)
    hi = np.ceil(uv.max(axis=0) + pad).astype(int) + 1
    return (max(int(lo[0]), 0), max(int(lo[1]), 0), min(int(hi[0]), cam.width),
            min(int(hi[1]), cam.height))


#: the BGR of the named marker colours: saturated, inside markers.PRESETS' HSV ranges
MARKER_BGR = {"green": (40.0, 200.0, 40.0), "red": (40.0, 40.0, 220.0),
              "blue": (220.0, 70.0, 30.0)}


def marker_bgr(color: str | tuple) -> tuple[float, float, float]:
    if isinstance(color, str):
        if color not in MARKER_BGR:
            raise ValueError(f"marker colour {color!r}: use one of {sorted(MARKER_BGR)} or a "
                             "BGR triple")
        return MARKER_BGR[color]
    b, g, r = (float(v) for v in color)
    return b, g, r


def render(fitter: ShapeFitter, cam: SceneCamera, style: SceneStyle, a_left: float,
           a_right: float, foot_x_mm: float, leds=(False, False), t_s: float = 0.0,
           rng: np.random.Generator | None = None, as_float: bool = False,
           markers: bool = True, body_points_mm: np.ndarray | None = None,
           region: tuple[int, int, int, int] | None = None, body: bool = True,
           curve_mm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One grey frame (uint8; float32 before noise and quantisation with as_float), or a BGR
    one where the style's markers are coloured, and the true marker pixel positions (7, 2);
    without `markers`, the scene behind them (for their Cramér-Rao bound); without `body`,
    the empty scene (ground, LEDs). With `region` (x0, y0, x1, y1) px, only that part of the
    frame is drawn, as it is in the whole frame (the supersampled blocks are the frame's
    own), and returned; the truth stays in frame pixels (`body_region` gives a region that
    holds the body and its markers; `curve_mm`, the body's centre line, where the caller has
    it: `body_curve`)."""
    ss = style.ss
    x0, y0, x1, y1 = region if region is not None else (0, 0, cam.width, cam.height)
    w, h = (x1 - x0) * ss, (y1 - y0) * ss
    img: np.ndarray = np.full((h, w), style.background, np.float32)
    curve = body_curve(fitter, a_left, a_right, foot_x_mm) if curve_mm is None else curve_mm
    scale_px = cam.focal_px / cam.distance_mm * ss  # px per mm on the plane (supersampled)
    corner = np.array([x0, y0], float) * ss

    def px(pts):
        # INTER_AREA by ss maps supersampled u to (u - (ss - 1) / 2) / ss: draw at
        # P ss + (ss - 1) / 2 so that the frame shows P; 4 fractional bits (shift=4)
        u = cam.project(pts) * ss + 0.5 * (ss - 1) - corner
        return np.round(u * 16).astype(np.int32)

    if body:
        cv2.polylines(img, [px(curve)], False, style.body,
                      int(style.body_thickness_mm * scale_px), cv2.LINE_AA, shift=4)
    ground = px(np.array([[-1e3, -style.body_thickness_mm / 2],
                          [1e3, -style.body_thickness_mm / 2]]))
    cv2.line(img, tuple(int(v) for v in ground[0]), tuple(int(v) for v in ground[1]),
             style.body * 0.6, ss, cv2.LINE_AA, shift=4)  # the ground line
    for on, xz in zip(leds, style.led_xz_mm, strict=True):
        if on:
            c = px(np.array([xz]))[0]
            cv2.circle(img, tuple(int(v) for v in c), int(style.led_radius_mm * scale_px * 16),
                       style.led_on, -1, cv2.LINE_AA, shift=4)
    tether: np.ndarray | None = None
    if style.tether_x_mm is not None:  # its coverage, to composite over the markers
        tether = np.zeros((h, w), np.float32)
        top = px(np.array([[style.tether_x_mm, 40.0]]))[0]
        bottom = px(np.array([[style.tether_x_mm + 2.0, 0.0]]))[0]
        cv2.line(tether, tuple(int(v) for v in top), tuple(int(v) for v in bottom), 1.0,
                 int(2.0 * scale_px), cv2.LINE_AA, shift=4)
        tether = cv2.resize(tether, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    img = cv2.resize(img, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    # markers: discs composited with their exact pixel coverage, so that the truth (the
    # projection of each marker's centre) holds to rounding, not to the supersampling
    if body_points_mm is None:  # the reference positions (a live scene passes its own)
        body_points_mm = fitter.body_points_mm(a_left, a_right)
    truth = cam.project(body_points_mm + [foot_x_mm, 0.0])
    if style.marker_color is not None:  # the grey scene in three channels
        img = np.repeat(img[..., None], 3, axis=2)
        if tether is not None:
            tether = tether[..., None]
    if markers and body:
        r = style.marker_radius_mm * scale_px / ss
        at = truth - [x0, y0]
        if style.marker_color is None:
            for x, y in at:
                paint(img, float(x), float(y), r, style.marker)
        else:  # each channel its own plane (paint works on 2-D images)
            planes = [np.ascontiguousarray(img[..., ch]) for ch in range(3)]
            for plane, value in zip(planes, marker_bgr(style.marker_color), strict=True):
                for x, y in at:
                    paint(plane, float(x), float(y), r, value)
            img = np.stack(planes, axis=2)
    if tether is not None:
        img = img * (1.0 - tether) + style.background * tether
    if style.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), style.blur_px)
    img *= 1.0 + style.exposure_drift * t_s
    if as_float:
        return img, truth
    if style.noise > 0:
        rng = rng or np.random.default_rng(0)
        img += rng.normal(0, style.noise, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), truth
