"""One camera frame's whole way to an event: the markers with identity, the A(t) fit and the
pose, the fitted body drawn back in pixels, the image encoded, as one `events.Frame`.

    pipe = FramePipeline(fitter, calibration, TrackConfig(spec, n_markers=7, leds_px=leds))
    for frame in source.frames():
        for step in pipe.process(frame):    # step.event: the events.Frame; step.row: the
            ...                             # tracker's view (LED levels, notes, missing)
    for step in pipe.flush():               # the frames still held when the source ends
        ...

Which side of the locomotion plane is up comes from the data (camera/ground.py): until the
first clearly bent frames decide it, the pipeline holds its frames back (at most
`TrackConfig.ground_hold_frames`, then GroundError says how to give it), and releases them
fitted with the plane mapping as decided; `ground` records the decision. So a live run, the
offline `track` and `replay --retrack/--refit` all orient the plane the same way, and a mapping
mirrored top to bottom, or an image turned with its mapping, gives the same fits.

Every frame loop of the project goes through this stage: the live run (`experiment`), the
offline `track`, `replay --retrack` (`retrack`: the recorded image again) and `--refit`
(`refit`: the recorded markers again), and `bench run`, which reads the per-stage timings
of the last step from `timings`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from .. import events as ev
from ..errors import InchwormError
from ..model.shape_fit import FitResult, ShapeFitter
from .calibration import CameraCalibration
from .ground import GroundError, GroundFinder, GroundOrientation, given, oriented
from .sources import Frame
from .track import FrameResult, TrackConfig, Tracker

JPEG_QUALITY = 90


class PipelineError(InchwormError):
    """A frame the pipeline cannot take (it cannot be encoded or decoded)."""


@dataclass(frozen=True)
class Step:
    event: ev.Frame
    row: FrameResult


@dataclass
class Timings:
    """Seconds the last step spent in each stage."""

    detect: float = 0.0     # markers in their windows, identity, px -> mm
    fit: float = 0.0        # the A(t) fit and pose
    model: float = 0.0      # the fitted body as a curve in pixels
    encode: float = 0.0     # JPEG encoding (0 when the camera delivered JPEG)


def encode_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise PipelineError("JPEG encoding of a frame failed")
    return buf.tobytes()


class FramePipeline:
    """The per-frame stage (see the module docstring). `encode` False leaves the event's
    image empty where the source delivered none (offline tracking that records nothing)."""

    def __init__(self, fitter: ShapeFitter, calibration: CameraCalibration,
                 config: TrackConfig, encode: bool = True):
        self.fitter, self.config = fitter, config
        #: the calibration as given, and as oriented once the ground is known
        self.given_calibration = calibration
        #: which side of the plane is up: given, or from the data (None until decided)
        self.ground: GroundOrientation | None = given(config.height_axis)
        self.calibration = oriented(calibration, self.ground)
        self.tracker = Tracker(fitter, self.calibration, config)
        self.encode = encode
        self.timings = Timings()
        self._guess: FitResult | None = None   # warm start of `refit`
        self._finder = GroundFinder(config.ground_hold_frames)
        self._held: list[Step] = []
        self._camera_of: CameraCalibration | None = None
        self._camera_pose: tuple[float, ...] = ()

    @property
    def n_markers(self) -> int:
        return self.config.n_markers

    @property
    def held(self) -> int:
        """Frames held back while the data decides which side is up."""
        return len(self._held)

    def process(self, frame: Frame, dropped_before: int = 0) -> list[Step]:
        """Track and fit one frame from a source: the steps now ready (none while the frame
        is held back, then every held frame and this one)."""
        row = self.tracker.step(frame.image, frame.t_ns / 1e9)
        t0 = time.perf_counter()
        data = frame.jpeg
        if data is None and self.encode:
            data = encode_jpeg(frame.image)
        t1 = time.perf_counter()
        h, w = frame.image.shape[:2]
        event = self._event(frame.t_ns, frame.index, w, h, data or b"", row.markers_px,
                            row.fit, dropped_before)
        self.timings = Timings(*self.tracker.timings, time.perf_counter() - t1, t1 - t0)
        return self._ready(Step(event, row))

    def retrack(self, recorded: ev.Frame) -> list[Step]:
        """A recorded frame tracked again from its image (the recorded bytes are kept)."""
        grey = self.config.spec.brightness is not None
        img = cv2.imdecode(np.frombuffer(recorded.data, np.uint8),
                           cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
        if img is None:
            raise PipelineError(f"frame {recorded.index} does not decode")
        row = self.tracker.step(img, recorded.t_ns / 1e9)
        return self._ready(Step(self._refitted(recorded, row.markers_px, row.fit), row))

    def refit(self, recorded: ev.Frame) -> list[ev.Frame]:
        """A recorded frame fitted again from its recorded markers: the frames now ready."""
        px = recorded.markers_px
        fit = self._fit_px(px)
        row = FrameResult(recorded.t_ns / 1e9, px, ~np.isfinite(px[:, 0]) if px.size else
                          np.zeros(0, bool), fit, np.zeros(0))
        return [s.event for s in self._ready(Step(self._refitted(recorded, px, fit), row))]

    def flush(self) -> list[Step]:
        """At the end of the frames: none is held once the data has decided which side is up;
        frames still held (the body never clearly bent) are GroundError, with the fix."""
        if self.ground is None and self._held:
            raise GroundError(self._finder.undecided())
        return self.release()

    def release(self) -> list[Step]:
        """The frames held back, as they are (fitted with the mapping as given, where the
        ground is still undecided): for a run that ends before the data decided, so that
        nothing it filmed is lost."""
        held, self._held = self._held, []
        return held

    def ground_record(self) -> dict:
        """Which side of the plane is up, how it was decided (for a result or a session's
        metadata), or why it is not yet."""
        if self.ground is None:
            return {"decided": False, "frames_seen": self._finder.frames,
                    "why": self._finder.undecided()}
        return {"decided": True, **self.ground.as_dict()}

    # -- the ground --------------------------------------------------------------------------
    def _ready(self, step: Step) -> list[Step]:
        if self.ground is not None:
            return [step]
        self._held.append(step)
        px = step.event.markers_px
        seen = px.shape[0] == self.n_markers and bool(np.all(np.isfinite(px)))
        decision = self._finder.add(self.given_calibration.pixels_to_plane_mm(px) if seen
                                    else None)
        if decision is None:
            return []
        self.ground = decision
        if not decision.flipped:
            return self.release()
        # the held frames fitted again in the plane as oriented, each from the last good fit
        # before it, as they would have been with the mapping the right way up from the start
        self.calibration = self.tracker.cal = oriented(self.given_calibration, decision)
        self._guess = None
        out = []
        for s in self.release():
            fit = self._fit_px(s.event.markers_px)
            out.append(Step(self._refitted(s.event, s.event.markers_px, fit),
                            replace(s.row, fit=fit)))
        self.tracker.last_fit = self._guess
        return out

    def _fit_px(self, px: np.ndarray) -> FitResult:
        """The fit of markers (K, 2) px, NaN where not seen, from the last good one."""
        n = self.config.n_markers
        seen = np.isfinite(px[:, 0]) if px.size else np.zeros(0, bool)
        mm = np.full((n, 2), np.nan)
        if px.shape[0] == n and seen.any():
            mm[seen] = self.calibration.pixels_to_plane_mm(px[seen])
        fit = self.fitter.fit(mm, guess=self._guess)
        if fit.ok:
            self._guess = fit
        return fit

    # -- events ------------------------------------------------------------------------------
    def _camera(self) -> tuple[float, ...]:
        """The camera's pose in the plane as oriented ((x, y, z) mm, (qx, qy, qz, qw))."""
        cal = self.calibration
        if self._camera_of is not cal:
            pose = cal.camera_in_plane()
            self._camera_pose = () if pose is None else (
                *map(float, pose[1]), *map(float, Rotation.from_matrix(pose[0]).as_quat()))
            self._camera_of = cal
        return self._camera_pose

    def _markers_mm(self, px: np.ndarray) -> np.ndarray:
        mm = np.full(px.shape, np.nan)
        seen = np.isfinite(px[:, 0]) if px.size else np.zeros(0, bool)
        if seen.any():
            mm[seen] = self.calibration.pixels_to_plane_mm(px[seen])
        return mm.reshape(-1, 2)

    def _fit_fields(self, markers_px: np.ndarray, fit: FitResult) -> dict:
        sa = fit.sigma_a if fit.ok else (float("nan"), float("nan"))
        sx = float(np.sqrt(fit.covariance[2, 2])) if fit.ok else float("nan")
        curve_mm = self.fitter.curve_mm(fit) if fit.ok else np.empty((0, 2))
        curve_px = self.calibration.plane_mm_to_pixels(curve_mm) if fit.ok else \
            np.empty((0, 2))
        return {"markers_px": markers_px, "curve_px": curve_px, "fit_ok": fit.ok,
                "a_left": fit.a_left, "a_right": fit.a_right, "sigma_a_left": sa[0],
                "sigma_a_right": sa[1], "foot_x_mm": fit.pose[0], "foot_y_mm": fit.pose[1],
                "theta_rad": fit.pose[2], "residual_rms_mm": fit.residual_rms_mm,
                "markers_seen": fit.n_markers, "sigma_foot_x_mm": sx,
                "markers_mm": self._markers_mm(markers_px), "curve_mm": curve_mm,
                "camera_in_plane": self._camera()}

    def _event(self, t_ns: int, index: int, width: int, height: int, data: bytes,
               markers_px: np.ndarray, fit: FitResult, dropped_before: int) -> ev.Frame:
        return ev.Frame(t_ns=t_ns, index=index, width=width, height=height,
                        image_format="jpeg", data=data, dropped_before=dropped_before,
                        publish_ns=time.time_ns(), **self._fit_fields(markers_px, fit))

    def _refitted(self, recorded: ev.Frame, markers_px: np.ndarray, fit: FitResult
                  ) -> ev.Frame:
        return replace(recorded, **self._fit_fields(markers_px, fit))
