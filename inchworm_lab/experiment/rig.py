"""Rigs: a board and a camera on one clock. The experiment runs the same loop on either.

* `SimulatedRig` (the default of `run`): the simulated board (`sim://?clock=virtual`, with
  its SMA thermal lag) and a simulated camera (`scene://`) that renders the robot as the
  board's coils shape it and as a twin physics with hidden friction moves it. The clock is
  virtual: each frame advances the board to the frame's time, so a run goes faster than real
  time and is reproducible.
* `RealRig`: a serial port (or any pyserial URL) and a camera (device index or path, stream
  URL, or a video file played at its own frame rate), on the host's clock, the camera read by
  a capture thread whose queue drops the oldest frame (counted) when processing falls behind.

Session time is integer ns since the Unix epoch (host time), so recordings carry dates;
board times stay in board µs beside it.
"""

from __future__ import annotations

import queue
import threading
import time
import urllib.parse
from collections.abc import Iterator
from dataclasses import dataclass, fields
from typing import Protocol

import cv2
import numpy as np

from ..board.driver import Board
from ..board.interface import BoardDevice
from ..camera.calibration import CameraCalibration
from ..camera.scene import SceneCamera, SceneStyle, render
from ..camera.sources import Frame, FrameSource, SourceError, open_source
from ..errors import UsageError
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter
from ..progress import SILENT, Progress
from ..store import COMPILING_NOTE, kernels_compiled, load_surrogate
from .twin import DEFAULT_HIDDEN, Twin, hidden_params


class Rig(Protocol):
    @property
    def board(self) -> BoardDevice: ...

    @property
    def camera(self) -> FrameSource: ...

    @property
    def calibration(self) -> CameraCalibration: ...

    @property
    def simulated(self) -> bool: ...

    @property
    def leds_px(self) -> tuple:
        """LED discs (x, y, r) px kept out of marker detection (known on the simulated rig)."""

    def now_ns(self) -> int:
        """Session time now (ns since the epoch)."""

    def close(self) -> None: ...


@dataclass(frozen=True)
class SceneOptions:
    """The simulated camera and the hidden twin, from a `scene://?key=value&...` URL."""

    fps: float = 30.0
    size: str = "640x480"
    noise: float = 2.0
    quality: int = 90              # JPEG quality of the simulated camera's MJPEG stream
    seed: int = 0
    ss: int = 2                    # supersampling of the body outline
    x_start_mm: float = 15.0
    f_gnd_mm: float = DEFAULT_HIDDEN["f_gnd_mm"]
    c_min_mm: float = DEFAULT_HIDDEN["c_min_mm"]
    mu_low_scale: float = DEFAULT_HIDDEN["mu_low_scale"]
    mu_high_scale: float = DEFAULT_HIDDEN["mu_high_scale"]
    #: the camera stops delivering at this time (s; 0: never), as an unplugged webcam
    lose_at_s: float = 0.0

    @classmethod
    def parse(cls, url: str) -> SceneOptions:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "scene":
            raise UsageError(f"{url!r}: a simulated camera URL starts with scene://")
        known = {f.name: f.type for f in fields(cls)}
        kw: dict = {}
        for key, values in urllib.parse.parse_qs(parts.query).items():
            if key not in known:
                raise UsageError(f"{url}: unknown option {key!r}; known: {sorted(known)}")
            v = values[-1]
            try:
                kw[key] = v if key == "size" else int(v) if known[key] in ("int", int) \
                    else float(v)
            except ValueError:
                raise UsageError(f"{url}: {key}={v!r} is not a number") from None
        opts = cls(**kw)
        opts.dimensions()  # validate
        if not (0 < opts.fps <= 240 and 0 <= opts.noise <= 50 and 1 <= opts.quality <= 100
                and 1 <= opts.ss <= 8):
            raise UsageError(f"{url}: fps in (0, 240], noise in [0, 50], quality 1..100, "
                             "ss 1..8")
        return opts

    def dimensions(self) -> tuple[int, int]:
        try:
            w, h = (int(v) for v in self.size.lower().split("x"))
        except ValueError:
            raise UsageError(f"size {self.size!r}: use WIDTHxHEIGHT, e.g. 640x480") from None
        if not (160 <= w <= 4096 and 120 <= h <= 4096):
            raise UsageError(f"size {self.size}: 160x120 to 4096x4096")
        return w, h

    def camera(self) -> SceneCamera:
        """The scene camera: the 640x480 one of the simulated scene, scaled to this size."""
        w, h = self.dimensions()
        return SceneCamera(w, h, 900.0 * w / 640.0, origin_px=(w * 0.1, h * 0.69))


class SimulatedRig:
    """The simulated board and camera on a virtual clock (see the module docstring)."""

    simulated = True

    def __init__(self, robot: RobotParams, scene: SceneOptions | None = None,
                 board_url: str = "sim://?clock=virtual", progress: Progress = SILENT):
        if "clock=virtual" not in board_url:
            board_url += ("&" if "?" in board_url else "?") + "clock=virtual"
        self.robot, self.scene = robot, scene or SceneOptions()
        self.epoch_ns = time.time_ns()
        self._now_us = 0
        self.board = Board.open(board_url, heartbeat_s=None, clock_ns=self.now_ns)
        self.port = self.board.port        # the sim:// serial: its clock and SMA state
        for sma in self.port.sma:
            sma.a_sat = robot.a_max_cm
        if not kernels_compiled():
            progress.note(COMPILING_NOTE)
        sur = load_surrogate(robot, progress=progress)
        self.hidden = hidden_params(robot, self.scene.f_gnd_mm, self.scene.c_min_mm,
                                    self.scene.mu_low_scale, self.scene.mu_high_scale)
        self.twin = Twin(self.hidden, self.scene.x_start_mm, sur)
        self.cam = self.scene.camera()
        self.style = SceneStyle(noise=self.scene.noise, ss=self.scene.ss)
        self.calibration = self.cam.calibration()
        self.fitter = ShapeFitter(sur)
        self.fitter.prepare(progress)  # the scene renders its markers from their surrogate
        scale = self.cam.focal_px / self.cam.distance_mm
        self.leds_px = tuple((*self.cam.project(np.array([xz]))[0].tolist(),
                              self.style.led_radius_mm * scale + 1.0)
                             for xz in self.style.led_xz_mm)
        self.camera = _SceneSource(self)
        self.truth: list[tuple[int, float, float, float]] = []  # (t_ns, A_L, A_R, foot mm)
        self._noise: np.ndarray | None = None

    def now_ns(self) -> int:
        return self.epoch_ns + self._now_us * 1000

    def step_to(self, t_us: int) -> tuple[float, float, float]:
        """Feed the watchdog, advance the board to `t_us`, move the twin; (A_L, A_R, foot)."""
        self.board.heartbeat()
        self.port.advance_to_us(t_us)
        self._now_us = t_us
        new = self.port.actuation_since(self.twin.t_us)
        foot = self.twin.advance(new)
        a_l, a_r = self.twin.a
        self.truth.append((self.now_ns(), a_l, a_r, foot))
        return a_l, a_r, foot

    def render(self, a_l: float, a_r: float, foot_mm: float, t_s: float,
               rng: np.random.Generator) -> np.ndarray:
        leds = tuple(bool(v) for v in self.port.board.led)
        # the markers from their certified surrogate (within 2e-4 mm of the reference
        # positions, 1000x below the pixel), the reference's quadrature costing 3 ms a frame
        v = self.fitter.markers.evaluate(a_l, a_r) * 10.0
        k = v.size // 2
        pts = np.column_stack([v[:k], v[k:]])
        img, _ = render(self.fitter, self.cam, self.style, a_l, a_r, foot_mm, leds, t_s,
                        as_float=True, body_points_mm=pts)
        if self.style.noise > 0:
            if self._noise is None or self._noise.shape != img.shape:
                self._noise = np.empty(img.shape, np.float32)
            rng.standard_normal(out=self._noise, dtype=np.float32)
            self._noise *= np.float32(self.style.noise)
            img += self._noise
        np.clip(img, 0, 255, out=img)
        np.rint(img, out=img)
        return img.astype(np.uint8)

    def close(self) -> None:
        self.board.close()


class _SceneSource:
    """The simulated camera: a FrameSource that renders at virtual frame times and delivers
    JPEG as an MJPEG webcam does."""

    def __init__(self, rig: SimulatedRig):
        self.rig = rig
        self.name = "scene://"
        self.fps: float | None = rig.scene.fps
        self.frame_count: int | None = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frames(self) -> Iterator[Frame]:
        rng = np.random.default_rng(self.rig.scene.seed)
        quality = [cv2.IMWRITE_JPEG_QUALITY, self.rig.scene.quality]
        i = 0
        while True:
            t_us = int(round(i * 1e6 / self.rig.scene.fps))
            lose = self.rig.scene.lose_at_s
            if lose > 0 and t_us >= lose * 1e6:
                raise SourceError(f"scene://: no frame after {lose:g} s (simulated camera "
                                  "loss)")
            a_l, a_r, foot = self.rig.step_to(t_us)
            img = self.rig.render(a_l, a_r, foot, t_us / 1e6, rng)
            ok, jpeg = cv2.imencode(".jpg", img, quality)
            if not ok:
                raise SourceError("scene://: JPEG encoding failed")
            # what an MJPEG webcam delivers: the JPEG, and the frame decoded from it
            decoded = cv2.imdecode(jpeg, cv2.IMREAD_GRAYSCALE)
            if decoded is None:
                raise SourceError("scene://: JPEG decoding failed")
            yield Frame(i, self.rig.now_ns(), decoded, jpeg.tobytes())
            i += 1

    def close(self) -> None:
        pass


class RealRig:
    """A board on a serial port and a camera, on the host clock."""

    simulated = False

    def __init__(self, board_url: str, camera: str, calibration: CameraCalibration,
                 grey: bool = True, fps: float | None = None, leds_px: tuple = ()):
        self.leds_px = tuple(leds_px)
        self.epoch_offset_ns = time.time_ns() - time.monotonic_ns()
        self.calibration = calibration
        self.board = Board.open(board_url, clock_ns=self.now_ns)
        try:
            source = open_source(camera, fps=fps, grey=grey, realtime=True)
        except BaseException:
            self.board.close()
            raise
        self.camera = ThreadedSource(source, self.epoch_offset_ns)

    def now_ns(self) -> int:
        return time.monotonic_ns() + self.epoch_offset_ns

    def close(self) -> None:
        try:
            self.camera.close()
        finally:
            self.board.close()


class ThreadedSource:
    """Reads a live source in a capture thread; when the consumer falls behind the oldest
    queued frame is dropped (and counted), so the newest is always processed. Frames are
    restamped from host monotonic ns to session time."""

    def __init__(self, source: FrameSource, offset_ns: int, depth: int = 4):
        self.source, self.offset_ns = source, offset_ns
        self.name, self.fps, self.frame_count = source.name, source.fps, source.frame_count
        self.dropped = 0
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._capture, name="capture", daemon=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _capture(self) -> None:
        try:
            for f in self.source.frames():
                if self._stop.is_set():
                    return
                f = Frame(f.index, f.t_ns + self.offset_ns, f.image, f.jpeg)
                while True:
                    try:
                        self._queue.put_nowait(f)
                        break
                    except queue.Full:
                        try:
                            self._queue.get_nowait()
                            self.dropped += 1
                        except queue.Empty:
                            pass
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self._error = exc
        finally:
            self._queue.put(None)

    def frames(self) -> Iterator[Frame]:
        if not self._thread.is_alive():
            self._thread.start()
        while True:
            f = self._queue.get()
            if f is None:
                if self._error is not None:
                    raise SourceError(f"{self.name}: camera lost: {self._error}")
                return
            yield f

    def close(self) -> None:
        self._stop.set()
        self.source.close()
