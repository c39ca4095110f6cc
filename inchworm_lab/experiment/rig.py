"""Rigs: a board and a camera on one clock. The experiment runs the same loop on either.

* `SimulatedRig` (the default of `run`): the simulated board (`sim://?clock=virtual`, with
  its thermal SMA coils, board/coils.py) and a simulated camera (`scene://`) that renders the
  robot as the board's coils shape it, with its markers glued a little off their nominal
  places, and as a twin physics (the dynamic model, hidden contact and friction drifting
  along the track: experiment/twin.py) moves it. The clock is virtual: each frame advances
  the board to the frame's time, so a run goes faster than real time and is reproducible.
  docs/twin.md states the twin whole. With `scene://?physics=rod` the body filmed is a
  Cosserat rod instead (PyElastica, experiment/rod.py, docs/rod.md), slower than real time
  on the same virtual clock.
* `RealRig`: a serial port (or any pyserial URL) and a camera (device index or path, stream
  URL, or a video file played at its own frame rate), on the host's clock, the camera read by
  a capture thread whose queue drops the oldest frame (counted) when processing falls behind.

Session time is integer ns since the Unix epoch (host time), so recordings carry dates;
board times stay in board µs beside it.
"""

from __future__ import annotations

import json
import time
import urllib.parse
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from .. import events as ev
from ..board.coils import CoilOptionError, CoilSpec
from ..board.driver import Board
from ..board.interface import BoardDevice
from ..camera.calibration import CameraCalibration
from ..camera.scene import SceneCamera, SceneStyle, body_curve, body_region, render
from ..camera.sources import FrameSource, RenderedSource, ThreadedSource, open_source
from ..errors import UsageError
from ..jsonable import jsonable
from ..model.params import FRICTION_LAWS, RobotParams
from ..model.shape_fit import ShapeFitter
from ..progress import SILENT, Progress
from ..store import load_surrogate, note_if_compiling
from .rod import Rod, RodParams
from .twin import DEFAULT_HIDDEN, MOTIONS, FrictionDrift, Twin, hidden_params


class Rig(Protocol):
    """A board and a camera on one clock, and what the rig knows that the camera does not
    (a simulated rig's twin; nothing on a real one). The experiment sees only this."""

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

    def metadata(self) -> dict[str, str]:
        """What the session file records about the rig (its kind, a simulated rig's scene
        and hidden twin)."""

    def truth_events(self) -> list[ev.Event]:
        """The rig's own events for the frame just delivered: the twin's state on a
        simulated rig, none on a real one."""

    def twin_displacement_mm(self, start_us: int, end_us: int) -> float:
        """The twin's foot displacement between two board times (NaN without a twin)."""

    def twin_description(self) -> dict | None:
        """A simulated rig's hidden parameters (None on a real rig)."""

    def close(self) -> None: ...


def open_rig(robot: RobotParams, port: str | None = None, camera: str | None = None,
             calibration: CameraCalibration | str | Path | None = None, leds_px: tuple = (),
             grey: bool = True, progress: Progress = SILENT) -> Rig:
    """The simulated rig when the camera is the simulated one (`scene://...`, the default),
    else a real rig: the board at `port` (default sim://) and the camera `camera`, mapped to
    the locomotion plane by `calibration` (or the calibration file it names)."""
    camera = camera or "scene://"
    if camera.startswith("scene://"):
        if calibration is not None or leds_px:
            raise UsageError("the simulated camera brings its own calibration and LED "
                             "positions: --camera-calibration and --leds are for a real camera")
        if port is not None and not port.startswith("sim://"):
            raise UsageError("the simulated camera films the simulated board only: give "
                             "--camera for a real board")
        return SimulatedRig(robot, SceneOptions.parse(camera), port or "sim://", progress)
    if calibration is None:
        raise UsageError("a real camera needs --camera-calibration (calibrate-camera "
                         "with --plane-view writes one)")
    if not isinstance(calibration, CameraCalibration):
        calibration = CameraCalibration.from_toml(calibration)
    return RealRig(port or "sim://", camera, calibration, grey=grey, leds_px=leds_px)


@dataclass(frozen=True)
class SceneOptions:
    """The simulated camera and the hidden twin, from a `scene://?key=value&...` URL.

    The twin (docs/twin.md): contact and friction (f_gnd_mm, c_min_mm, mu_low_scale,
    mu_high_scale, friction = viscous | coulomb), its motion (motion = dynamic |
    quasi-static, mass_scale times the calibration's mass), friction drift along the track
    (drift: the relative amplitude), the markers' placement error (marker_sigma_mm: each
    marker glued at a fixed, seeded offset from its nominal place, tangential and normal, of
    this standard deviation; the camera's fit assumes the nominal places), and the coils
    (coil = thermal | lag and their parameters, board/coils.py; passed on to the simulated
    board, where they may be given on the sim:// URL instead).

    physics = rod films a Cosserat rod instead of the twin (experiment/rod.py, docs/rod.md;
    rod_elements, rod_dt_us its discretisation); the twin's motion and friction options are
    then refused, the camera's, the coils' and the markers' apply alike.

    Faults of the rig itself, for `doctor` and the tests: lose_at_s (the camera stops), leds
    = dark | lit (the sync LEDs never or always lit), x_start_mm (a robot placed out of
    view)."""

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
    #: the sync LEDs as the camera sees them: normal (lit with their coils), dark (never lit:
    #: unplugged, or a dead LED) or lit (always: wired to the supply)
    leds: str = "normal"
    friction: str = "viscous"
    motion: str = "dynamic"
    mass_scale: float = 1.0
    drift: float = 0.05
    marker_sigma_mm: float = 0.2
    #: what moves the filmed body: "twin" (the shape model's body, moved by twin.Twin) or
    #: "rod" (a Cosserat rod in PyElastica, experiment/rod.py, docs/rod.md: the `rod` extra)
    physics: str = "twin"
    rod_elements: int = RodParams.elements
    rod_dt_us: float = RodParams.dt_us
    #: the simulated board's coils (their URL options are this record's fields)
    coils: CoilSpec = field(default_factory=CoilSpec)

    @classmethod
    def parse(cls, url: str) -> SceneOptions:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "scene":
            raise UsageError(f"{url!r}: a simulated camera URL starts with scene://")
        known = {f.name: f.type for f in fields(cls) if f.name != "coils"}
        coil_keys = CoilSpec.keys()
        kw: dict = {}
        coil: dict[str, str] = {}
        given: set[str] = set()
        for key, values in urllib.parse.parse_qs(parts.query).items():
            v = values[-1]
            if key in coil_keys:
                coil[key] = v
                continue
            if key not in known:
                raise UsageError(f"{url}: unknown option {key!r}; known: "
                                 f"{sorted([*known, *coil_keys])}")
            given.add(key)
            try:
                kw[key] = v if known[key] in ("str", str) else int(v) \
                    if known[key] in ("int", int) else float(v)
            except ValueError:
                raise UsageError(f"{url}: {key}={v!r} is not a number") from None
        try:
            kw["coils"] = CoilSpec.from_options(coil, f"{url}: ")
        except CoilOptionError as exc:
            raise UsageError(str(exc)) from None
        opts = cls(**kw)
        opts.dimensions()  # validate
        if not (1 <= opts.fps <= 240 and 0 <= opts.noise <= 50 and 1 <= opts.quality <= 100
                and 1 <= opts.ss <= 8 and opts.seed >= 0 and opts.lose_at_s >= 0
                and opts.c_min_mm >= 0 and opts.f_gnd_mm >= 0 and opts.mu_low_scale > 0
                and opts.mu_high_scale > 0):
            raise UsageError(f"{url}: fps in [1, 240], noise in [0, 50], quality 1..100, "
                             "ss 1..8, seed >= 0, lose_at_s >= 0, f_gnd_mm and c_min_mm >= 0, "
                             "mu_low_scale and mu_high_scale > 0")
        if opts.friction not in FRICTION_LAWS:
            raise UsageError(f"{url}: friction must be one of {FRICTION_LAWS}, got "
                             f"{opts.friction!r}")
        if opts.leds not in LED_STATES:
            raise UsageError(f"{url}: leds must be one of {LED_STATES}, got {opts.leds!r}")
        if opts.motion not in MOTIONS:
            raise UsageError(f"{url}: motion must be one of {MOTIONS}, got {opts.motion!r}")
        if opts.physics not in PHYSICS:
            raise UsageError(f"{url}: physics must be one of {PHYSICS}, got {opts.physics!r}")
        if opts.physics == "rod":
            moot = sorted(given & set(TWIN_ONLY))
            if moot:
                raise UsageError(f"{url}: {', '.join(moot)} describe the twin's motion and "
                                 "friction; the rod has its own (docs/rod.md)")
            if not (6 <= opts.rod_elements <= 400 and 10 <= opts.rod_dt_us <= 2000):
                raise UsageError(f"{url}: rod_elements in [6, 400], rod_dt_us in [10, 2000]")
        elif given & {"rod_elements", "rod_dt_us"}:
            raise UsageError(f"{url}: rod_elements and rod_dt_us need physics=rod")
        if not (1e-6 <= opts.mass_scale <= 100 and 0 <= opts.drift <= 0.5
                and 0 <= opts.marker_sigma_mm <= 2):
            raise UsageError(f"{url}: mass_scale in [1e-6, 100], drift in [0, 0.5] (a "
                             "relative amplitude), marker_sigma_mm in [0, 2]")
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


#: how the simulated camera's sync LEDs behave (SceneOptions.leds)
LED_STATES = ("normal", "dark", "lit")
#: what moves the simulated camera's body (SceneOptions.physics)
PHYSICS = ("twin", "rod")
#: the scene options that describe the twin's motion and friction (not the rod's)
TWIN_ONLY = ("f_gnd_mm", "c_min_mm", "mu_low_scale", "mu_high_scale", "friction", "motion",
             "mass_scale", "drift")

#: the simulated host's heartbeat period, board µs (the board times out after 200 ms)
HEARTBEAT_US = 50_000


class SimulatedRig:
    """The simulated board and camera on a virtual clock (see the module docstring)."""

    simulated = True

    def __init__(self, robot: RobotParams, scene: SceneOptions | None = None,
                 board_url: str = "sim://?clock=virtual", progress: Progress = SILENT):
        self.robot, self.scene = robot, scene or SceneOptions()
        board_url = _board_url(board_url, self.scene.coils)
        gains = self.scene.coils.gains(robot)
        if max(gains) > robot.a_max_cm:
            raise UsageError(f"coil gains {gains} exceed the robot's a_max_cm "
                             f"({robot.a_max_cm}): the shape is infeasible beyond it")
        self.epoch_ns = time.time_ns()
        self._now_us = 0
        self.board = Board.open(board_url, heartbeat_s=None, clock_ns=self.now_ns)
        self.port = self.board.port        # the sim:// serial: its clock and coils
        # what the board sends is stamped with the virtual time it was made at, not with
        # when the driver's reader thread read it: the clock map, and so every cycle's
        # bounds, are then the same whatever else loads the host
        self.board.port_clock_ns = lambda us: self.epoch_ns + us * 1000
        #: the coils the board runs (a lag's unset values are this robot's calibration)
        self.coil_spec: CoilSpec = self.port.coil_spec
        self.port.set_coils(self.coil_spec.coils(robot))
        note_if_compiling(progress)
        sur = load_surrogate(robot, progress=progress)
        sc = self.scene
        self.hidden = hidden_params(robot, sc.f_gnd_mm, sc.c_min_mm, sc.mu_low_scale,
                                    sc.mu_high_scale, sc.friction)
        self.cam = self.scene.camera()
        self.style = SceneStyle(noise=self.scene.noise, ss=self.scene.ss)
        self.calibration = self.cam.calibration()
        self.fitter = ShapeFitter(sur)
        self.fitter.prepare(progress)  # the scene renders its markers from their surrogate
        self.twin: Twin | Rod
        if sc.physics == "rod":  # the rod hides no calibration values: it is its own body
            self.hidden = robot
            progress.note("building the rod (PyElastica; its kernels compile on first use)")
            # the rod is one fixed body, the paper robot's (calibration/paper-robot.toml): L
            # and rho0 do not change with the calibration the camera's model is given
            self.twin = Rod(RodParams.of(RobotParams(), elements=sc.rod_elements,
                                         dt_us=sc.rod_dt_us),
                            gains, self.fitter.fractions, sc.x_start_mm)
        else:
            self.twin = Twin(self.hidden, sc.x_start_mm, sur, motion=sc.motion,
                             mass_scale=sc.mass_scale,
                             drift=FrictionDrift.seeded(sc.drift, sc.seed))
        scale = self.cam.focal_px / self.cam.distance_mm
        self.leds_px = tuple((*self.cam.project(np.array([xz]))[0].tolist(),
                              self.style.led_radius_mm * scale + 1.0)
                             for xz in self.style.led_xz_mm)
        #: each marker's fixed offset from its nominal place (mm; along the body's tangent
        #: and its normal there), drawn once from the scene's seed
        self.marker_offsets_mm = marker_offsets(len(self.fitter.fractions), sc.marker_sigma_mm,
                                                sc.seed)
        self._rng = np.random.default_rng(self.scene.seed)
        self.camera = RenderedSource("scene://", self.scene.fps, self._frame_at,
                                     self.scene.quality, self.scene.lose_at_s)
        self._truth: tuple[int, float, float, float] | None = None  # (t_ns, A_L, A_R, foot)
        self._empty: np.ndarray | None = None   # the scene without the body, noisy, uint8
        self._leds_shown = True
        #: seconds spent moving the board and the twin and drawing the frames, over the run
        self.stage_s = {"board": 0.0, "twin": 0.0, "render": 0.0}

    def frame_at(self, t_us: int, leds: bool = True) -> tuple[np.ndarray, int]:
        """The simulated camera's frame at board time t_us (the board and the body advanced
        to it), and its session time (ns): what the camera delivers then; without `leds`,
        the sync LEDs dark (a still for `calibrate`, which has no LEDs to mask)."""
        self._leds_shown = leds
        try:
            return self._frame_at(t_us)
        finally:
            self._leds_shown = True

    def _frame_at(self, t_us: int) -> tuple[np.ndarray, int]:
        a_l, a_r, foot = self.step_to(t_us)
        t0 = time.perf_counter()
        img = self.render(a_l, a_r, foot, t_us / 1e6, self._rng)
        self.stage_s["render"] += time.perf_counter() - t0
        return img, self.now_ns()

    def metadata(self) -> dict[str, str]:
        return {"rig": "simulated", "scene_json": json.dumps(asdict(self.scene)),
                "twin_calibration_toml": self.hidden.to_toml_text(),
                "twin_json": json.dumps(jsonable(self.twin_description()))}

    def truth_events(self) -> list[ev.Event]:
        return [] if self._truth is None else [ev.TwinState(*self._truth)]

    def twin_displacement_mm(self, start_us: int, end_us: int) -> float:
        return self.twin.delta(start_us, end_us)

    def twin_description(self) -> dict | None:
        """Everything the twin hides (docs/twin.md), to score an identification against."""
        return {"hidden_calibration": self.hidden.as_dict(), "scene": asdict(self.scene),
                "coils": self.coil_spec.describe(self.robot), "motion": self.twin.describe(),
                "markers": {"fractions": np.asarray(self.fitter.fractions).tolist(),
                            "sigma_mm": self.scene.marker_sigma_mm,
                            "offsets_mm": self.marker_offsets_mm.tolist(),
                            "offsets_frame": "(along the body's tangent, along its normal "
                                             "pointing up), at the nominal place"}}

    def now_ns(self) -> int:
        return self.epoch_ns + self._now_us * 1000

    def step_to(self, t_us: int) -> tuple[float, float, float]:
        """Advance the board to `t_us`, feeding its watchdog at least every HEARTBEAT_US of
        board time as a host's heartbeat thread does (a slow camera's frames are further
        apart than the board's 200 ms timeout), and move the twin; (A_L, A_R, foot)."""
        t0 = time.perf_counter()
        step = max(self._now_us, 0)
        while True:
            step = min(step + HEARTBEAT_US, t_us)
            self.board.heartbeat()
            self.port.advance_to_us(step)
            if step >= t_us:
                break
        self._now_us = t_us
        new = self.port.actuation_since(self.twin.t_us)
        t1 = time.perf_counter()
        foot = self.twin.advance(new)
        self.stage_s["board"] += t1 - t0
        self.stage_s["twin"] += time.perf_counter() - t1
        a_l, a_r = self.twin.a
        self._truth = (self.now_ns(), a_l, a_r, foot)
        return a_l, a_r, foot

    def render(self, a_l: float, a_r: float, foot_mm: float, t_s: float,
               rng: np.random.Generator) -> np.ndarray:
        """The frame: the region that holds the body, its markers and the LEDs drawn anew
        with fresh sensor noise, over the empty scene drawn once (its noise frozen: nothing
        is measured there; the scene's style has no exposure drift)."""
        leds = tuple(bool(v) and self._leds_shown if self.scene.leds == "normal"
                     else self.scene.leds == "lit" for v in self.port.board.led)
        # the markers from their certified surrogate (within 2e-4 mm of the reference
        # positions, 1000x below the pixel), the reference's quadrature costing 3 ms a frame
        if isinstance(self.twin, Rod):  # the rod's own centre line and material points
            curve = self.twin.curve_mm()
            pts = self.twin.markers_mm() - [foot_mm, 0.0]
        else:
            v = self.fitter.markers.evaluate(a_l, a_r) * 10.0
            k = v.size // 2
            pts = np.column_stack([v[:k], v[k:]])
            curve = body_curve(self.fitter, a_l, a_r, foot_mm)  # for the region and drawing
        if self._empty is None:
            empty, _ = render(self.fitter, self.cam, self.style, 0.0, 0.0, foot_mm,
                              as_float=True, body=False)
            self._empty = _quantise(_noisy(empty, self.style.noise, rng))
        pts = displaced_markers(pts, curve - [foot_mm, 0.0], self.marker_offsets_mm)
        x0, y0, x1, y1 = body_region(self.fitter, self.cam, self.style, a_l, a_r, foot_mm,
                                     curve_mm=np.vstack([curve, pts + [foot_mm, 0.0]]))
        part, _ = render(self.fitter, self.cam, self.style, a_l, a_r, foot_mm, leds, t_s,
                         as_float=True, body_points_mm=pts, region=(x0, y0, x1, y1),
                         curve_mm=curve)
        img = self._empty.copy()
        img[y0:y1, x0:x1] = _quantise(_noisy(part, self.style.noise, rng))
        return img

    def close(self) -> None:
        self.board.close()


def _board_url(url: str, coils: CoilSpec) -> str:
    """The simulated board's URL on the virtual clock, with the scene's coil options (the
    coils are set on one of the two URLs, not both)."""
    if "clock=virtual" not in url:
        url += ("&" if "?" in url else "?") + "clock=virtual"
    given = coils.options()
    if given:
        on_board = set(urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)) & set(
            CoilSpec.keys())
        if on_board:
            raise UsageError(f"the coils are set on both URLs (scene: {sorted(given)}, "
                             f"board: {sorted(on_board)}): give them on one")
        url += "&" + urllib.parse.urlencode(given)
    return url


def marker_offsets(n: int, sigma_mm: float, seed: int) -> np.ndarray:
    """n fixed marker placement errors (n, 2) mm, (tangential, normal), Gaussian of sigma_mm
    clipped at 3 sigma, from the seed's own stream (the image noise's is apart)."""
    rng = np.random.default_rng([seed, 0x6D61726B])  # "mark"
    return np.clip(rng.standard_normal((n, 2)) * sigma_mm, -3 * sigma_mm, 3 * sigma_mm)


def displaced_markers(pts_mm: np.ndarray, curve_mm: np.ndarray, offsets_mm: np.ndarray
                      ) -> np.ndarray:
    """Marker positions (n, 2) moved by their offsets (tangential, normal) in the frame of
    the body's centre line (curve_mm, (m, 2), in the markers' frame) at the curve point
    nearest each."""
    if not np.any(offsets_mm):
        return pts_mm
    d2 = ((pts_mm[:, None, :] - curve_mm[None, :, :]) ** 2).sum(axis=2)
    j = np.clip(np.argmin(d2, axis=1), 1, curve_mm.shape[0] - 2)
    tan = curve_mm[j + 1] - curve_mm[j - 1]
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    nrm = np.column_stack([-tan[:, 1], tan[:, 0]])
    return pts_mm + offsets_mm[:, :1] * tan + offsets_mm[:, 1:] * nrm


def _noisy(img: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian sensor noise of `sigma` grey levels added to a float32 image in place."""
    if sigma > 0:
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        noise *= np.float32(sigma)
        img += noise
    return img


def _quantise(img: np.ndarray) -> np.ndarray:
    np.clip(img, 0, 255, out=img)
    np.rint(img, out=img)
    return img.astype(np.uint8)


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

    def metadata(self) -> dict[str, str]:
        return {"rig": "real"}

    def truth_events(self) -> list[ev.Event]:
        return []

    def twin_displacement_mm(self, start_us: int, end_us: int) -> float:
        return float("nan")

    def twin_description(self) -> dict | None:
        return None

    def close(self) -> None:
        try:
            self.camera.close()
        finally:
            self.board.close()
