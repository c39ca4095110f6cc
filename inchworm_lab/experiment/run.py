"""One experiment: the gait on the board, every frame tracked and fitted, the model alongside,
every event to the sinks (session file, view, ...), and a per-cycle table at the end.

    result = run_experiment(rig, robot, RunConfig(gait, cycles=3), sinks=[writer, view])

The plan is the RunConfig (the gait, the cycles, the markers, and a `control.Controller`
that may change the gait cycle by cycle); the engine owns the loop: each frame goes through
the camera pipeline (camera/pipeline.py) to the sinks, the board's telemetry and LED edges
follow it, the rig adds what it knows (a simulated rig's twin), and each complete cycle is
summed up and handed to the controller.

Whatever ends the run (the last cycle, Ctrl-C, an unplugged board, a dead camera, a bug), a
`finally` switches the coils off and waits for the board to confirm, writes the partial cycle
and the exit status, and closes every sink (the session file is finalised).
"""

from __future__ import annotations

import json
import logging
import platform
import queue
import socket
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .. import __version__
from .. import events as ev
from ..board.driver import BoardError
from ..board.protocol import describe_faults
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline, Step
from ..camera.track import (
    MAX_UNFITTED_SHARE,
    TrackConfig,
    UnusedKind,
    group_unused,
    led_edges,
    unfitted_problem,
)
from ..clocks import SyncError, match_edges
from ..errors import InchwormError
from ..jsonable import jsonable
from ..model.command import GaitCommand
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter, marker_fractions
from ..progress import SILENT, Progress
from ..store import load_surrogate, note_if_compiling
from .control import Controller, OpenLoop
from .cycles import CycleBook
from .predict import OpenLoopPrediction
from .rig import Rig

#: a run in which no frame fits for this long stops (markers lost, wrong settings)
STALL_S = 5.0
#: a camera that films fewer frames than this per gait cycle cannot measure the cycle
MIN_FRAMES_PER_CYCLE = 10
#: before START, the camera runs until this many frames in a row were each handled within
#: KEEP_UP_FRAMES frame intervals of their capture, none dropped (the pipeline keeps up)
STEADY_FRAMES = 5
KEEP_UP_FRAMES = 2.0
#: ... for at most this long (session time); a pipeline that cannot keep up by then ends the
#: run before START
WARM_UP_MAX_S = 10.0


class RunError(InchwormError):
    """An experiment that could not go on (the message says why)."""


class _LogLines(logging.Handler):
    """The project's warnings during a run, as LogMessage events into the engine's inbox
    (any thread may log; the engine hands them to the sinks with the board's events)."""

    LEVELS = ((logging.CRITICAL, ev.FATAL), (logging.ERROR, ev.ERROR),
              (logging.WARNING, ev.WARNING), (logging.INFO, ev.INFO))

    def __init__(self, inbox: queue.SimpleQueue, now_ns):
        super().__init__(logging.WARNING)
        self.inbox, self.now_ns = inbox, now_ns

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = next((v for lv, v in self.LEVELS if record.levelno >= lv), ev.DEBUG)
            self.inbox.put(ev.LogMessage(self.now_ns(), level, record.name,
                                         record.getMessage()))
        except Exception:  # noqa: BLE001 - logging never breaks the run
            self.handleError(record)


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
    #: after each cycle, may change the gait of a later one (default: never)
    controller: Controller = field(default_factory=OpenLoop)
    #: more for the session's metadata record (e.g. a closed-loop controller's target)
    metadata: dict[str, str] = field(default_factory=dict)
    #: more than this share of the frames not fitted makes the run an error (1.0: go on)
    max_unfitted_share: float = MAX_UNFITTED_SHARE
    #: which way the plane mapping's height axis points: "auto" (from the data), "up", "down"
    height_axis: str = "auto"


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
    controller: str = "open loop"
    #: gaits the controller sent the board during the run
    gait_changes: int = 0
    #: seconds spent in each stage of the loop, over the run: waiting for the camera (on a
    #: simulated rig: drawing the frame, moving the board and the twin), the pipeline's
    #: detect, fit, model and encode, the sinks (log) and the cycles' bookkeeping
    stage_s: dict[str, float] = field(default_factory=dict)
    #: a closed-loop controller's state after each cycle it learned from
    control: list[ev.ControlStep] = field(default_factory=list)
    #: why frames could not be fitted, grouped by kind, most frames first
    unusable_frames: list[UnusedKind] = field(default_factory=list)
    #: which side of the locomotion plane was up and how that was decided (camera/ground.py)
    ground: dict = field(default_factory=dict)
    #: more than RunConfig.max_unfitted_share of the frames were not fitted (the run's status
    #: is then "error", unless the share allowed is 1)
    too_many_unfitted: bool = False
    #: the camera's run before START: frames handled, seconds, and the largest lag (capture
    #: to handled, ms) of the frames that showed the pipeline keeping up
    warm_up: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.exit_status == "ok"


def _metadata(rig: Rig, robot: RobotParams, cfg: RunConfig, start_ns: int) -> dict[str, str]:
    return {
        "software": f"inchworm-lab {__version__}", "host": socket.gethostname(),
        "platform": platform.platform(), "start_ns": str(start_ns),
        "start_time": datetime.fromtimestamp(start_ns / 1e9, UTC).isoformat(),
        "robot_calibration_toml": robot.to_toml_text(),
        "camera_calibration_json": json.dumps(jsonable(rig.calibration.as_dict())),
        "gait_json": json.dumps(asdict(cfg.gait)), "cycles": str(cfg.cycles),
        "markers": str(cfg.n_markers), "marker_spec_json": json.dumps(jsonable(asdict(cfg.spec))),
        "board_json": json.dumps(jsonable(rig.board.info)), "origin": cfg.origin,
        # the board's limits and every change this session made (a hotter set included),
        # and why it last reset
        "board_limits_json": json.dumps(jsonable({
            "limits": rig.board.limits, "log": rig.board.limits_log,
            "reset_cause": rig.board.reset_cause})),
        "leds_px_json": json.dumps(jsonable(rig.leds_px)), "controller": cfg.controller.name,
        **rig.metadata(), **cfg.metadata,
    }


def run_experiment(rig: Rig, robot: RobotParams, cfg: RunConfig, sinks: Sequence[ev.Sink],
                   session: Path | None = None, progress: Progress = SILENT) -> RunResult:
    """Run `cfg.cycles` cycles of `cfg.gait` on `rig` (changed cycle by cycle where
    `cfg.controller` says so); every event goes to `sinks`, which are closed at the end.
    Returns the result whatever ended the run (a bug is re-raised after the coils are off
    and the sinks closed)."""
    problem = _plan_problem(rig, cfg)
    if problem is not None:  # nothing has started: the sinks are closed empty
        for s in sinks:
            s.close()
        raise RunError(problem)
    return _Engine(rig, robot, cfg, sinks, progress).run(session)


def _plan_problem(rig: Rig, cfg: RunConfig) -> str | None:
    if not 1 <= cfg.cycles <= 10000:
        return f"cycles must be 1..10000, got {cfg.cycles}"
    if not 0.0 <= cfg.max_unfitted_share <= 1.0:
        return f"the share of frames allowed unfitted must be 0..1, got {cfg.max_unfitted_share}"
    fps = rig.camera.fps
    per_cycle = (fps or 0.0) * cfg.gait.period_ms / 1000.0
    if fps is not None and per_cycle < MIN_FRAMES_PER_CYCLE:
        return (f"the camera's {fps:g} fps films {per_cycle:.2g} frames per "
                f"{cfg.gait.period_ms / 1000:g} s cycle; measuring a cycle needs at least "
                f"{MIN_FRAMES_PER_CYCLE}")
    return None


class _Engine:
    """The loop of one experiment: frames in, events out, cycles summed up and handed to the
    controller, and a `finally` that switches the coils off and closes the sinks."""

    def __init__(self, rig: Rig, robot: RobotParams, cfg: RunConfig,
                 sinks: Sequence[ev.Sink], progress: Progress):
        self.wall0 = time.monotonic()
        self.rig, self.robot, self.cfg, self.sinks = rig, robot, cfg, sinks
        self.board = rig.board
        self.progress = progress
        note_if_compiling(progress)
        sur = load_surrogate(robot, progress=progress)
        loc = Locomotion(robot, sur)
        fitter = ShapeFitter(sur, marker_fractions(robot, cfg.n_markers))
        fitter.prepare(progress)
        self.pipe = FramePipeline(fitter, rig.calibration, TrackConfig(
            cfg.spec, n_markers=cfg.n_markers, leds_px=tuple(rig.leds_px),
            height_axis=cfg.height_axis))
        self.cycles = CycleBook(loc, OpenLoopPrediction(loc, cfg.gait, cfg.cycles,
                                                        cfg.duty_cap_permille),
                                self.board.clock.host_ns_or_none, rig.twin_displacement_mm)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.board.listeners.append(self.inbox.put)
        self.log_lines = _LogLines(self.inbox, rig.now_ns)
        self.counts = {"frames": 0, "dropped": 0, "failed": 0, "missing": 0}
        self.frame_ns = int(1e9 / (rig.camera.fps or 30.0))
        self.twin_err: list[tuple[float, float, float, float]] = []
        self.lead = cfg.gait.lead
        self.led_seen: list[tuple[int, float]] = []  # (t_ns, the leading LED's level)
        self.board_rising: list[int] = []            # the leading LED's rising edges, board µs
        self.notes: Counter[str] = Counter()
        self.truth: deque[list[ev.Event]] = deque()  # the rig's events of frames held back
        self.pending: deque[Step] = deque()          # frames released, not yet handled
        self.unfitted: list[str] = []                # why each frame was not fitted
        self.unused: list[UnusedKind] = []
        self.last_fit_ns = self.started_ns = 0
        self.warm_up: dict = {}
        self.gait_changes = 0
        self.control_steps: list[ev.ControlStep] = []
        self.stage_s = dict.fromkeys(("camera", "detect", "fit", "model", "encode", "log",
                                      "cycles"), 0.0)

    def _timed(self, stage: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.stage_s[stage] += t1 - t0
        return t1

    def emit(self, e: ev.Event) -> None:
        for s in self.sinks:
            s.handle(e)

    def command(self, name: str, call, **args) -> None:
        call()
        self.emit(ev.Command(self.rig.now_ns(), name, args))

    def run(self, session: Path | None) -> RunResult:
        rig, cfg = self.rig, self.cfg
        start_ns = rig.now_ns()
        status, message, confirmed = "ok", "", False
        task = self.task = self.progress.task("run", None, "frames")
        project_log = logging.getLogger("inchworm_lab")
        project_log.addHandler(self.log_lines)
        try:
            self.emit(ev.SessionStart(start_ns, _metadata(rig, self.robot, cfg, start_ns)))
            latched = self.board.status()["faults"]
            if latched:  # the board would refuse START: said before the camera runs
                raise RunError(f"the board has latched faults: {', '.join(latched)}; the gait "
                               "cannot start (`inchworm-lab board status` shows them, `board "
                               "clear-faults` clears them once understood)")
            self.command("SET_GAIT", lambda: self.board.set_gait(cfg.gait), **asdict(cfg.gait))
            # the camera runs first: START only once frames flow and the pipeline keeps up,
            # so that frames lie before the first cycle's start (else it cannot be measured)
            frames = iter(rig.camera.frames())
            self.last_fit_ns = rig.now_ns()
            self.warm_up = self.warm_up_camera(frames, task)
            self.command("START", lambda: self.board.start(cfg.cycles), cycles=cfg.cycles)
            self.started_ns = self.last_fit_ns = rig.now_ns()
            end_ns: int | None = None
            while True:
                t0 = time.perf_counter()
                frame = next(frames, None)
                self._timed("camera", t0)
                if frame is None:
                    break
                t_ns = self.on_frame(frame, task)
                if len(self.cycles.done) == cfg.cycles:
                    end_ns = end_ns or t_ns + int(cfg.settle_s * 1e9)
                    if t_ns >= end_ns:
                        break
            if len(self.cycles.done) < cfg.cycles:
                raise RunError(f"the camera stopped after {self.counts['frames']} frames, "
                               f"before the gait's {cfg.cycles} cycles ended")
            self.check_fits()
        except KeyboardInterrupt:
            status, message = "interrupted", "interrupted (Ctrl-C)"
        except (InchwormError, OSError) as exc:
            status, message = "error", " ".join(str(exc).split())
        except BaseException as exc:
            status, message = "error", f"internal error: {exc!r}"
            raise
        finally:
            task.close()
            try:
                status, message, confirmed = self.finish(status, message)
            finally:
                project_log.removeHandler(self.log_lines)
        c = self.counts
        return RunResult(status, message, session, rig.simulated, list(self.cycles.done),
                         self.cycles.prediction.per_cycle(), c["frames"], c["dropped"],
                         c["failed"], c["missing"], (rig.now_ns() - start_ns) / 1e9,
                         time.monotonic() - self.wall0, self.robot.length_cm * 10.0, confirmed,
                         _twin_report(rig.twin_description(), self.twin_err),
                         _video_clock(self.led_seen, [self.cycles.to_host_ns(b)
                                                      for b in self.board_rising]),
                         self.cfg.controller.name, self.gait_changes, dict(self.stage_s),
                         list(self.control_steps),
                         self.unused or group_unused(self.unfitted), self.pipe.ground_record(),
                         unfitted_problem(c["failed"], c["frames"], cfg.max_unfitted_share,
                                          []) is not None, dict(self.warm_up))

    def warm_up_camera(self, frames, task) -> dict:
        """Frames before START, through the pipeline and to the sinks as any other, until
        STEADY_FRAMES in a row were each handled within KEEP_UP_FRAMES frame intervals of
        their capture with none dropped; RunError when that does not happen within
        WARM_UP_MAX_S or the camera stops. On a simulated rig's virtual clock a frame is
        handled at its own time: the warm-up is STEADY_FRAMES frames, whatever the load."""
        limit_ns = KEEP_UP_FRAMES * self.frame_ns
        first_ns: int | None = None
        steady: list[int] = []
        n = 0
        while True:
            t0 = time.perf_counter()
            frame = next(frames, None)
            self._timed("camera", t0)
            if frame is None:
                raise RunError(f"the camera stopped after {n} frames, before the gait started")
            dropped = self.counts["dropped"]
            self.on_frame(frame, task)
            n += 1
            lag_ns = self.rig.now_ns() - frame.t_ns
            first_ns = frame.t_ns if first_ns is None else first_ns
            if lag_ns <= limit_ns and self.counts["dropped"] == dropped:
                steady.append(lag_ns)
            else:
                steady.clear()
            if len(steady) >= STEADY_FRAMES:
                return {"frames": n, "s": (frame.t_ns - first_ns) / 1e9,
                        "max_lag_ms": max(steady) / 1e6}
            if frame.t_ns - first_ns > WARM_UP_MAX_S * 1e9:
                fps = 1e9 / self.frame_ns
                raise RunError(
                    f"the pipeline does not keep up with the camera's {fps:g} fps: after "
                    f"{WARM_UP_MAX_S:g} s the last frame was handled {lag_ns / 1e6:.0f} ms "
                    f"after its capture ({self.counts['dropped']} frames dropped); the gait "
                    "was not started (lower the camera's frame rate or size, or free the CPU)")

    def on_frame(self, frame, task) -> int:
        """One frame: tracked and fitted, its events and the board's emitted, cycles summed
        up and handed to the controller (for each frame the pipeline releases: none while it
        holds frames back to find which side of the plane is up); returns the frame's time."""
        failure = self.board.failure
        if failure is not None:
            raise failure
        counts = self.counts
        dropped = getattr(self.rig.camera, "dropped", 0) - counts["dropped"]
        counts["dropped"] += dropped
        steps = self.pipe.process(frame, dropped)
        for stage in ("detect", "fit", "model", "encode"):
            self.stage_s[stage] += getattr(self.pipe.timings, stage)
        self.truth.append(self.rig.truth_events())  # the rig's events of this frame
        self.pending.extend(steps)
        while self.pending:
            self.on_step(self.pending.popleft(), task)
        if not steps:
            self.drain_board()
        since = frame.t_ns - self.started_ns
        first_rise_ms = max(s.start_ms + s.rise_ms for s in self.cfg.gait.sides)
        if self.started_ns and self.cycles.first_us is None and \
                since > 2e9 + first_rise_ms * 1e6:
            raise RunError("no LED edge from the board 2 s after START: is the gait "
                           "running? (check the board's faults with `board status`)")
        return frame.t_ns

    def on_step(self, step, task) -> None:
        """One frame the pipeline released, with the rig's events of its time."""
        row, fit, e = step.row, step.row.fit, step.event
        counts = self.counts
        t0 = time.perf_counter()
        self.emit(e)
        t0 = self._timed("log", t0)
        self.cycles.frame(e)
        if len(row.led_level) > self.lead:
            self.led_seen.append((e.t_ns, float(row.led_level[self.lead])))
        counts["frames"] += 1
        counts["failed"] += not fit.ok
        counts["missing"] += int(row.missing.sum())
        self.drain_board()
        for t in self.truth.popleft() if self.truth else ():
            self.emit(t)
            if isinstance(t, ev.TwinState) and fit.ok:
                self.twin_err.append((fit.a_left - t.a_left, fit.a_right - t.a_right,
                                      e.sigma_a_left, e.sigma_a_right))
        t0 = self._timed("log", t0)
        for s in self.cycles.ready(self.frame_ns):
            self.emit(s)
            self.on_cycle(s)
        self._timed("cycles", t0)
        if fit.ok:
            self.last_fit_ns = e.t_ns
        else:
            self.unfitted.append(row.notes[0] if row.notes else fit.reason)
            self.notes.update(row.notes or [fit.reason])
            if e.t_ns - self.last_fit_ns > STALL_S * 1e9:
                raise RunError(f"no frame could be fitted for {STALL_S:g} s; most often: "
                               f"{self.notes.most_common(1)[0][0]} (check --markers, --color "
                               "and --max-area, and that the robot is in view)")
        _describe(task, self.cycles, self.cfg, fit, row, counts, self.wall0, self.board)

    def check_fits(self) -> None:
        """The frames the pipeline still holds (the run ended before the data decided which
        side is up: GroundError), then more than `max_unfitted_share` of the frames not
        fitted ends the run as an error (RunError), unless the user allowed it."""
        self.pending.extend(self.pipe.flush())
        while self.pending:
            self.on_step(self.pending.popleft(), self.task)
        c = self.counts
        self.unused = group_unused(self.unfitted)
        problem = unfitted_problem(c["failed"], c["frames"], self.cfg.max_unfitted_share,
                                   self.unused)
        if problem:
            raise RunError(problem)

    def drain_board(self) -> None:
        """The driver's telemetry and LED edges (events already) to the sinks and cycles; a
        fault the board reports during the run (a reset, a heat or on-time limit, a missed
        heartbeat, an emergency stop) ends it: nothing that touched a fault is "ok"."""
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            self.emit(item)
            if isinstance(item, ev.Telemetry) and item.faults:
                names = ", ".join(describe_faults(item.faults)) or f"flags {item.faults:#x}"
                when = (f"during cycle {item.cycle + 1}" if self.started_ns else
                        "before the gait started")
                self.emit(ev.LogMessage(item.t_ns, ev.ERROR, "board",
                                        f"fault {when}: {names} (telemetry faults="
                                        f"{item.faults:#x}, phase {item.phase_ms} ms)"))
                raise RunError(f"the board reported a fault {when}: {names} (its coils are "
                               "off; `inchworm-lab board status` shows it, `board "
                               "clear-faults` clears it once understood)")
            if isinstance(item, ev.LedEdge):
                self.cycles.edge(item.board_us, item.led, item.level)
                if item.led == self.lead and item.level == 1:
                    self.board_rising.append(item.board_us)

    def on_cycle(self, summary: ev.CycleSummary) -> None:
        """A complete cycle to the controller; a gait it returns goes to the board for the
        next cycle that has not started (the board swaps it in at that cycle's start)."""
        k = summary.cycle
        if k >= self.cfg.cycles - 1:  # the next cycle is running or there is none
            return
        tel = self.board.telemetry[-1] if self.board.telemetry else None
        result = self.cycles.result(summary, tel.faults if tel else 0)
        gait = self.cfg.controller.on_cycle(result)
        step = self.cfg.controller.step_event()
        if step is not None:
            self.emit(step)
            self.control_steps.append(step)
        if gait is None:
            return
        self.board.set_next_gait(gait)
        # the cycle it takes effect in: the one after the cycle running now (the board swaps
        # it in at that boundary), unless the boundary came between the two calls
        st = self.board.status()
        running = int(st["cycle"]) + 1
        from_cycle = running + 1 if st.get("next_gait_pending", True) else running
        if from_cycle <= len(self.cycles.done):
            raise RunError(f"the board took the next gait in cycle {from_cycle}, which is "
                           "already summed up")
        self.cycles.set_gait(from_cycle, gait)
        self.gait_changes += 1
        self.emit(ev.Command(self.rig.now_ns(), "SET_NEXT_GAIT",
                             {**asdict(gait), "from_cycle": from_cycle,
                              "controller": self.cfg.controller.name}))

    def finish(self, status: str, message: str) -> tuple[str, str, bool]:
        """Coils off (confirmed by the board), the partial cycle, the end record; every sink
        closed whatever fails on the way."""
        confirmed, why = _coils_off(self.board)
        if not confirmed:
            message = (message + "; " if message else "") + why
        problems: list[str] = []

        def tell_each(e: ev.Event) -> None:  # a sink that fails here does not stop the others
            for s in self.sinks:
                try:
                    s.handle(e)
                except InchwormError as exc:
                    problems.append(str(exc))

        try:
            # frames released but not yet handled, and those held back while the ground was
            # undecided (fitted with the mapping as given): kept in the session all the same
            for step in [*self.pending, *self.pipe.release()]:
                tell_each(step.event)
                self.counts["frames"] += 1
                self.counts["failed"] += not step.event.fit_ok
            for truth in self.truth:  # the rig's events of those frames
                for t in truth:
                    tell_each(t)
            partial = self.cycles.partial() if status != "ok" else None
            if partial is not None:
                tell_each(partial)
            if confirmed:
                tell_each(ev.Command(self.rig.now_ns(), "STOP", {"confirmed": True}))
            while True:  # warnings logged since the last frame
                try:
                    item = self.inbox.get_nowait()
                except queue.Empty:
                    break
                if isinstance(item, ev.LogMessage):
                    tell_each(item)
            for line in self.end_lines(status, message, partial):
                tell_each(line)
            tell_each(ev.SessionStop(self.rig.now_ns(), status, message, {
                "ground_json": json.dumps(jsonable(self.pipe.ground_record())),
                "warm_up_json": json.dumps(jsonable(self.warm_up))}))
        finally:
            for sink in self.sinks:
                try:
                    sink.close()
                except InchwormError as exc:
                    problems.append(str(exc))
        for p in dict.fromkeys(problems):  # once each
            if p not in message:
                status = "error"
                message = (message + "; " if message else "") + p
        return status, message, confirmed


    def end_lines(self, status: str, message: str, partial: ev.CycleSummary | None
                  ) -> list[ev.LogMessage]:
        """How the run ended, as the log lines of the session (foxglove.Log's /log): the
        frames not fitted, by kind, where there were any, the partial cycle, and the exit
        status with its message (an error's says the fault that ended the run)."""
        t = self.rig.now_ns()
        lines = []
        for kind in self.unused or group_unused(self.unfitted):
            lines.append(ev.LogMessage(t, ev.WARNING, "run",
                                       f"frames not fitted: {kind}"))
        if partial is not None:
            lines.append(ev.LogMessage(t, ev.WARNING, "run",
                                       f"cycle {partial.cycle} ended early: measured "
                                       f"{partial.measured_mm:.3f} mm up to the last fit"))
        level = {"ok": ev.INFO, "interrupted": ev.WARNING}.get(status, ev.ERROR)
        lines.append(ev.LogMessage(t, level, "run", f"run ended: {status}"
                                   + (f": {message}" if message else "")
                                   + f" ({len(self.cycles.done)} cycles, "
                                   f"{self.counts['frames']} frames)"))
        return lines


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
            "matched_edges": tm.matched_edges, "residual_rms_ms": tm.residual_rms_s * 1e3}


def _twin_report(description: dict | None, errs) -> dict | None:
    if description is None:
        return None
    e = np.array(errs).reshape(-1, 4)
    d = dict(description)
    if len(e):
        d["a_rms_error"] = [float(np.sqrt(np.mean(e[:, 0] ** 2))),
                            float(np.sqrt(np.mean(e[:, 1] ** 2)))]
        d["a_within_2_sigma"] = [float(np.mean(np.abs(e[:, 0]) <= 2 * e[:, 2])),
                                 float(np.mean(np.abs(e[:, 1]) <= 2 * e[:, 3]))]
        d["a_error_over_sigma_rms"] = [float(np.sqrt(np.mean((e[:, 0] / e[:, 2]) ** 2))),
                                       float(np.sqrt(np.mean((e[:, 1] / e[:, 3]) ** 2)))]
    return d
