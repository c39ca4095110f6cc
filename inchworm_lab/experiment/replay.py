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
from ..camera.calibration import CameraCalibration
from ..camera.ground import GroundError
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline, PipelineError
from ..camera.track import TrackConfig
from ..clocks import ClockSync
from ..errors import InchwormError
from ..jsonable import no_json
from ..model.command import GaitCommand, commanded_actuation
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter, marker_fractions
from ..progress import SILENT, Progress
from ..session.reader import Session, read_session
from ..store import load_surrogate
from .cycles import CycleBook
from .predict import OpenLoopPrediction, displacement_between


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
    #: the session over time beside both predictions (for the figure; with `traces`)
    traces: SessionTraces | None = no_json(default=None)
    #: a closed-loop controller's state after each cycle it learned from, as recorded
    control: list[ev.ControlStep] = field(default_factory=list)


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
    pipe = FramePipeline(fitter, cal, TrackConfig(spec, n_markers=n, leds_px=leds,
                                                  height_axis=_height_axis(session)))
    out: list[ev.Frame] = []
    task = progress.task("re-tracking" if retrack else "re-fitting", len(session.frames),
                         "frames")
    try:
        for f in session.frames:
            try:
                out.extend([s.event for s in pipe.retrack(f)] if retrack else pipe.refit(f))
            except PipelineError as exc:
                raise ReplayError(f"{session.path}: {exc}") from None
            task.advance()
        out.extend(s.event for s in pipe.flush())
    except GroundError as exc:
        raise ReplayError(f"{session.path}: {exc}") from None
    finally:
        task.close()
    return out


def _height_axis(session: Session) -> str:
    """The plane's height axis as the run was told it (--height-axis), else "auto": found
    again from the data, as the run found it (camera/ground.py)."""
    text = session.metadata.get("session_end", {}).get("ground_json")
    try:
        ground = json.loads(text) if text else {}
    except json.JSONDecodeError:
        ground = {}
    if isinstance(ground, dict) and ground.get("source") == "given":
        return str(ground.get("height_axis", "auto"))
    return "auto"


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

    loc = Locomotion(robot, load_surrogate(robot))
    recorded = {c.cycle: c for c in session.cycles}
    book = CycleBook(loc, _prediction(session, loc, gait, cycles), clock.host_ns_or_none,
                     lambda s, e: float("nan"))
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


def _prediction(session: Session, loc: Locomotion, gait: GaitCommand, cycles: int
                ) -> OpenLoopPrediction:
    """The open-loop prediction of the run's schedule: its gait, and the gaits a controller
    sent during the run from the cycle each took effect in."""
    pred = OpenLoopPrediction(loc, gait, cycles)
    for c in session.of(ev.Command):
        if c.name == "SET_NEXT_GAIT":
            args = dict(c.args)
            pred.set_gait(int(args.pop("from_cycle")), GaitCommand.from_dict(
                {k: v for k, v in args.items() if k != "controller"}))
    return pred


@dataclass(frozen=True)
class SessionTraces:
    """A session over time, for its figure: times in s from the first cycle's start."""

    t_s: np.ndarray                 # the fitted frames
    a_left: np.ndarray
    a_right: np.ndarray
    sigma_a_left: np.ndarray
    sigma_a_right: np.ndarray
    measured_mm: np.ndarray         # the left foot's displacement since the first cycle began
    sigma_measured_mm: np.ndarray   # its 1-sigma (the foot's, from the fit, at both ends)
    #: the quasi-static model along the measured A(t), accumulated over the frames
    from_measured_a_mm: np.ndarray
    #: the model from the commanded gait (the schedule's SMA response), at its own knots
    command_t_s: np.ndarray
    from_command_mm: np.ndarray
    cycle_bounds_s: list[tuple[float, float]]
    duty_t_s: np.ndarray
    duty_left: np.ndarray
    duty_right: np.ndarray
    twin_t_s: np.ndarray
    twin_mm: np.ndarray


def session_traces(session: Session, robot: RobotParams, frames: list[ev.Frame],
                   cycles: list[ev.CycleSummary]) -> SessionTraces | None:
    """The measured displacement over time beside both predictions (the paper's Fig. 9),
    from the first cycle's start to the last cycle's end; None without a placed cycle."""
    meta = session.metadata.get("session", {})
    placed = [c for c in cycles if c.end_ns > c.start_ns]
    ok = [f for f in frames if f.fit_ok]
    if "gait_json" not in meta or not placed or len(ok) < 2:
        return None
    t0, t1 = placed[0].start_ns, placed[-1].end_ns
    t_all = np.array([f.t_ns for f in ok], dtype=np.int64)
    inside = (t_all >= t0) & (t_all <= t1)
    if inside.sum() < 2:
        return None
    # and the fitted frame on each side, so that the curves reach the bounds as the cycles'
    # own interpolation does
    idx = np.flatnonzero(inside)
    inside[max(idx[0] - 1, 0)] = inside[min(idx[-1] + 1, inside.size - 1)] = True
    sel = [f for f, keep in zip(ok, inside, strict=True) if keep]
    t = (t_all[inside] - t0) / 1e9
    al = np.array([f.a_left for f in sel])
    ar = np.array([f.a_right for f in sel])
    rel_all = (t_all - t0) / 1e9
    x_all = np.array([f.foot_x_mm for f in ok])
    x0 = float(np.interp(0.0, rel_all, x_all))  # the foot at the first cycle's start
    sx = np.array([f.sigma_foot_x_mm for f in sel])
    sx0 = float(sx[0])
    loc = Locomotion(robot, load_surrogate(robot))
    a_all = np.array([(f.a_left, f.a_right) for f in ok])
    # the model along the measured A(t): from the first cycle's start to the first frame in
    # it, then frame to frame
    lead = float(displacement_between(loc, rel_all, a_all[:, 0], a_all[:, 1],
                                      np.array([0.0, t[0]]))[0])
    from_a = lead + np.concatenate([[0.0], np.cumsum(displacement_between(loc, t, al, ar, t))])
    gait = GaitCommand.from_dict(json.loads(meta["gait_json"]))
    pred = _prediction(session, loc, gait, int(meta.get("cycles", 1)))
    gaits = pred.gaits[:len(placed)]
    ca = commanded_actuation(gaits, len(gaits), robot, pred.duty_cap).gait
    cmd = displacement_between(loc, ca.t_s, ca.a_left, ca.a_right, ca.t_s)
    tel = session.of(ev.Telemetry)
    twin = session.of(ev.TwinState)
    xw = np.array([e.foot_x_mm for e in twin])
    tw = np.array([(e.t_ns - t0) / 1e9 for e in twin])
    if twin:
        xw = xw - float(np.interp(0.0, tw, xw))
    return SessionTraces(
        t, al, ar, np.array([f.sigma_a_left for f in sel]),
        np.array([f.sigma_a_right for f in sel]),
        np.array([f.foot_x_mm for f in sel]) - x0, np.sqrt(sx ** 2 + sx0 ** 2), from_a,
        ca.t_s, np.concatenate([[0.0], np.cumsum(cmd)]),
        [((c.start_ns - t0) / 1e9, (c.end_ns - t0) / 1e9) for c in placed],
        np.array([(e.t_ns - t0) / 1e9 for e in tel]),
        np.array([e.duty_left for e in tel], float), np.array([e.duty_right for e in tel], float),
        tw, xw)


def replay(path: str | Path, sinks: Sequence[ev.Sink] = (), retrack: bool = False,
           refit: bool = False, robot: RobotParams | None = None,
           spec: MarkerSpec | None = None, progress: Progress = SILENT,
           traces: bool = False) -> ReplayResult:
    """Read the session at `path` and emit its events to `sinks` (closed at the end); with
    `retrack` or `refit`, with new fits and the cycles recomputed; with `traces`, the
    session over time beside both predictions (`SessionTraces`, for the figure)."""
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
    over_time = session_traces(session, params, frames, cycles) if traces and \
        params is not None else None
    span = (frames[-1].t_ns - frames[0].t_ns) / 1e9 if len(frames) > 1 else 0.0
    return ReplayResult(session.path, session.complete, session.problem,
                        end.get("exit_status", "unknown (the file has no end record)"),
                        end.get("message", ""), meta.get("rig") == "simulated", cycles,
                        recomputed, len(frames), int(sum(f.dropped_before for f in frames)),
                        int(sum(not f.fit_ok for f in frames)), span,
                        time.monotonic() - wall0, body, list(frames),
                        session.of(ev.Telemetry), session.of(ev.TwinState), session.damaged,
                        over_time, session.of(ev.ControlStep))
