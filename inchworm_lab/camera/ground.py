"""Which side of the locomotion plane is the ground, from the markers themselves.

A camera calibration's plane mapping (camera/calibration.py) comes from a checkerboard lying in
the locomotion plane: its x axis runs along the board's rows and its height axis along its
columns, whichever way the board was read (read top-down, the height axis points down). The
shape fit (model/shape_fit.py) places a body that bends to +y of its foot-to-foot chord, so a
mapping whose height axis points into the ground fits every bent frame as a body bending into
the ground, and fails.

Which way is up is the data's to say: an inchworm's body bends away from the ground, so its
middle markers lie on the far side, from the ground, of the chord between its end markers
(`chord_bulge`). `GroundFinder` reads that from the first frames with every marker seen that
are clearly bent (flat ones say nothing) and decides once, for the whole video or run;
`oriented` applies the decision to the plane mapping (a flip of its height axis). The foot
order is the mapping's x axis: the markers are ordered along it, the left foot the end at the
lower x (camera/track.py), so an image rotated with its mapping, or a mapping mirrored top to
bottom, gives the same fits and displacements; a mapping whose x axis runs the other way
measures along that axis (the displacement's sign and the sides' names follow it).

`calibrate` (studies/calibrate_robot.py) finds its ground line from its stills and its "up"
with the same `chord_bulge`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InchwormError
from .calibration import CameraCalibration

#: a frame says which side is up when its middle markers lie, on average, at least this share
#: of the chord's length off it (2% of the paper's 89 mm body: 1.8 mm, 30x the markers' noise)
MIN_BULGE_SHARE = 0.02
#: bent frames that must agree before the decision (and at most a tenth disagreeing)
DECIDE_FRAMES = 3
#: frames looked at for bent ones before the data is declared unable to decide
HOLD_FRAMES = 300
#: the body's chord may lie at most this far (degrees) from the mapping's x axis
MAX_AXIS_ANGLE_DEG = 45.0
HEIGHT_AXES = ("auto", "up", "down")
FIX = ("give --height-axis up (the plane mapping's y axis points away from the ground) or "
       "down (it points into the ground)")


class GroundError(InchwormError):
    """The markers cannot tell which side of the locomotion plane is the ground."""


@dataclass(frozen=True)
class Bulge:
    bulge_mm: float     # mean signed distance of the middle markers from the chord, + left
    chord_mm: float     # distance between the end markers
    angle_rad: float    # the chord's direction (first marker to last) from the x axis


def chord_bulge(points: np.ndarray) -> Bulge:
    """How far the middle markers (K >= 3, (K, 2) in body order) lie off the chord from the
    first marker to the last: their mean signed distance from it, positive to its left (the
    side the chord's direction turned by +90 degrees points to)."""
    p = np.asarray(points, float)
    v = p[-1] - p[0]
    chord = float(np.hypot(*v))
    if p.shape[0] < 3 or not chord > 0:
        return Bulge(0.0, chord, 0.0)
    d = p[1:-1] - p[0]
    side = (v[0] * d[:, 1] - v[1] * d[:, 0]) / chord
    return Bulge(float(np.mean(side)), chord, math.atan2(v[1], v[0]))


@dataclass(frozen=True)
class GroundOrientation:
    """The decision: whether the plane mapping's height axis is flipped, and on what."""

    flipped: bool
    source: str                 # "data" or "given" (--height-axis up/down)
    frames_seen: int = 0        # frames looked at until the decision
    bent_frames: int = 0        # of those, with every marker seen and clearly bent
    agreeing: int = 0           # bent frames that bend to the side decided on
    median_bulge_mm: float = float("nan")   # of the agreeing frames, away from the ground
    chord_angle_deg: float = float("nan")   # the body's chord against the mapping's x axis

    @property
    def confidence(self) -> float:
        """The share of the bent frames that agree (1.0: all)."""
        return self.agreeing / self.bent_frames if self.bent_frames else 1.0

    def describe(self) -> str:
        what = ("the plane mapping's height axis pointed into the ground: flipped"
                if self.flipped else "the plane mapping's height axis points up: kept")
        if self.source == "given":
            return f"{what} (as --height-axis says)"
        return (f"{what} ({self.agreeing} of {self.bent_frames} bent frames agree, in the "
                f"first {self.frames_seen}; median bend {self.median_bulge_mm:.2f} mm off the "
                f"chord)")

    def as_dict(self) -> dict:
        return {"height_axis": "down" if self.flipped else "up", "flipped": self.flipped,
                "source": self.source, "frames_seen": self.frames_seen,
                "bent_frames": self.bent_frames, "agreeing": self.agreeing,
                "confidence": self.confidence, "median_bulge_mm": self.median_bulge_mm,
                "chord_angle_deg": self.chord_angle_deg,
                "left_foot": "the end at the lower x of the plane mapping",
                "summary": self.describe()}


def given(height_axis: str) -> GroundOrientation | None:
    """The orientation a user gave ("up": the mapping as it is, "down": flipped); None for
    "auto" (from the data)."""
    if height_axis not in HEIGHT_AXES:
        raise GroundError(f"height axis {height_axis!r}: give one of {', '.join(HEIGHT_AXES)}")
    return None if height_axis == "auto" else GroundOrientation(height_axis == "down", "given")


def oriented(cal: CameraCalibration, orientation: GroundOrientation | None
             ) -> CameraCalibration:
    """`cal` with its plane mapping's height axis flipped where `orientation` says (a
    reflection y -> -y after the homography: x, the scale and the distortion unchanged)."""
    if orientation is None or not orientation.flipped or cal.plane_homography is None:
        return cal
    return replace(cal, plane_homography=np.diag([1.0, -1.0, 1.0]) @ cal.plane_homography)


class GroundFinder:
    """Reads frames' markers (plane mm by the mapping as given, in the tracker's order along
    x) until the data decides which side is up; `add` returns the decision once made, and
    raises GroundError when `hold_frames` frames have not decided it."""

    def __init__(self, hold_frames: int = HOLD_FRAMES):
        if hold_frames < 1:
            raise GroundError(f"the ground search needs at least 1 frame, got {hold_frames}")
        self.hold_frames = hold_frames
        self.frames = 0
        self.up: list[Bulge] = []      # bent frames whose body bends to +y of the mapping
        self.down: list[Bulge] = []

    def add(self, points_mm: np.ndarray | None) -> GroundOrientation | None:
        """One frame: its markers (K, 2) in order along x, or None when some were not seen."""
        self.frames += 1
        if points_mm is not None and np.all(np.isfinite(points_mm)):
            b = chord_bulge(points_mm)
            if b.chord_mm > 0 and abs(b.bulge_mm) >= MIN_BULGE_SHARE * b.chord_mm:
                (self.up if b.bulge_mm > 0 else self.down).append(b)
        major, minor = sorted((self.up, self.down), key=len, reverse=True)
        if len(major) >= DECIDE_FRAMES and len(minor) <= 0.1 * len(major):
            return self._decide(major is self.down)
        if self.frames >= self.hold_frames:
            raise GroundError(self.undecided())
        return None

    def undecided(self) -> str:
        """Why the frames so far do not decide, with the fix."""
        if self.up or self.down:
            why = (f"the body bends to both sides of the plane in the first {self.frames} "
                   f"frames ({len(self.up)} up, {len(self.down)} down): markers mis-ordered "
                   "or mis-detected")
        else:
            why = (f"the body lies flat (or markers are missing) in all the first "
                   f"{self.frames} frames")
        return (f"{why}, so the data cannot tell which side of the locomotion plane is the "
                f"ground; {FIX}")

    def _decide(self, flipped: bool) -> GroundOrientation:
        agree = self.down if flipped else self.up
        angle = float(np.degrees(np.median([b.angle_rad for b in agree])))
        if abs(angle) > MAX_AXIS_ANGLE_DEG:
            raise GroundError(
                f"the body's chord lies at {angle:.0f} degrees to the plane mapping's x axis: "
                "the mapping's x axis must run along the ground (calibrate the plane with the "
                "checkerboard's rows along the ground)")
        return GroundOrientation(
            flipped, "data", self.frames, len(self.up) + len(self.down), len(agree),
            float(np.median([abs(b.bulge_mm) for b in agree])), -angle if flipped else angle)
