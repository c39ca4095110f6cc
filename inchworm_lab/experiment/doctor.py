"""`doctor`: the first thing a lab runs. Every part of the rig checked once, each check one
line, ok / warn / fail, with what was found and, where it is not ok, the fix in one line.

    report = doctor(robot, port="/dev/ttyACM0", camera="0", calibration="camera.toml")
    for c in report.checks: print(c.status, c.name, c.summary, c.fix)
    report.ok                      # no check failed

The checks, in order (a check that needs a part that failed is "skip", and says which):

* board: found on the port (HELLO answered); firmware: protocol, capabilities and the build
  against this checkout's; limits: in force, and whether hotter ones were ever accepted;
  faults: latched from before; heartbeat: the round trip of HEARTBEAT against the board's
  heartbeat timeout.
* camera: opens and delivers frames at its stated rate and size; exposure: the frames'
  levels; camera calibration: present, of the frames' size, with a plane mapping, its fit
  and age; robot calibration: which, its age, and the body's length in pixels.
* markers: how many the marker settings find on a captured frame (and the colour
  `markers --learn` proposes for a colour camera).
* sync LEDs: their discs in the frame, and each lit in the image while the board drives it
  and dark otherwise: the board runs one short blink at 1 % duty (each coil 0.3 s at 10
  permille: a hundredth of the heat of a gait), unless `blink=False`.

On the simulated rig (scene://) the same checks run on the simulated board and camera; their
URL options inject the faults a lab meets (docs/experiments.md, "doctor").
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..board.driver import Board, BoardError, IncompatibleBoardError
from ..board.protocol import DEFAULT_LIMITS
from ..camera.calibration import CameraCalibration
from ..camera.markers import MarkerSpec, MarkerSpecError, detect, propose_colour
from ..camera.sources import Frame, FrameSource, SourceError, ThreadedSource, open_source
from ..camera.sync import LED_MIN_CONTRAST
from ..errors import InchwormError, UsageError
from ..model.command import GaitCommand, SideGait
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from .rig import SceneOptions, SimulatedRig

OK, WARN, FAIL, SKIP = "ok", "warn", "fail", "skip"

#: round trips of HEARTBEAT measured
PINGS = 20
#: a heartbeat round trip above this share of the board's heartbeat timeout is a warning
#: (the host's heartbeats then come close to the timeout), above the timeout a failure
PING_WARN_SHARE = 0.25
#: the measured frame rate within this share of the stated one
FPS_TOLERANCE = 0.1
#: exposure: more than this share of the frame saturated (>= 250) or black (<= 5) is a warning
CLIPPED_SHARE = 0.02
#: a calibration older than this is a warning (a camera knocked, a lens refocused)
CALIBRATION_OLD_DAYS = 90
#: the body spanning fewer pixels than this is measured poorly
MIN_BODY_PX = 100
#: the blink: each side on for BLINK_ON_MS at BLINK_DUTY permille, the right after the left
BLINK_DUTY = 10
BLINK_ON_MS = 300
BLINK = GaitCommand(1200, SideGait(100, 1, BLINK_ON_MS, 0, BLINK_DUTY),
                    SideGait(600, 1, BLINK_ON_MS, 0, BLINK_DUTY))
#: after an LED goes dark the camera may still show it lit this long (its latency)
LED_LATENCY_S = 0.25


@dataclass(frozen=True)
class Check:
    name: str
    status: str                    # ok, warn, fail or skip
    summary: str                   # what was found, one line
    fix: str = ""                  # what to do about it, one line ("" when ok)
    data: dict = field(default_factory=dict)


@dataclass(frozen=True)
class DoctorReport:
    port: str
    camera: str
    simulated: bool
    checks: list[Check]

    @property
    def ok(self) -> bool:
        """No check failed (warnings allowed; a check is skipped only after a failure)."""
        return all(c.status in (OK, WARN) for c in self.checks)

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1

    def by_name(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)

    def as_dict(self) -> dict:
        """For --json: the verdict beside every check."""
        return {"ok": self.ok, "exit_code": self.exit_code, "port": self.port,
                "camera": self.camera, "simulated": self.simulated,
                "checks": [asdict(c) for c in self.checks]}


class _Checks:
    def __init__(self) -> None:
        self.items: list[Check] = []

    def add(self, name: str, status: str, summary: str, fix: str = "", /,
            **data: Any) -> Check:
        c = Check(name, status, " ".join(summary.split()), " ".join(fix.split()), data)
        self.items.append(c)
        return c

    def skip(self, names: tuple[str, ...], why: str) -> None:
        for n in names:
            self.add(n, SKIP, f"not checked: {why}")


BOARD_CHECKS = ("board", "firmware", "limits", "faults", "heartbeat")
CAMERA_CHECKS = ("camera", "exposure", "camera calibration")
LATER_CHECKS = ("markers", "sync LEDs")


def doctor(robot: RobotParams, port: str | None = None, camera: str | None = None,
           calibration: str | Path | None = None, leds_px: tuple = (), n_markers: int = 7,
           spec: MarkerSpec | None = None, robot_calibration: str | Path | None = None,
           seconds: float = 2.0, blink: bool = True, progress: Progress = SILENT
           ) -> DoctorReport:
    """Check the rig: the board at `port` (default sim://), the camera `camera` (default the
    simulated one, scene://) with `calibration` (a real camera's; the simulated camera brings
    its own, and a file given beside it is checked against its frames), the LED discs
    `leds_px` (the simulated rig knows its own), `n_markers` markers as `spec` finds them.
    Frames are captured for `seconds`. Bad options raise UsageError; everything the rig
    does wrong is a check in the report."""
    if not 0.2 <= seconds <= 60:
        raise UsageError(f"the capture must be 0.2-60 s, got {seconds:g}")
    spec = spec or MarkerSpec(brightness=160, max_area_px=4000)
    port = port or "sim://"
    no_camera = camera is None and not port.startswith("sim://")
    camera = camera or ("scene://" if port.startswith("sim://") else "")
    simulated = camera.startswith("scene://")
    if simulated and not port.startswith("sim://"):
        raise UsageError("the simulated camera films the simulated board only: give --camera "
                         "for a real board")
    if len(leds_px) not in (0, 2):
        raise UsageError(f"the sync LEDs are two discs, left then right; got {len(leds_px)}")
    if simulated and leds_px:
        raise UsageError("the simulated camera knows where its LEDs are: --leds is for a real "
                         "camera")
    out = _Checks()
    given_cal = None
    if calibration is not None:
        try:
            given_cal = CameraCalibration.from_toml(calibration)
        except InchwormError as exc:
            out.add("camera calibration", FAIL, str(exc),
                    "give the file `calibrate-camera --plane-view` wrote")
    rig = None
    board: Board | None = None
    source: FrameSource | None = None
    cal: CameraCalibration | None = given_cal
    offset_ns = time.time_ns() - time.monotonic_ns()  # the host's session clock

    def now_ns() -> int:
        return time.monotonic_ns() + offset_ns
    try:
        task = progress.task("doctor: board", None, "")
        if simulated:
            opts = SceneOptions.parse(camera)
            try:
                rig = SimulatedRig(robot, opts, port, progress)
            except BoardError as exc:
                _board_failed(out, port, exc)
            else:
                board, source, now_ns = rig.board, rig.camera, rig.now_ns
                leds_px = rig.leds_px
                cal = given_cal or rig.calibration
        else:
            try:
                board = Board.open(port, clock_ns=now_ns)
            except BoardError as exc:
                _board_failed(out, port, exc)
            try:
                if no_camera:
                    raise SourceError("no camera given (the simulated camera films the "
                                      "simulated board only)")
                source = ThreadedSource(open_source(camera, grey=False, realtime=True),
                                        offset_ns)
            except SourceError as exc:
                out.add("camera", FAIL, str(exc), "check --camera (a device index, path, "
                        "stream URL or video file), the cable, and that no other program "
                        "holds the camera")
        task.close()
        if board is not None:
            _board_checks(out, board, port)
        if source is None:
            why = ("the camera did not open" if not simulated else
                   "the simulated camera films the simulated board, which did not open")
            out.skip(tuple(n for n in (*CAMERA_CHECKS, *LATER_CHECKS)
                           if n not in {c.name for c in out.items}), why)
            _robot_check(out, robot, robot_calibration, None, None)
            return DoctorReport(port, camera, simulated, out.items)
        frames = iter(source.frames())
        task = progress.task("doctor: camera", None, "frames")
        shot = _capture(frames, seconds, now_ns, task)
        task.close()
        last = _camera_checks(out, source, shot, cal, calibration, simulated)
        _robot_check(out, robot, robot_calibration, cal, last)
        if last is None:
            out.skip(LATER_CHECKS, "no frame from the camera")
            return DoctorReport(port, camera, simulated, out.items)
        _marker_check(out, last, spec, n_markers, leds_px)
        _led_check(out, board, frames, shot, leds_px, now_ns, blink, progress)
    finally:
        if rig is not None:
            rig.close()
        else:
            if source is not None:
                source.close()
            if board is not None:
                board.close()
    return DoctorReport(port, camera, simulated, out.items)


# -- the board --------------------------------------------------------------------------------
def _board_failed(out: _Checks, port: str, exc: BoardError) -> None:
    why = " ".join(str(exc).split())
    if isinstance(exc, IncompatibleBoardError):
        out.add("board", OK, f"{port}: a board answered")
        out.add("firmware", FAIL, why, "flash this version's firmware: make -C firmware uf2 "
                "&& inchworm-lab board flash --port auto (firmware/README.md)")
        out.skip(BOARD_CHECKS[2:], "the firmware is not this version's")
        return
    out.add("board", FAIL, why, "plug the XIAO in and give its port (inchworm-lab board "
            "flash --port auto finds it by USB id; on Linux the user needs the dialout group)")
    out.skip(BOARD_CHECKS[1:], "no board")


def _board_checks(out: _Checks, board: Board, port: str) -> None:
    info = board.info
    out.add("board", OK, f"{port}: board {info['board_id']} answered", port=port,
            board_id=info["board_id"])
    fw = f"protocol {info['protocol']}, firmware {info['firmware']}, build {info['build']}"
    if info.get("build_matches_host") is False:
        out.add("firmware", WARN, f"{fw}: not this checkout's build",
                "flash this checkout's firmware (make -C firmware uf2 && inchworm-lab board "
                "flash) or run the checkout it came from", **info)
    else:
        out.add("firmware", OK, fw, **info)
    st = board.status()
    lim, ceil = board.limits, info["ceilings"]
    text = (f"duty cap {lim['duty_cap_permille']}‰ (ceiling {ceil['duty_permille']}), on-time "
            f"{lim['max_on_ms']} ms ({ceil['on_ms']}), cool-down {lim['min_cool_ms']} ms "
            f"(floor {ceil['cool_ms']}), heartbeat {lim['heartbeat_ms']} ms, heat "
            f"{lim['heat_permille']}‰ ({ceil['heat_permille']})")
    if st["limits_hotter"] or st["hotter_limits_accepted"]:
        out.add("limits", WARN, f"{text}; limits hotter than the defaults accepted "
                f"{st['hotter_limits_accepted']} times since the board's last reset",
                "check who loosened them (the sessions' board_limits_json); a reset restores "
                "the defaults", limits=lim, ceilings=ceil)
    else:
        out.add("limits", OK, text, limits=lim, ceilings=ceil)
    latched = st["faults"]  # what is latched now (open clears a bare power-up flag alone)
    if latched:
        reset = "--acknowledge-reset " if "reset_in_run" in latched else ""
        out.add("faults", FAIL, f"latched: {', '.join(latched)} (last reset: "
                f"{st['reset_cause']}); the board refuses to start a gait",
                f"find out why, then inchworm-lab board clear-faults {reset}--port {port}",
                faults=latched, at_open=board.faults_at_open)
    else:
        cleared = " (a power-up reset flag, cleared at open)" if board.faults_at_open else ""
        out.add("faults", OK, f"none latched{cleared}; last reset: {st['reset_cause']}",
                faults=[], at_open=board.faults_at_open)
    try:
        rtt = [board.ping() * 1e3 for _ in range(PINGS)]
    except BoardError as exc:
        out.add("heartbeat", FAIL, str(exc), "check the cable and the port")
        return
    limit_ms = float(lim.get("heartbeat_ms", DEFAULT_LIMITS["heartbeat_ms"]))
    text = (f"round trip median {statistics.median(rtt):.2f} ms, max {max(rtt):.2f} ms over "
            f"{PINGS} (the board's heartbeat timeout is {limit_ms:g} ms)")
    status, fix = OK, ""
    if max(rtt) > limit_ms:
        status, fix = FAIL, ("the link is slower than the heartbeat timeout: a run would "
                             "fault; use a direct USB port (no hub) and free the host's CPU")
    elif max(rtt) > PING_WARN_SHARE * limit_ms:
        status, fix = WARN, ("the link is slow: use a direct USB port (no hub) and free the "
                             "host's CPU")
    out.add("heartbeat", status, text, fix, rtt_ms=rtt)


# -- the camera -------------------------------------------------------------------------------
@dataclass
class _Shot:
    frames: list[Frame]            # the captured frames
    wall_s: float = 0.0
    error: SourceError | None = None   # the camera stopped during the capture


def _capture(frames: Iterator[Frame], seconds: float, now_ns, task) -> _Shot:
    """Frames for `seconds` of the camera's own time (a simulated camera's is virtual), at
    most 3x that of the host's (a camera that delivers nothing ends the capture)."""
    shot = _Shot([])
    t0 = time.monotonic()
    try:
        for f in frames:
            shot.frames.append(f)
            task.advance(1)
            if f.t_ns - shot.frames[0].t_ns >= seconds * 1e9 or \
                    time.monotonic() - t0 > 3 * seconds:
                break
    except SourceError as exc:
        shot.error = exc
    shot.wall_s = time.monotonic() - t0
    return shot


def _camera_checks(out: _Checks, source: FrameSource, shot: _Shot,
                   cal: CameraCalibration | None, cal_path, simulated: bool) -> np.ndarray | None:
    """camera, exposure, camera calibration; returns the last frame's image."""
    error, frames = shot.error, shot.frames
    if len(frames) < 3:
        why = f"{source.name}: {len(frames)} frames in {shot.wall_s:.1f} s" + (
            f" ({error})" if error else "")
        out.add("camera", FAIL, why, "check the camera's cable and mode, and that no other "
                "program holds it")
        out.skip(CAMERA_CHECKS[1:], "no frames")
        return None if not frames else frames[-1].image
    img = frames[-1].image
    h, w = img.shape[:2]
    t = np.array([f.t_ns for f in frames], dtype=np.int64)
    measured = (len(t) - 1) / ((t[-1] - t[0]) / 1e9) if t[-1] > t[0] else math.inf
    stated = source.fps
    dropped = getattr(source, "dropped", 0)
    text = (f"{source.name}: {len(frames)} frames of {w}x{h}, {measured:.1f} fps measured"
            + (f" (stated {stated:g})" if stated else " (no stated rate)")
            + (f", {dropped} dropped while read" if dropped else ""))
    data = {"frames": len(frames), "size": [w, h], "fps_measured": measured,
            "fps_stated": stated, "dropped": dropped}
    if error is not None:
        out.add("camera", FAIL, f"{text}; then {error}", "check the camera's cable", **data)
    elif stated and abs(measured - stated) > FPS_TOLERANCE * stated:
        out.add("camera", WARN if measured > 0.5 * stated else FAIL, text,
                f"the camera does not deliver its stated {stated:g} fps: set a mode it can "
                "keep (v4l2-ctl --list-formats-ext), more light (a long exposure lowers the "
                "rate), or a USB port of its own", **data)
    else:
        out.add("camera", OK, text, **data)
    grey = img if img.ndim == 2 else img.mean(axis=2)
    sat, black = float(np.mean(grey >= 250)), float(np.mean(grey <= 5))
    text = (f"mean level {grey.mean():.0f} of 255, {100 * sat:.1f}% saturated, "
            f"{100 * black:.1f}% black")
    if sat > CLIPPED_SHARE:
        out.add("exposure", WARN, text, "shorten the exposure or dim the light: saturated "
                "markers lose their centres", saturated=sat, black=black)
    elif black > CLIPPED_SHARE:
        out.add("exposure", WARN, text, "lengthen the exposure or add light",
                saturated=sat, black=black)
    else:
        out.add("exposure", OK, text, saturated=sat, black=black)
    if cal is None:
        out.add("camera calibration", FAIL, "none given: a real camera needs one to measure "
                "in mm", "calibrate-camera IMAGES --square-mm S --plane-view VIEW --out "
                "camera.toml, then --camera-calibration camera.toml")
        return img
    if any(c.name == "camera calibration" for c in out.items):
        return img  # the file could not be read (said)
    where = "the simulated camera's own" if cal_path is None and simulated else str(cal_path)
    cw, ch = cal.image_size
    age = _age_days(cal_path)
    old = f", {age:.0f} days old" if age is not None else ""
    data = {"file": None if cal_path is None else str(cal_path), "image_size": [cw, ch],
            "rms_px": cal.rms_px, "age_days": age, "plane_mapping": cal.plane_homography
            is not None}
    if (cw, ch) != (w, h):
        out.add("camera calibration", FAIL, f"{where} is for {cw}x{ch}, the camera delivers "
                f"{w}x{h}", f"set the camera to {cw}x{ch}, or calibrate it at {w}x{h} "
                "(calibrate-camera ... --plane-view)", **data)
    elif cal.plane_homography is None:
        out.add("camera calibration", FAIL, f"{where} has no locomotion-plane mapping",
                "calibrate again with --plane-view (a checkerboard lying on the track)", **data)
    elif cal.plane_view == "synthetic":
        out.add("camera calibration", OK, f"{where} (exact), {cw}x{ch}", **data)
    elif not cal.passed:
        out.add("camera calibration", WARN, f"{where}: {cw}x{ch}, reprojection "
                f"{cal.rms_px:.2f} px over {len(cal.views_used)} views: below the calibration's "
                f"own standard{old}", "calibrate again with more views of the checkerboard, "
                "sharp and spread over the frame", **data)
    elif age is not None and age > CALIBRATION_OLD_DAYS:
        out.add("camera calibration", WARN, f"{where}: {cw}x{ch}, {cal.rms_px:.2f} px{old}",
                "calibrate again if the camera, its focus or its mount moved since", **data)
    else:
        out.add("camera calibration", OK, f"{where}: {cw}x{ch}, {cal.rms_px:.2f} px RMS, "
                f"plane mapping from {cal.plane_view}{old}", **data)
    return img


def _age_days(path) -> float | None:
    if path is None:
        return None
    try:
        return (time.time() - Path(path).stat().st_mtime) / 86400.0
    except OSError:
        return None


def _robot_check(out: _Checks, robot: RobotParams, path, cal: CameraCalibration | None,
                 img: np.ndarray | None) -> None:
    where = "the paper's robot (calibration/paper-robot.toml)" if path is None else str(path)
    age = _age_days(path)
    text = where + (f", {age:.0f} days old" if age is not None else "")
    length_mm = robot.length_cm * 10.0
    data: dict = {"file": None if path is None else str(path), "age_days": age,
                  "length_mm": length_mm}
    span = None
    if cal is not None and cal.plane_homography is not None and img is not None:
        mpp = cal.mm_per_px()
        if mpp:
            span = length_mm / mpp
            data["length_px"] = span
            text += f"; the body ({length_mm:.0f} mm) spans {span:.0f} px"
    if span is not None and img is not None and span > img.shape[1]:
        out.add("robot calibration", FAIL, text + f", wider than the frame ({img.shape[1]} px)",
                "move the camera back, or check that the calibrations are of this rig", **data)
    elif span is not None and span < MIN_BODY_PX:
        out.add("robot calibration", WARN, text, f"bring the camera closer: the body should "
                f"span at least {MIN_BODY_PX} px", **data)
    elif path is None:
        out.add("robot calibration", WARN, text, "calibrate your robot from three stills "
                "(inchworm-lab calibrate, docs/calibration.md) and give --robot-calibration",
                **data)
    else:
        out.add("robot calibration", OK, text, **data)


# -- markers and LEDs -------------------------------------------------------------------------
def _marker_check(out: _Checks, img: np.ndarray, spec: MarkerSpec, n: int,
                  leds_px: tuple) -> None:
    try:
        det = detect(img, spec, blank=tuple(leds_px))
    except MarkerSpecError as exc:
        out.add("markers", FAIL, str(exc), "check --color")
        return
    proposed = None
    grey = img.ndim == 2 or int(np.ptp(img[::4, ::4].astype(np.int16), axis=2).max()) <= 8
    if not grey:
        try:
            proposed = propose_colour(img, n, max_area_px=spec.max_area_px).colour
        except MarkerSpecError:
            pass  # no colour shows n markers: said below
    colour = (f"proposed --color {proposed}" if proposed else
              "grey frames: markers by brightness (--color bright:N)" if grey else
              "no colour shows them as markers")
    text = f"{det.count} of {n} found with the marker settings; {colour}"
    data = {"found": det.count, "expected": n, "proposed_color": proposed,
            "centres_px": det.centres_px.tolist(), "ambiguous": det.ambiguous}
    if det.ambiguous is not None and det.count >= n:
        out.add("markers", WARN, f"{text}; {det.ambiguous}", "keep other things of the "
                "markers' colour (a second marker-like spot, tape, cables) out of view; "
                "inchworm-lab markers IMAGE --count N --overlay DIR shows the set chosen "
                "and what was left out", **data)
    elif det.count < n:
        try_colour = f" and try --color {proposed}" if proposed else ""
        out.add("markers", FAIL, text, f"bring the whole robot into view{try_colour}; check "
                "--markers, --color and --max-area (inchworm-lab markers IMAGE --learn "
                "--count N on a still)", **data)
    elif det.count > n:
        out.add("markers", WARN, text, "keep other marker-like things out of view, or give "
                "the sync LEDs as --leds (they are kept out of the detection)", **data)
    else:
        out.add("markers", OK, text, **data)


def _led_levels(img: np.ndarray, leds_px: tuple) -> np.ndarray:
    grey = img if img.ndim == 2 else img.mean(axis=2)
    h, w = grey.shape
    out = []
    for x, y, r in leds_px:
        x0, x1 = max(int(x - r), 0), min(int(math.ceil(x + r)) + 1, w)
        y0, y1 = max(int(y - r), 0), min(int(math.ceil(y + r)) + 1, h)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        disc = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
        out.append(float(grey[y0:y1, x0:x1][disc].mean()) if disc.any() else math.nan)
    return np.array(out)


def _led_check(out: _Checks, board: Board | None, frames: Iterator[Frame], shot: _Shot,
               leds_px: tuple, now_ns, blink: bool, progress: Progress) -> None:
    img = shot.frames[-1].image
    h, w = img.shape[:2]
    if len(leds_px) != 2:
        out.add("sync LEDs", WARN, "where the LEDs are in the frame is not given: cycles are "
                "then timed by the board alone and the camera's latency is not measured",
                "give the two LED discs as --leds X,Y,R X,Y,R (px, left then right)")
        return
    inside = all(r > 0 and 0 <= x - r and x + r < w and 0 <= y - r and y + r < h
                 for x, y, r in leds_px)
    if not inside:
        out.add("sync LEDs", FAIL, f"the LED discs {list(leds_px)} are not all inside the "
                f"{w}x{h} frame", "give --leds where the LEDs are (px, left then right)")
        return
    if board is None:
        out.add("sync LEDs", SKIP, "found in the frame; blinking not checked: no board")
        return
    latched = board.status()["faults"]
    if latched:
        out.add("sync LEDs", SKIP, f"found in the frame; blinking not checked: the board has "
                f"latched faults ({', '.join(latched)})")
        return
    if not blink:
        out.add("sync LEDs", WARN, "found in the frame; blinking not checked (no blink asked)",
                "run doctor without --no-blink to see them blink on the board's command")
        return
    before = [_led_levels(f.image, leds_px) for f in shot.frames]
    first_edge = len(board.led_edges)
    try:
        board.set_gait(BLINK)
        board.start(1)
    except BoardError as exc:
        out.add("sync LEDs", FAIL, f"found in the frame; the board refused the blink: {exc}",
                "see `inchworm-lab board status`")
        return
    task = progress.task("doctor: sync LEDs", None, "frames")
    t_start = now_ns()
    seen: list[tuple[int, np.ndarray]] = []
    try:
        for f in frames:
            seen.append((f.t_ns, _led_levels(f.image, leds_px)))
            task.advance(1)
            if f.t_ns - t_start > (BLINK.period_ms / 1000 + LED_LATENCY_S + 0.2) * 1e9:
                break
    except SourceError as exc:
        out.add("sync LEDs", FAIL, f"the camera stopped during the blink: {exc}",
                "check the camera's cable")
        return
    finally:
        task.close()
    deadline = time.monotonic() + 1.0  # the reader thread's last edges
    while time.monotonic() < deadline and len(board.led_edges) - first_edge < 4:
        time.sleep(0.01)
    board.stop()
    edges = list(board.led_edges)[first_edge:]
    on: dict[int, tuple[int, int]] = {}
    for side in (0, 1):
        rise = [e for e in edges if e.led == side and e.level == 1]
        fall = [e for e in edges if e.led == side and e.level == 0]
        if rise and fall:
            on[side] = (rise[0].t_ns, fall[-1].t_ns)
    if len(on) < 2:
        out.add("sync LEDs", FAIL, f"the board reported {len(edges)} LED edges for the "
                "blink, not 4: it did not drive both coils", "a coil owes its cool-down after "
                "a power-up or a run: wait 2 s and run doctor again; else check `board status`")
        return
    dark = np.nanmedian(np.array(before), axis=0)
    t = np.array([s[0] for s in seen])
    lv = np.array([s[1] for s in seen])
    results, problems = [], []
    for side, name in ((0, "left"), (1, "right")):
        s_ns, e_ns = on[side]
        own = (t >= s_ns) & (t <= e_ns + LED_LATENCY_S * 1e9)
        o_ns = on[1 - side]
        other = (t >= o_ns[0] + LED_LATENCY_S * 1e9) & (t <= o_ns[1])
        lit = float(np.max(lv[own, side])) if own.any() else math.nan
        contrast = lit - float(dark[side])
        cross = (float(np.max(lv[other, side])) - float(dark[side])) if other.any() else 0.0
        results.append({"led": name, "dark": float(dark[side]), "lit": lit,
                        "contrast": contrast, "lit_with_the_other": cross})
        if not contrast >= LED_MIN_CONTRAST and dark[side] >= 128:
            problems.append(f"the {name} LED shows lit while the board has it off (level "
                            f"{dark[side]:.0f}: wired to the supply, or another light there)")
        elif not contrast >= LED_MIN_CONTRAST:
            problems.append(f"the {name} LED did not light in the image ({contrast:+.0f} "
                            f"levels, {LED_MIN_CONTRAST} needed)")
        elif cross >= LED_MIN_CONTRAST:
            problems.append(f"the {name} disc also lit with the other LED (swapped or "
                            "overlapping discs?)")
    text = "; ".join(f"{r['led']} dark {r['dark']:.0f}, lit {r['lit']:.0f}" for r in results)
    if problems:
        out.add("sync LEDs", FAIL, f"the board blinked both LEDs (4 edges); {'; '.join(problems)}"
                f" ({text})", "check the LEDs' wiring and that they face the camera, and that "
                "--leds gives where each is (px, left then right)", leds=results)
    else:
        out.add("sync LEDs", OK, f"both blink on the board's command ({text})", leds=results)


def describe(report: DoctorReport) -> list[str]:
    """The report as text: one line per check, its fix on the line after."""
    width = max(len(c.name) for c in report.checks)
    lines = []
    for c in report.checks:
        lines.append(f"{c.status:<4}  {c.name:<{width}}  {c.summary}")
        if c.fix and c.status != OK:
            lines.append(f"{'':<4}  {'':<{width}}  fix: {c.fix}")
    n = {s: sum(c.status == s for c in report.checks) for s in (OK, WARN, FAIL, SKIP)}
    lines.append(f"{n[OK]} ok, {n[WARN]} warnings, {n[FAIL]} failed, {n[SKIP]} skipped"
                 f" ({datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')})")
    return lines
