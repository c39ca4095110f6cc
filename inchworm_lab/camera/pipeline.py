"""One camera frame's whole way to an event: the markers with identity, the A(t) fit and the
pose, the fitted body drawn back in pixels, the image encoded, as one `events.Frame`.

    pipe = FramePipeline(fitter, calibration, TrackConfig(spec, n_markers=7, leds_px=leds))
    for frame in source.frames():
        step = pipe.process(frame)          # step.event: the events.Frame; step.row: the
                                            # tracker's view (LED levels, notes, missing)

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

from .. import events as ev
from ..errors import InchwormError
from ..model.shape_fit import FitResult, ShapeFitter
from .calibration import CameraCalibration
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
        self.fitter, self.calibration, self.config = fitter, calibration, config
        self.tracker = Tracker(fitter, calibration, config)
        self.encode = encode
        self.timings = Timings()
        self._guess: FitResult | None = None   # warm start of `refit`

    @property
    def n_markers(self) -> int:
        return self.config.n_markers

    def process(self, frame: Frame, dropped_before: int = 0) -> Step:
        """Track and fit one frame from a source."""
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
        return Step(event, row)

    def retrack(self, recorded: ev.Frame) -> Step:
        """A recorded frame tracked again from its image (the recorded bytes are kept)."""
        grey = self.config.spec.brightness is not None
        img = cv2.imdecode(np.frombuffer(recorded.data, np.uint8),
                           cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
        if img is None:
            raise PipelineError(f"frame {recorded.index} does not decode")
        row = self.tracker.step(img, recorded.t_ns / 1e9)
        return Step(self._refitted(recorded, row.markers_px, row.fit), row)

    def refit(self, recorded: ev.Frame) -> ev.Frame:
        """A recorded frame fitted again from its recorded markers."""
        n = self.config.n_markers
        px = recorded.markers_px
        seen = np.isfinite(px[:, 0]) if px.size else np.zeros(0, bool)
        mm = np.full((n, 2), np.nan)
        if px.shape[0] == n and seen.any():
            mm[seen] = self.calibration.pixels_to_plane_mm(px[seen])
        fit = self.fitter.fit(mm, guess=self._guess)
        if fit.ok:
            self._guess = fit
        return self._refitted(recorded, px, fit)

    def _curve(self, fit: FitResult) -> np.ndarray:
        if not fit.ok:
            return np.empty((0, 2))
        return self.calibration.plane_mm_to_pixels(self.fitter.curve_mm(fit))

    def _fit_fields(self, markers_px: np.ndarray, fit: FitResult) -> dict:
        sa = fit.sigma_a if fit.ok else (float("nan"), float("nan"))
        sx = float(np.sqrt(fit.covariance[2, 2])) if fit.ok else float("nan")
        return {"markers_px": markers_px, "curve_px": self._curve(fit), "fit_ok": fit.ok,
                "a_left": fit.a_left, "a_right": fit.a_right, "sigma_a_left": sa[0],
                "sigma_a_right": sa[1], "foot_x_mm": fit.pose[0], "foot_y_mm": fit.pose[1],
                "theta_rad": fit.pose[2], "residual_rms_mm": fit.residual_rms_mm,
                "markers_seen": fit.n_markers, "sigma_foot_x_mm": sx}

    def _event(self, t_ns: int, index: int, width: int, height: int, data: bytes,
               markers_px: np.ndarray, fit: FitResult, dropped_before: int) -> ev.Frame:
        return ev.Frame(t_ns=t_ns, index=index, width=width, height=height,
                        image_format="jpeg", data=data, dropped_before=dropped_before,
                        publish_ns=time.time_ns(), **self._fit_fields(markers_px, fit))

    def _refitted(self, recorded: ev.Frame, markers_px: np.ndarray, fit: FitResult
                  ) -> ev.Frame:
        return replace(recorded, **self._fit_fields(markers_px, fit))
