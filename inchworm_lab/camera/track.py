"""Tracking: markers with identity frame to frame, LED states, and the A(t) fit per frame.

Identity is the order along the body: a frame with all markers orders them along the
locomotion plane's x axis (the left foot at the lower x, whichever way the image is turned:
camera/ground.py decides which side of the plane is up); a frame
with some missing assigns detections to each marker's last position (or its model prediction)
by minimum-cost matching with a gate, so a marker not seen is reported missing, never invented;
its position is then predicted from the shape fit and flagged as predicted.
"""

from __future__ import annotations

import itertools
import re
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..model.shape_fit import FitResult, ShapeFitter
from .calibration import CameraCalibration
from .ground import HOLD_FRAMES
from .markers import Detection, MarkerSpec, detect, detect_windows

#: at most this many blobs beyond the markers are sorted out by the shape fit
EXTRA_BLOBS = 3
#: a track or run in which more than this share of the frames cannot be fitted says so: a
#: warning, the result's `too_many_unfitted`, a non-zero exit status (`--max-unfitted`)
MAX_UNFITTED_SHARE = 0.05


@dataclass
class TrackConfig:
    spec: MarkerSpec
    n_markers: int = 7
    gate_px: float = 12.0
    roi_margin_px: int = 25
    #: per-marker windows (the model-ROI mode): half size = marker radius + this margin
    window_margin_px: int = 6
    leds_px: tuple = ()             # ((x, y, r), ...) LED discs, left then right
    led_threshold: float = 128.0
    #: which way the plane mapping's height axis points: "auto" (from the data, see
    #: camera/ground.py), "up" (as it is) or "down" (flipped)
    height_axis: str = "auto"
    #: frames the pipeline holds back, at most, while the data decides it
    ground_hold_frames: int = HOLD_FRAMES


@dataclass
class FrameResult:
    t_s: float
    markers_px: np.ndarray          # (K, 2), NaN where not seen
    missing: np.ndarray             # (K,) bool
    fit: FitResult
    led_level: np.ndarray           # mean brightness in each LED disc
    notes: list[str] = field(default_factory=list)


class Tracker:
    def __init__(self, fitter: ShapeFitter, calibration: CameraCalibration, config: TrackConfig):
        self.fitter, self.cal, self.cfg = fitter, calibration, config
        self.last_px: np.ndarray | None = None
        self.last_fit: FitResult | None = None
        self._radius_px = 0.0  # the markers' radius from their last detected areas
        self._led_boxes: list = []
        self._px_mm: float | None = None  # the plane's mm per px, once needed
        self.timings = (0.0, 0.0)

    def _leds(self, frame: np.ndarray) -> np.ndarray:
        """Mean brightness in each LED disc (from the disc's bounding box only)."""
        if not self.cfg.leds_px:
            return np.zeros(0)
        if not self._led_boxes or self._led_boxes[0][0] != frame.shape[:2]:
            self._led_boxes = []
            for x, y, r in self.cfg.leds_px:
                x0, y0 = max(int(np.floor(x - r)), 0), max(int(np.floor(y - r)), 0)
                x1, y1 = int(np.ceil(x + r)) + 1, int(np.ceil(y + r)) + 1
                yy, xx = np.mgrid[y0:y1, x0:x1]
                disc = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
                self._led_boxes.append((frame.shape[:2], (slice(y0, y1), slice(x0, x1)),
                                        disc))
        return np.array([float(frame[box][disc[:frame[box].shape[0], :frame[box].shape[1]]]
                               .mean()) for _, box, disc in self._led_boxes])

    def _detect(self, frame: np.ndarray) -> tuple[np.ndarray | None, Detection | None]:
        """Markers in identity order from per-marker windows around the last positions when
        all are found there; else a Detection from the markers' bounding box, or the whole
        frame when that misses some."""
        k, blank = self.cfg.n_markers, self.cfg.leds_px
        if self.last_px is None or not np.all(np.isfinite(self.last_px)):
            return None, detect(frame, self.cfg.spec, blank=blank)
        if self._radius_px > 0:
            half = int(np.ceil(self._radius_px)) + self.cfg.window_margin_px
            px, found = detect_windows(frame, self.cfg.spec, self.last_px, half, blank=blank)
            if found.all() and self._in_order(px):
                return px, None
        lo = np.floor(self.last_px.min(axis=0)) - self.cfg.roi_margin_px
        hi = np.ceil(self.last_px.max(axis=0)) + self.cfg.roi_margin_px
        roi = (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))
        det = detect(frame, self.cfg.spec, roi=roi, blank=blank)
        if det.count < k:  # lost something: look at the whole frame
            det = detect(frame, self.cfg.spec, blank=blank)
        return None, det

    def step(self, frame: np.ndarray, t_s: float) -> FrameResult:
        k = self.cfg.n_markers
        t0 = time.perf_counter()
        levels = self._leds(frame)
        px, det = self._detect(frame)
        notes = []
        if px is not None:
            pass  # found in their own windows: identity from the prediction
        elif det is None:
            raise AssertionError("_detect returns a Detection when windows fail")
        elif det.ambiguous is not None and det.count >= k:
            # colour markers chosen as a set (markers/choose.py) where another set scores
            # nearly as well: not a frame to fit, whichever set the chooser leaned to
            px = np.full((k, 2), np.nan)
            notes.append(det.ambiguous)
        elif det.count == k:
            # all seen: the order along the plane's x is the order along the body (a side
            # view of the inchworm never folds back along the ground), valid even across an
            # instantaneous step
            px = self._along_x(det.centres_px)
            self._radius_px = float(np.sqrt(np.max(det.areas_px) / np.pi))
        elif self.last_px is None and k < det.count <= k + EXTRA_BLOBS:
            # more blobs than markers before anything is known (lit sync LEDs not given as
            # --leds, a reflection): the k, in order along x, that the body's shape fits best
            px, why = self._best_subset(self._along_x(det.centres_px))
            notes.append(why)
        elif self.last_px is None:
            px = np.full((k, 2), np.nan)
            notes.append(f"{det.count} of {k} markers before the first complete frame")
        else:
            px = np.full((k, 2), np.nan)
            ref = self.last_px.copy()
            if self.last_fit is not None and self.last_fit.ok:
                pred = self._predicted_px(self.last_fit)
                ref = np.where(np.isfinite(ref), ref, pred)
            if det.count:
                cost = np.linalg.norm(ref[:, None] - det.centres_px[None], axis=-1)
                cost = np.where(np.isfinite(cost), cost, 1e6)
                rows, cols = linear_sum_assignment(cost)
                for r, c in zip(rows, cols, strict=True):
                    if cost[r, c] <= self.cfg.gate_px:
                        px[r] = det.centres_px[c]
                extra = det.count - int(np.sum(np.isfinite(px[:, 0])))
                if extra > 0:
                    notes.append(f"{extra} detections outside the gate ignored")
        missing = ~np.isfinite(px[:, 0])
        mm = np.full((k, 2), np.nan)
        if np.any(~missing):
            mm[~missing] = self.cal.pixels_to_plane_mm(px[~missing])
        t1 = time.perf_counter()
        fit = self.fitter.fit(mm, guess=self.last_fit)
        #: seconds the last step spent detecting (with identity and px -> mm) and fitting
        self.timings = (t1 - t0, time.perf_counter() - t1)
        if fit.ok:
            self.last_fit = fit
            if np.all(~missing):
                self.last_px = px
            elif self.last_px is not None:
                self.last_px = np.where(missing[:, None], self.last_px, px)
        return FrameResult(t_s, px, missing, fit, levels, notes)

    def _along_x(self, px: np.ndarray) -> np.ndarray:
        """Detections in order along the locomotion plane's x axis."""
        return px[np.argsort(self.cal.pixels_to_plane_mm(px)[:, 0], kind="stable")]

    def _in_order(self, px: np.ndarray) -> bool:
        """Markers found in their windows are still in order along the plane's x, a pixel or
        more apart (no two windows took the same blob)."""
        if self._px_mm is None:
            self._px_mm = self.cal.mm_per_px() or 0.0
        return bool(np.min(np.diff(self.cal.pixels_to_plane_mm(px)[:, 0])) > self._px_mm)

    def _best_subset(self, blobs: np.ndarray) -> tuple[np.ndarray, str]:
        """The k of the blobs (ordered along x) whose shape fit has the smallest residual,
        when that fit is good; else all NaN."""
        k = self.cfg.n_markers
        best, best_rms = None, np.inf
        for keep in itertools.combinations(range(len(blobs)), k):
            fit = self.fitter.fit(self.cal.pixels_to_plane_mm(blobs[list(keep)]))
            if fit.ok and fit.residual_rms_mm < best_rms:
                best, best_rms = blobs[list(keep)], fit.residual_rms_mm
        if best is None:
            return (np.full((k, 2), np.nan),
                    f"{len(blobs)} of {k} markers and no {k} of them fit the body")
        return best, (f"{len(blobs)} blobs for {k} markers: kept the {k} the body fits best "
                      f"({best_rms:.3f} mm RMS); give the sync LEDs as --leds")

    def _predicted_px(self, fit: FitResult) -> np.ndarray:
        """Marker pixels predicted by a fit (plane mm -> distorted px)."""
        return self.cal.plane_mm_to_pixels(fit.predicted_mm)

def led_edges(t_s: np.ndarray, level: np.ndarray, threshold: float) -> list[tuple[float, int]]:
    """(time, new state) of each LED edge, timed between frames by linear interpolation of the
    disc's mean brightness through the threshold (sub-frame timing)."""
    on = level > threshold
    out = []
    for i in np.flatnonzero(on[1:] != on[:-1]):
        a, b = level[i], level[i + 1]
        frac = (threshold - a) / (b - a) if b != a else 0.5
        out.append((float(t_s[i] + frac * (t_s[i + 1] - t_s[i])), int(on[i + 1])))
    return out


@dataclass(frozen=True)
class Cycle:
    """One gait cycle the video bounds: from a start to the next (or to the video's end,
    `complete` False when that is short of a period); `bounded_by` the LED edges or A(t)."""

    start_s: float
    end_s: float
    displacement_mm: float
    complete: bool
    bounded_by: str


def cycle_starts_from_a(t_s: np.ndarray, a_left: np.ndarray) -> list[float]:
    """Cycle starts without LEDs: where the left side's fitted A rises through 10% of its
    peak after being below 5% (the left coil switches on at each cycle's start), timed by
    interpolation between frames."""
    ok = np.isfinite(a_left)
    if ok.sum() < 3:
        return []
    t, a = t_s[ok], a_left[ok]
    top = float(np.max(a))
    if not top > 0:
        return []
    hi, lo = 0.10 * top, 0.05 * top
    starts, armed = [], a[0] < lo
    for i in range(1, a.size):
        if a[i] < lo:
            armed = True
        elif armed and a[i - 1] < hi <= a[i]:
            frac = (hi - a[i - 1]) / (a[i] - a[i - 1])
            starts.append(float(t[i - 1] + frac * (t[i] - t[i - 1])))
            armed = False
    return starts


def cycle_table(t_s: np.ndarray, foot_x: np.ndarray, starts: list[float],
                bounded_by: str) -> list[Cycle]:
    """Every cycle from each start to the next; after the last start, to the last fitted
    frame, complete when that spans the period (the median spacing of the starts)."""
    ok = np.isfinite(foot_x)
    if not starts or ok.sum() < 2:
        return []
    t, x = t_s[ok], foot_x[ok]
    starts = [s for s in starts if t[0] <= s <= t[-1]]
    if not starts:
        return []
    period = float(np.median(np.diff(starts))) if len(starts) > 1 else None
    ends = list(starts[1:])
    last_end = t[-1] if period is None else min(t[-1], starts[-1] + period)
    if last_end > starts[-1]:
        ends.append(float(last_end))
    out = []
    for s, e in zip(starts, ends, strict=False):
        complete = e in starts or (period is not None and e - s >= period * (1 - 1e-6))
        dx = float(np.interp(e, t, x) - np.interp(s, t, x))
        out.append(Cycle(float(s), float(e), dx, bool(complete), bounded_by))
    return out


@dataclass(frozen=True)
class UnusedKind:
    """Frames not used for one kind of reason: how many, the worst value where the reason has
    one (the largest residual, the fewest markers), and the first frame's own reason."""

    kind: str
    frames: int
    worst: float | None
    unit: str
    example: str

    def __str__(self) -> str:
        worst = "" if self.worst is None else (
            f" (max {self.worst:.3g} {self.unit})" if self.unit == "mm"
            else f" (fewest {self.worst:.0f} {self.unit})")
        return f"{self.kind}: {self.frames} frame{'s' if self.frames != 1 else ''}{worst}"


#: the reasons a frame is not used (the fit's, model/shape_fit.py, and the tracker's notes),
#: as (pattern, kind, the number that is worst when largest (+1) or smallest (-1), its unit)
_KINDS = (
    (re.compile(r"residual RMS (\S+) mm above ([.\d]+)"),
     "residual RMS above {1} mm", 1, "mm"),
    (re.compile(r"only (\d+) markers seen \(need (\d+)\)"),
     "fewer than {1} markers seen", -1, "markers"),
    (re.compile(r"(\d+) of (\d+) markers before the first complete frame"),
     "markers missing before the first complete frame", -1, "markers"),
    (re.compile(r"(\d+) of (\d+) markers and no \d+ of them fit the body"),
     "more blobs than markers and no set of them fits the body", None, ""),
    (re.compile(r"ambiguous marker set"), "ambiguous marker set", None, ""),
)
_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?")


def unused_kind(reason: str) -> tuple[str, float | None, str, int]:
    """A reason's kind, its value, the value's unit and which way it is worse."""
    for pattern, kind, worse, unit in _KINDS:
        m = pattern.search(reason)
        if m:
            try:
                value = None if worse is None else float(m.group(1))
            except ValueError:
                value = None
            return kind.format(*m.groups()), value, unit, worse or 0
    return _NUMBER.sub("N", reason), None, "", 0


def group_unused(reasons: list[str]) -> list[UnusedKind]:
    """The reasons frames were not used, grouped by kind, most frames first."""
    groups: dict[str, list] = {}
    for why in reasons:
        kind, value, unit, worse = unused_kind(why)
        g = groups.setdefault(kind, [0, None, unit, worse, why])
        g[0] += 1
        if value is not None and not np.isnan(value):
            g[1] = value if g[1] is None else (max(g[1], value) if worse > 0
                                               else min(g[1], value))
    out = [UnusedKind(k, n, v, unit, ex) for k, (n, v, unit, _, ex) in groups.items()]
    return sorted(out, key=lambda u: -u.frames)


def unfitted_problem(failed: int, frames: int, max_share: float,
                     unused: list[UnusedKind]) -> str | None:
    """The warning for a track or run in which more than `max_share` of the frames could not
    be fitted (None when not)."""
    if frames == 0 or failed <= max_share * frames:
        return None
    return (f"{failed} of {frames} frames ({100 * failed / frames:.1f}%) could not be fitted, "
            f"more than the {100 * max_share:g}% allowed (--max-unfitted): the displacement "
            "is not to be trusted; most often: " + (str(unused[0]) if unused else "-"))
