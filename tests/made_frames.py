"""New real frames made from the lab's three (shared/data/real/msoro-top-view) at test time,
for marker tests on ground the detector was not tuned on (issue 18): cropped, rescaled,
re-encoded as JPEG, relit, and with distractors pasted in of the markers' own colour (a
larger blob, a stripe like a cable, a spot of another size). The hand-made reference centres
(tests/data/msoro_reference_centres.json) move with the geometric edits, in OpenCV's pixel
convention (the centre of the top-left pixel at (0, 0)).

Everything is made in memory: the tests write what they need into tmp_path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "msoro-top-view"
REFERENCE = Path(__file__).parent / "data" / "msoro_reference_centres.json"
NAMES = ("frame-640x480-red.jpg", "frame-640x480-blue.jpg", "frame-1080p.jpg")
#: the markers' radius (px) on each frame as the lab's frames show them (cores of about 3 px,
#: round markers of about 5 px, squares of about 9 px)
RADIUS_PX = {"frame-640x480-red.jpg": 1.5, "frame-640x480-blue.jpg": 2.2,
             "frame-1080p.jpg": 4.5}


@dataclass
class Made:
    image: np.ndarray
    centres_px: np.ndarray      # (8, 2) the reference centres, moved with the image
    color: str
    radius_px: float            # the markers' radius, scaled with the image
    what: str


def reference(name: str) -> Made:
    ref = json.loads(REFERENCE.read_text())["frames"][name]
    img = cv2.imread(str(REAL / name), cv2.IMREAD_COLOR)
    return Made(img, np.array(ref["centres_px"], float), ref["color"], RADIUS_PX[name], name)


def crop(m: Made, margin_px: float, shift=(0.0, 0.0)) -> Made:
    """The box around the markers, `margin_px` wider each side, moved by `shift` (px)."""
    lo = np.floor(m.centres_px.min(axis=0) - margin_px + shift).astype(int)
    hi = np.ceil(m.centres_px.max(axis=0) + margin_px + shift).astype(int)
    h, w = m.image.shape[:2]
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [w, h])
    img = np.ascontiguousarray(m.image[lo[1]:hi[1], lo[0]:hi[0]])
    return Made(img, m.centres_px - lo, m.color, m.radius_px, m.what + f" crop {margin_px:g}")


def rescale(m: Made, factor: float) -> Made:
    """Resized by `factor` (area averaging down, bicubic up): a pixel centre x goes to
    (x + 0.5) factor - 0.5."""
    h, w = m.image.shape[:2]
    size = (int(round(w * factor)), int(round(h * factor)))
    interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_CUBIC
    img = cv2.resize(m.image, size, interpolation=interp)
    fx, fy = size[0] / w, size[1] / h
    c = np.column_stack([(m.centres_px[:, 0] + 0.5) * fx - 0.5,
                         (m.centres_px[:, 1] + 0.5) * fy - 0.5])
    return Made(img, c, m.color, m.radius_px * factor, m.what + f" x{factor:g}")


def jpeg(m: Made, quality: int) -> Made:
    ok, buf = cv2.imencode(".jpg", m.image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return Made(img, m.centres_px, m.color, m.radius_px, m.what + f" jpeg{quality}")


def relight(m: Made, gain: float = 1.0, gamma: float = 1.0) -> Made:
    """out = 255 (gain in / 255) ** gamma: gain < 1 darker, gamma > 1 darker midtones."""
    x = np.clip(gain * m.image.astype(float) / 255.0, 0, 1) ** gamma
    img = np.clip(np.round(255.0 * x), 0, 255).astype(np.uint8)
    return Made(img, m.centres_px, m.color, m.radius_px,
                m.what + f" gain{gain:g} gamma{gamma:g}")


def marker_colour(m: Made) -> np.ndarray:
    """The markers' own colour (BGR): the median over the markers of each one's brightest
    pixel in the colour's channel, so a distractor painted with it is what a marker is."""
    ch = 2 if m.color == "red" else 0
    out = []
    for x, y in m.centres_px:
        ix, iy = int(round(x)), int(round(y))
        win = m.image[iy - 1:iy + 2, ix - 1:ix + 2].reshape(-1, 3).astype(float)
        out.append(win[np.argmax(win[:, ch])])
    return np.median(np.array(out), axis=0)


def _paste(m: Made, mask: np.ndarray, colour: np.ndarray, what: str) -> Made:
    """The colour composited over the image with `mask`'s coverage (0-1, float), softened by
    the lens' blur of the markers (a Gaussian of a third of their radius)."""
    cover = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), max(m.radius_px / 3, 0.5))
    img = m.image.astype(float) * (1 - cover[..., None]) + colour * cover[..., None]
    return Made(np.clip(np.round(img), 0, 255).astype(np.uint8), m.centres_px, m.color,
                m.radius_px, m.what + " " + what)


def _coverage(shape, draw) -> np.ndarray:
    """An anti-aliased mask drawn 8x finer (draw(canvas, scale) paints it white)."""
    s = 8
    canvas = np.zeros((shape[0] * s, shape[1] * s), np.uint8)
    draw(canvas, s)
    return cv2.resize(canvas, (shape[1], shape[0]), interpolation=cv2.INTER_AREA) / 255.0


def paste_disc(m: Made, centre, radius_px: float, colour=None, what="disc") -> Made:
    colour = marker_colour(m) if colour is None else np.asarray(colour, float)
    cx, cy = centre
    mask = _coverage(m.image.shape, lambda c, s: cv2.circle(
        c, (int(round((cx + 0.5) * s)), int(round((cy + 0.5) * s))), int(round(radius_px * s)),
        255, -1, cv2.LINE_AA))
    return _paste(m, mask, colour, f"{what} r{radius_px:.1f} at ({cx:.0f}, {cy:.0f})")


def paste_stripe(m: Made, p0, p1, width_px: float, colour=None) -> Made:
    colour = marker_colour(m) if colour is None else np.asarray(colour, float)
    mask = _coverage(m.image.shape, lambda c, s: cv2.line(
        c, (int(round((p0[0] + 0.5) * s)), int(round((p0[1] + 0.5) * s))),
        (int(round((p1[0] + 0.5) * s)), int(round((p1[1] + 0.5) * s))), 255,
        max(1, int(round(width_px * s))), cv2.LINE_AA))
    return _paste(m, mask, colour, f"stripe w{width_px:.1f}")


def body_frame(m: Made):
    """The markers' centre, and the radius of the ring they lie on (px)."""
    c = m.centres_px.mean(axis=0)
    return c, float(np.linalg.norm(m.centres_px - c, axis=1).max())


def beside(m: Made, angle_rad: float, gap_radii: float, size_radii: float) -> np.ndarray:
    """A point outside the markers' ring at `angle_rad` from their centre, so that a disc of
    size_radii marker radii there leaves gap_radii marker radii to the nearest marker."""
    c, ring = body_frame(m)
    u = np.array([np.cos(angle_rad), np.sin(angle_rad)])
    d = ring
    while np.min(np.linalg.norm(m.centres_px - (c + d * u), axis=1)) < \
            (1 + gap_radii + size_radii) * m.radius_px:
        d += 0.25 * m.radius_px
    return c + d * u


#: the JPEG quality each frame is re-encoded at: 40 at 1080p; the 640x480 frames' markers
#: (cores of 3-5 px, already JPEG 4:2:0 at about 75) lose their colour to any second
#: encoding, even at 80 (no detector here finds them then; issue 18's report), so those are
#: kept at their own encoding
QUALITY = {"frame-640x480-red.jpg": None, "frame-640x480-blue.jpg": None,
           "frame-1080p.jpg": 40}


def _encoded(m: Made, name: str) -> Made:
    q = QUALITY[name]
    return m if q is None else jpeg(m, q)


def held_out() -> list[Made]:
    """Nine frames made from the lab's three, each with a distractor that fooled the chooser
    of the N strongest blobs: a larger blob of the markers' colour beside the body, a stripe
    of it (a cable) past the body, or a spot of it of another size, on a crop of the frame
    rescaled, relit, and re-encoded (QUALITY)."""
    out = []
    for name in NAMES:
        base = reference(name)
        r = base.radius_px
        # 1. a crop, 1.5x (0.6x at 1080p), a blob of 3 marker radii beside the body
        m = crop(base, 40 * r, shift=(3 * r, -2 * r))
        m = rescale(m, 0.6 if name == "frame-1080p.jpg" else 1.5)
        m = paste_disc(m, beside(m, 0.3, 2.0, 3.0), 3.0 * m.radius_px, what="blob")
        out.append(_encoded(m, name))
        # 2. darker (gain 0.7, gamma 1.3), a stripe a marker wide passing the body
        m = relight(crop(base, 50 * r), 0.7, 1.3)
        c, ring = body_frame(m)
        off = ring + 4.0 * m.radius_px
        m = paste_stripe(m, c + (-12 * r, off), c + (12 * r, off + 6 * r), 2.0 * m.radius_px)
        out.append(_encoded(m, name))
        # 3. 0.8x, brighter (gain 1.4), a spot of twice the markers' radius beside the body
        m = rescale(crop(base, 45 * r, shift=(-4 * r, 5 * r)), 0.8)
        m = relight(m, 1.4, 1.0)
        m = paste_disc(m, beside(m, 2.2, 2.5, 2.0), 2.0 * m.radius_px, what="spot")
        out.append(_encoded(m, name))
    return out


def matched(found: np.ndarray, truth: np.ndarray, gate_px: float):
    """(found within gate_px of a reference, one to one; errors of those; false positives):
    a found centre that is no reference's nearest within the gate is a false positive."""
    found = np.asarray(found, float).reshape(-1, 2)
    if not len(found):
        return 0, np.zeros(0), 0
    d = np.linalg.norm(found[:, None] - truth[None], axis=2)
    from scipy.optimize import linear_sum_assignment
    rows, cols = linear_sum_assignment(d)
    ok = d[rows, cols] <= gate_px
    return int(ok.sum()), d[rows, cols][ok], int(len(found) - ok.sum())
