"""Re-open a session: the recorded event stream to the same sinks as a live run (the rerun
view), optionally re-tracked from the recorded frames or re-fitted from the recorded markers
with new settings, and the per-cycle comparison recomputed.

A file cut short by a crash is read up to its last complete chunk and says so.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import events as ev
from ..board.driver import BoardError, ClockSync
from ..board.protocol import GaitCommand
from ..camera.calibration import CameraCalibration
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline, PipelineError
from ..camera.track import TrackConfig
from ..errors import InchwormError
from ..jsonable import no_json
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter, marker_fractions
from ..progress import SILENT, Progress
from ..session.reader import Session, read_session
from ..store import load_surrogate
from .cycles import CycleBook
from .predict import OpenLoopPrediction


class ReplayError(InchwormError):
    """A session that cannot be replayed as asked."""


@dataclass(frozen=True)
class ReplayResult:
    session: Path
    complete: bool
    problem: str | None
    exit_status: str                # as the run recorded it
    message: str
    simulated: bool
    cycles: list[ev.CycleSummary]
    recomputed: str                 # "" (as recorded), "retracked" or "refitted"
    frames: int
    frames_dropped: int
    fits_failed: int
    session_s: float
    wall_s: float
    body_length_mm: float
    #: the frames (with the new fits when recomputed), the recorded board and twin
    frame_events: list[ev.Frame] = no_json(default_factory=list)
    telemetry: list[ev.Telemetry] = no_json(default_factory=list)
    twin: list[ev.TwinState] = no_json(default_factory=list)
    #: chunks that failed their CRC and were skipped (where, what), one line each
    damaged: list[str] = field(default_factory=list)


def _robot(session: Session, robot: RobotParams | None) -> RobotParams:
    if robot is not None:
        return robot
    text = session.metadata.get("session", {}).get("robot_calibration_toml")
    if not text:
        raise ReplayError(f"{session.path}: no robot calibration recorded; give "
                          "--robot-calibration")
    return RobotParams.from_toml_text(text, f"{session.path} (recorded robot calibration)")


def _camera(session: Session) -> CameraCalibration:
    text = session.metadata.get("session", {}).get("camera_calibration_json")
    if not text:
        raise ReplayError(f"{session.path}: no camera calibration recorded")
    return CameraCalibration.from_dict(json.loads(text), f"{session.path} (camera)")


def _refit_frames(session: Session, robot: RobotParams, spec: MarkerSpec | None,
                  retrack: bool, progress: Progress) -> list[ev.Frame]:
    """Frames with new fits: from the recorded images (retrack) or markers (refit)."""
    meta = session.metadata.get("session", {})
    cal = _camera(session)
    n = int(meta.get("markers", 7))
    fitter = ShapeFitter(load_surrogate(robot, progress=progress), marker_fractions(robot, n))
    fitter.prepare(progress)
    if spec is None:
        spec = MarkerSpec(**json.loads(meta["marker_spec_json"])) if "marker_spec_json" in \
            meta else MarkerSpec(brightness=160, max_area_px=4000)
    leds = tuple(tuple(v) for v in json.loads(meta.get("leds_px_json", "[]")))
    pipe = FramePipeline(fitter, cal, TrackConfig(spec, n_markers=n, leds_px=leds))
    out = []
    task = progress.task("re-tracking" if retrack else "re-fitting", len(session.frames),
                         "frames")
    try:
        for f in session.frames:
            try:
                out.append(pipe.retrack(f).event if retrack else pipe.refit(f))
            except PipelineError as exc:
                raise ReplayError(f"{session.path}: {exc}") from None
            task.advance()
    finally:
        task.close()
    return out


def _cycles(session: Session, robot: RobotParams, frames: list[ev.Frame]
            ) -> list[ev.CycleSummary]:
    """The per-cycle comparison recomputed from the (new) fits and the recorded board."""
    meta = session.metadata.get("session", {})
    if "gait_json" not in meta:  # a tracked video (`track --session`): no board, no cycles
        return []
    gait = GaitCommand.from_dict(json.loads(meta["gait_json"]))
    cycles = int(meta.get("cycles", 1))
    clock = ClockSync(keep=10**6)
    for t in session.of(ev.Telemetry):
        clock.add(t.board_us, t.t_ns)

    def to_host_ns(board_us: int) -> int | None:
        try:
            return clock.to_host_ns(board_us)
        except BoardError:
            return None

    loc = Locomotion(robot, load_surrogate(robot))
    recorded = {c.cycle: c for c in session.cycles}
    book = CycleBook(loc, OpenLoopPrediction(loc, gait, cycles), to_host_ns,
                     lambda s, e: float("nan"))
    # the gaits a controller sent during the run, from the cycle each took effect in
    for c in session.of(ev.Command):
        if c.name == "SET_NEXT_GAIT":
            args = dict(c.args)
            book.set_gait(int(args.pop("from_cycle")), GaitCommand.from_dict(
                {k: v for k, v in args.items() if k != "controller"}))
    for e in session.of(ev.LedEdge):
        book.edge(e.board_us, e.led, e.level)
    for f in frames:
        book.frame(f)
    fps_ns = int(np.median(np.diff([f.t_ns for f in frames]))) if len(frames) > 1 else 0
    out = book.ready(fps_ns)
    partial = book.partial()
    if partial is not None:
        out.append(partial)
    # the twin's truth is not recomputable: keep what the run recorded
    return [replace(c, twin_mm=recorded[c.cycle].twin_mm) if c.cycle in recorded else c
            for c in out]


def replay(path: str | Path, sinks: Sequence[ev.Sink] = (), retrack: bool = False,
           refit: bool = False, robot: RobotParams | None = None,
           spec: MarkerSpec | None = None, progress: Progress = SILENT) -> ReplayResult:
    """Read the session at `path` and emit its events to `sinks` (closed at the end); with
    `retrack` or `refit`, with new fits and the cycles recomputed."""
    if retrack and refit:
        raise ReplayError("--retrack re-fits as well: give one of --retrack and --refit")
    wall0 = time.monotonic()
    session = read_session(path)
    frames = session.frames
    if not frames:
        end = session.metadata.get("session_end", {})
        why = (f"the run ended before its first frame ({end.get('exit_status')}: "
               f"{end.get('message')})" if end else
               session.problem or "the file holds no frame")
        raise ReplayError(f"{session.path}: no frame to replay: {why}")
    params = None
    recomputed = ""
    if retrack or refit or robot is not None:
        params = _robot(session, robot)
        if retrack or refit:
            frames = _refit_frames(session, params, spec, retrack, progress)
            recomputed = "retracked" if retrack else "refitted"
        cycles = _cycles(session, params, frames)
        recomputed = recomputed or "recomputed"
    else:
        cycles = session.cycles
    new_frames = iter(frames)
    try:
        for e in session.events:
            if isinstance(e, ev.CycleSummary) and recomputed:
                continue  # the recomputed ones follow the frames
            if isinstance(e, ev.Frame):
                e = next(new_frames)
            for s in sinks:
                s.handle(e)
        if recomputed:
            for c in cycles:
                for s in sinks:
                    s.handle(c)
    finally:
        for s in sinks:
            s.close()
    meta = session.metadata.get("session", {})
    end = session.metadata.get("session_end", {})
    if params is None and meta.get("robot_calibration_toml"):
        params = _robot(session, None)
    body = params.length_cm * 10.0 if params is not None else float("nan")
    span = (frames[-1].t_ns - frames[0].t_ns) / 1e9 if len(frames) > 1 else 0.0
    return ReplayResult(session.path, session.complete, session.problem,
                        end.get("exit_status", "unknown (the file has no end record)"),
                        end.get("message", ""), meta.get("rig") == "simulated", cycles,
                        recomputed, len(frames), int(sum(f.dropped_before for f in frames)),
                        int(sum(not f.fit_ok for f in frames)), span,
                        time.monotonic() - wall0, body, list(frames),
                        session.of(ev.Telemetry), session.of(ev.TwinState), session.damaged)
