"""One experiment: the gait on the board, every frame tracked and fitted, the model alongside,
every event to the sinks (session file, view, ...), and a per-cycle table at the end.

    result = run_experiment(rig, robot, RunConfig(gait, cycles=3), sinks=[writer, view])

Whatever ends the run (the last cycle, Ctrl-C, an unplugged board, a dead camera, a bug), a
`finally` switches the coils off and waits for the board to confirm, writes the partial cycle
and the exit status, and closes every sink (the session file is finalised).
"""

from __future__ import annotations

import json
import platform
import queue
import socket
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import tomli_w

from .. import __version__
from .. import events as ev
from ..board.driver import BoardError
from ..board.protocol import GaitCommand
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline
from ..camera.sync import SyncError, match_edges
from ..camera.track import TrackConfig, led_edges
from ..errors import InchwormError
from ..jsonable import jsonable
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter, marker_fractions
from ..progress import SILENT, Progress
from ..store import COMPILING_NOTE, kernels_compiled, load_surrogate
from .cycles import CycleBook
from .predict import open_loop_per_cycle
from .rig import Rig

#: a run in which no frame fits for this long stops (markers lost, wrong settings)
STALL_S = 5.0


class RunError(InchwormError):
    """An experiment that could not go on (the message says why)."""


@dataclass(frozen=True)
class RunConfig:
    gait: GaitCommand = field(default_factory=GaitCommand)
    cycles: int = 2
    spec: MarkerSpec = field(default_factory=lambda: MarkerSpec(brightness=160,
                                                                max_area_px=4000))
    n_markers: int = 7
    #: frames recorded after the last cycle ends
    settle_s: float = 0.5
    duty_cap_permille: int = 800
    #: the command line or caller, recorded in the session
    origin: str = ""


@dataclass(frozen=True)
class RunResult:
    exit_status: str                    # "ok", "interrupted" or "error"
    message: str
    session: Path | None
    simulated: bool
    cycles: list[ev.CycleSummary]
    predicted_open_loop_mm: list[float]
    frames: int
    frames_dropped: int
    fits_failed: int
    markers_missing: int
    session_s: float                    # session (rig) time covered
    wall_s: float
    body_length_mm: float
    coils_off_confirmed: bool
    #: simulated rigs: the twin's hidden parameters and how the fit compares with its truth
    twin: dict | None = None
    #: the camera's clock against the board's, from the sync LED seen in the frames and the
    #: board's own edges (offset = the camera's latency), where the LED discs are known
    video_to_board: dict | None = None

    @property
    def ok(self) -> bool:
        return self.exit_status == "ok"


def _metadata(rig: Rig, robot: RobotParams, cfg: RunConfig, start_ns: int) -> dict[str, str]:
    meta = {
        "software": f"inchworm-lab {__version__}", "host": socket.gethostname(),
        "platform": platform.platform(), "start_ns": str(start_ns),
        "start_time": datetime.fromtimestamp(start_ns / 1e9, UTC).isoformat(),
        "rig": "simulated" if rig.simulated else "real",
        "robot_calibration_toml": robot.to_toml_text(),
        "camera_calibration_json": json.dumps(jsonable(rig.calibration.as_dict())),
        "gait_json": json.dumps(asdict(cfg.gait)), "cycles": str(cfg.cycles),
        "markers": str(cfg.n_markers), "marker_spec_json": json.dumps(jsonable(asdict(cfg.spec))),
        "board_json": json.dumps(jsonable(rig.board.info)), "origin": cfg.origin,
        "leds_px_json": json.dumps(jsonable(rig.leds_px)),
    }
    if rig.simulated:
        meta["scene_json"] = json.dumps(asdict(rig.scene))  # type: ignore[attr-defined]
        meta["twin_calibration_toml"] = tomli_w.dumps(
            {"robot": rig.hidden.as_dict()})  # type: ignore[attr-defined]
    return meta


def run_experiment(rig: Rig, robot: RobotParams, cfg: RunConfig, sinks: Sequence[ev.Sink],
                   session: Path | None = None, progress: Progress = SILENT) -> RunResult:
    """Run `cfg.cycles` cycles of `cfg.gait` on `rig`; every event goes to `sinks`, which are
    closed at the end. Returns the result whatever ended the run (a bug is re-raised after
    the coils are off and the sinks closed)."""
    if not 1 <= cfg.cycles <= 10000:
        raise RunError(f"cycles must be 1..10000, got {cfg.cycles}")
    wall0 = time.monotonic()
    board = rig.board
    if not kernels_compiled():
        progress.note(COMPILING_NOTE)
    sur = load_surrogate(robot, progress=progress)
    loc = Locomotion(robot, sur)
    fitter = ShapeFitter(sur, marker_fractions(robot, cfg.n_markers))
    fitter.prepare(progress)
    pipe = FramePipeline(fitter, rig.calibration, TrackConfig(
        cfg.spec, n_markers=cfg.n_markers, leds_px=tuple(rig.leds_px)))
    open_loop = open_loop_per_cycle(loc, cfg.gait, cfg.cycles, cfg.duty_cap_permille)
    twin = getattr(rig, "twin", None)
    cycles = CycleBook(loc, cfg.gait, cfg.cycles, open_loop, _clock(board),
                       None if twin is None else twin.delta)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    board.listeners.append(inbox.put)
    start_ns = rig.now_ns()
    counts = {"frames": 0, "dropped": 0, "failed": 0, "missing": 0}
    status, message, confirmed = "ok", "", False
    frame_ns = int(1e9 / (rig.camera.fps or 30.0))
    end_ns: int | None = None
    twin_err: list[tuple[float, float, float, float]] = []
    lead = cfg.gait.lead
    led_seen: list[tuple[int, float]] = []   # (t_ns, the leading LED's level in the frame)
    board_rising: list[int] = []             # the leading LED's rising edges, board µs
    task = progress.task("run", None, "frames")

    def emit(e: ev.Event) -> None:
        for s in sinks:
            s.handle(e)

    def command(name: str, call, **args) -> None:
        call()
        emit(ev.Command(rig.now_ns(), name, args))

    try:
        emit(ev.SessionStart(start_ns, _metadata(rig, robot, cfg, start_ns)))
        command("SET_GAIT", lambda: board.set_gait(cfg.gait), **asdict(cfg.gait))
        command("START", lambda: board.start(cfg.cycles), cycles=cfg.cycles)
        started_ns = last_fit_ns = rig.now_ns()
        notes: Counter[str] = Counter()
        for frame in rig.camera.frames():
            failure = getattr(board, "failure", None)
            if failure is not None:
                raise failure
            dropped = getattr(rig.camera, "dropped", 0) - counts["dropped"]
            counts["dropped"] += dropped
            step = pipe.process(frame, dropped)
            row, fit, e = step.row, step.row.fit, step.event
            emit(e)
            cycles.frame(e)
            if len(row.led_level) > lead:
                led_seen.append((frame.t_ns, float(row.led_level[lead])))
            counts["frames"] += 1
            counts["failed"] += not fit.ok
            counts["missing"] += int(row.missing.sum())
            while True:
                try:
                    item = inbox.get_nowait()
                except queue.Empty:
                    break
                emit(item)  # the driver's Telemetry and LedEdge are events already
                if isinstance(item, ev.LedEdge):
                    cycles.edge(item.board_us, item.led, item.level)
                    if item.led == lead and item.level == 1:
                        board_rising.append(item.board_us)
            if rig.simulated:
                t_ns, al, ar, foot = rig.truth[-1]  # type: ignore[attr-defined]
                emit(ev.TwinState(t_ns, al, ar, foot))
                if fit.ok:
                    twin_err.append((fit.a_left - al, fit.a_right - ar, e.sigma_a_left,
                                     e.sigma_a_right))
            for s in cycles.ready(frame_ns):
                emit(s)
            since = frame.t_ns - started_ns
            first_rise_ms = max(s.start_ms + s.rise_ms for s in cfg.gait.sides)
            if cycles.first_us is None and since > 2e9 + first_rise_ms * 1e6:
                raise RunError("no LED edge from the board 2 s after START: is the gait "
                               "running? (check the board's faults with `board status`)")
            if fit.ok:
                last_fit_ns = frame.t_ns
            else:
                notes.update(row.notes or [fit.reason])
                if frame.t_ns - last_fit_ns > STALL_S * 1e9:
                    raise RunError(f"no frame could be fitted for {STALL_S:g} s; most often: "
                                   f"{notes.most_common(1)[0][0]} (check --markers, --color "
                                   "and --max-area, and that the robot is in view)")
            _describe(task, cycles, cfg, fit, row, counts, wall0, board)
            if len(cycles.done) == cfg.cycles:
                end_ns = end_ns or frame.t_ns + int(cfg.settle_s * 1e9)
                if frame.t_ns >= end_ns:
                    break
        else:
            if len(cycles.done) < cfg.cycles:
                raise RunError(f"the camera stopped after {counts['frames']} frames, before "
                               f"the gait's {cfg.cycles} cycles ended")
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted (Ctrl-C)"
    except (InchwormError, OSError) as exc:
        status, message = "error", " ".join(str(exc).split())
    except BaseException as exc:
        status, message = "error", f"internal error: {exc!r}"
        raise
    finally:
        task.close()
        confirmed, why = _coils_off(board)
        if not confirmed:
            message = (message + "; " if message else "") + why
        try:
            partial = cycles.partial() if status != "ok" else None
            if partial is not None:
                emit(partial)
            if confirmed:
                emit(ev.Command(rig.now_ns(), "STOP", {"confirmed": True}))
            emit(ev.SessionStop(rig.now_ns(), status, message))
        finally:
            for sink in sinks:
                try:
                    sink.close()
                except InchwormError as exc:
                    status = "error"
                    message = (message + "; " if message else "") + str(exc)
    twin = None
    if rig.simulated:
        twin = _twin_report(rig, twin_err)
    video = _video_clock(led_seen, [cycles.to_host_ns(b) for b in board_rising])
    return RunResult(status, message, session, rig.simulated, list(cycles.done), open_loop,
                     counts["frames"], counts["dropped"], counts["failed"], counts["missing"],
                     (rig.now_ns() - start_ns) / 1e9, time.monotonic() - wall0,
                     robot.length_cm * 10.0, confirmed, twin, video)


def _clock(board):
    """Board µs -> session ns through the driver's live clock map (None until it has one)."""
    def to_host_ns(board_us: int) -> int | None:
        try:
            return board.clock.to_host_ns(board_us)
        except BoardError:
            return None
    return to_host_ns


def _coils_off(board) -> tuple[bool, str]:
    """STOP: the board's ACK confirms that it switched both outputs off."""
    try:
        board.stop()
        return True, ""
    except BoardError as exc:
        return False, (f"coils-off not confirmed ({exc}); the board's heartbeat timeout "
                       "switches them off within 250 ms")


def _describe(task, cycles: CycleBook, cfg: RunConfig, fit, row, counts, wall0, board) -> None:
    if counts["frames"] % 5:
        return
    tel = board.telemetry[-1] if board.telemetry else None
    c = min((tel.cycle if tel else 0) + 1, cfg.cycles)
    fps = counts["frames"] / max(time.monotonic() - wall0, 1e-9)
    disp = (cycles.foot[-1] - cycles.foot[0]) if cycles.foot else 0.0
    task.advance(5)
    task.describe(f"cycle {c}/{cfg.cycles} | {fps:.0f} fps | markers "
                  f"{int((~row.missing).sum())}/{cfg.n_markers} | A=({fit.a_left:.2f}, "
                  f"{fit.a_right:.2f}) | x {disp:+.2f} mm")


def _video_clock(led_seen: list[tuple[int, float]], board_ns: list[int | None]
                 ) -> dict | None:
    """Video time against board time from the leading LED: its rising edges in the frames
    (timed between frames by the disc's brightness, halfway between its dark and lit
    levels) matched to the board's (on the session clock)."""
    board = [b for b in board_ns if b is not None]
    if len(led_seen) < 3 or len(board) < 2:
        return None
    t0 = led_seen[0][0]
    t = np.array([(s[0] - t0) / 1e9 for s in led_seen])
    level = np.array([s[1] for s in led_seen])
    if np.ptp(level) < 20:  # the LED never shows: its disc is not where we look
        return None
    rising = [v for v, s in led_edges(t, level, 0.5 * (level.min() + level.max())) if s == 1]
    try:
        tm = match_edges(rising, (np.array(board, float) - t0) / 1e9)
    except SyncError:
        return None
    return {"latency_ms": -tm.offset_s * 1e3, "drift_ppm": tm.drift_ppm,
            "matched_edges": tm.matched, "residual_rms_ms": tm.residual_rms_s * 1e3}


def _twin_report(rig, errs) -> dict:
    e = np.array(errs).reshape(-1, 4)
    d = {"hidden_calibration": rig.hidden.as_dict(), "scene": asdict(rig.scene)}
    if len(e):
        d["a_rms_error"] = [float(np.sqrt(np.mean(e[:, 0] ** 2))),
                            float(np.sqrt(np.mean(e[:, 1] ** 2)))]
        d["a_within_2_sigma"] = [float(np.mean(np.abs(e[:, 0]) <= 2 * e[:, 2])),
                                 float(np.mean(np.abs(e[:, 1]) <= 2 * e[:, 3]))]
        d["a_error_over_sigma_rms"] = [float(np.sqrt(np.mean((e[:, 0] / e[:, 2]) ** 2))),
                                       float(np.sqrt(np.mean((e[:, 1] / e[:, 3]) ** 2)))]
    return d
