"""Track a recorded video (or image folder) offline: markers, A(t) and pose per frame, LED
edges, per-cycle displacement, dropped and duplicated frames, and the video-to-board clock."""

from __future__ import annotations

import itertools
import json
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from .. import __version__
from .. import events as ev
from ..camera.calibration import CalibrationError, CameraCalibration
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline
from ..camera.sources import FrameSource, SourceError
from ..camera.sync import LED_SEARCH_FRAMES, find_led_discs, frame_timing
from ..camera.track import (
    MAX_UNFITTED_SHARE,
    Cycle,
    FrameResult,
    TrackConfig,
    UnusedKind,
    cycle_starts_from_a,
    cycle_table,
    group_unused,
    led_edges,
    unfitted_problem,
)
from ..clocks import TimeMap, match_edges
from ..errors import InchwormError
from ..jsonable import jsonable, no_json
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter, marker_fractions
from ..progress import SILENT, Progress
from ..store import load_surrogate, note_if_compiling


class TrackError(InchwormError):
    """A video in which the markers could not be tracked at all."""


@dataclass(frozen=True)
class TrackResult:
    frames: int
    fps_processed: float
    markers_missing: int
    fits_failed: int
    displacement_per_cycle_mm: list[float]
    a_left: dict
    a_right: dict
    led_edges_s: list[float]
    foot_x_mm: dict
    dropped_frames: int
    duplicated_frames: list[int]
    video_to_board_time: TimeMap | None
    #: the blob areas (px) accepted as markers, smallest and largest
    marker_area_px: list[int]
    #: every cycle the video bounds (LED edges, else where the left side's A rises), the
    #: last one flagged incomplete when the video ends short of a period
    cycles: list[Cycle]
    #: why frames could not be used, grouped by kind (a fit's reason or a tracking note),
    #: most frames first
    unusable_frames: list[UnusedKind]
    #: the sync LED discs used: how they were known ("given", "found" or "none"), the discs
    #: (x, y, r) px, left then right, and the search's finding
    leds: dict
    #: which side of the locomotion plane is up and how that was decided (camera/ground.py)
    ground: dict
    #: the share of the frames not fitted, the most allowed, and whether it is exceeded
    unfitted_share: float
    max_unfitted_share: float
    too_many_unfitted: bool
    #: what the numbers above do not say by themselves (too many frames not fitted)
    warnings: list[str]
    rows: list[FrameResult] = no_json()
    #: the frames as the pipeline made them (`session.csvfile.write_frames_csv`)
    frame_events: list[ev.Frame] = no_json()


def _summary(v: np.ndarray) -> dict:
    ok = np.isfinite(v)
    if not ok.any():
        return {"mean": None, "min": None, "max": None}
    return {"mean": float(v[ok].mean()), "min": float(v[ok].min()), "max": float(v[ok].max())}


def require_plane(cal: CameraCalibration, where: str) -> CameraCalibration:
    if cal.plane_homography is None:
        raise CalibrationError(f"{where}: no locomotion-plane mapping; recalibrate the camera "
                               "with --plane-view")
    return cal


def track_video(source: FrameSource, params: RobotParams, camera: CameraCalibration,
                spec: MarkerSpec, n_markers: int = 7, leds_px: tuple | None = None,
                board_rising_edges_us: list[int] | None = None,
                progress: Progress = SILENT, sinks: Sequence[ev.Sink] = (),
                height_axis: str = "auto", max_unfitted_share: float = MAX_UNFITTED_SHARE
                ) -> TrackResult:
    """Track every frame of `source`; `leds_px` are the sync LED discs (x, y, r) px, left
    then right: () for none, None to find them (camera.sync.find_led_discs over the first
    LED_SEARCH_FRAMES frames of a file or folder, whose `frames()` restarts; not on a live
    source, which has no frame count);
    `board_rising_edges_us` the board's left-LED rising edges, to map video time to board
    time; `sinks` receive the run's events as a live run emits them (a SessionWriter makes the
    tracked video a session file that `replay` opens), and are closed at the end."""
    if n_markers < 3:
        raise SourceError(f"the fit needs at least 3 markers, got {n_markers}")
    require_plane(camera, source.name)
    leds = _leds(source, leds_px, progress)
    leds_px = tuple(leds["discs_px"])
    note_if_compiling(progress)
    fitter = ShapeFitter(load_surrogate(params, progress=progress),
                         marker_fractions(params, n_markers))
    fitter.prepare(progress)
    pipe = FramePipeline(fitter, camera, TrackConfig(spec, n_markers=n_markers,
                                                     leds_px=tuple(leds_px),
                                                     height_axis=height_axis),
                         encode=bool(sinks))
    rows: list[FrameResult] = []
    events: list[ev.Frame] = []
    duplicated: list[int] = []
    prev = None
    t0 = time.perf_counter()
    task = progress.task("tracking", source.frame_count, "frames")
    status, message = "ok", ""

    def take(steps) -> None:
        for step in steps:
            _emit(sinks, step.event)
            rows.append(step.row)
            events.append(step.event)

    seen = 0
    try:
        _emit(sinks, ev.SessionStart(time.time_ns(), _metadata(source, params, camera, spec,
                                                               n_markers, leds_px)))
        for frame in source.frames():
            img = frame.image
            if prev is not None and np.array_equal(img, prev):
                duplicated.append(seen)
            prev = img
            seen += 1
            take(pipe.process(frame))
            task.advance()
        take(pipe.flush())
    except BaseException as exc:
        status, message = "error", " ".join(str(exc).split())
        take(pipe.release())  # what was held back still goes to the session file
        raise
    finally:
        task.close()
        try:
            ground = json.dumps(jsonable(pipe.ground_record()))
            _emit(sinks, ev.SessionStop(time.time_ns(), status, message,
                                        {"ground_json": ground}))
        finally:
            for s in sinks:
                s.close()
    elapsed = time.perf_counter() - t0
    if not rows:
        raise SourceError(f"{source.name}: no frames")
    if not any(r.fit.ok for r in rows):
        notes = Counter(n for r in rows for n in r.notes)
        why = notes.most_common(1)[0][0] if notes else str(group_unused(
            [r.fit.reason for r in rows])[0])
        raise TrackError(f"{source.name}: no frame could be fitted ({len(rows)} frames); most "
                         f"often: {why} (check --markers, --color and the marker sizes)")
    t = np.array([r.t_s for r in rows])
    foot = np.array([r.fit.pose[0] if r.fit.ok else np.nan for r in rows])
    edges = led_edges(t, np.array([r.led_level[0] for r in rows]), 128.0) if leds_px else []
    rising = [e[0] for e in edges if e[1] == 1]
    if rising:
        cycles = cycle_table(t, foot, rising, "leds")
    else:  # no LED edges: where the left side's fitted A rises
        a_left = np.array([r.fit.a_left if r.fit.ok else np.nan for r in rows])
        cycles = cycle_table(t, foot, cycle_starts_from_a(t, a_left), "A(t)")
    unusable = group_unused([(r.notes[0] if r.notes else r.fit.reason) for r in rows
                             if not r.fit.ok])
    failed = int(sum(not r.fit.ok for r in rows))
    problem = unfitted_problem(failed, len(rows), max_unfitted_share, unusable)
    timing = frame_timing(t)
    sync = None
    if board_rising_edges_us is not None:
        sync = match_edges(rising, np.asarray(board_rising_edges_us, float) / 1e6)
    return TrackResult(
        len(rows), len(rows) / elapsed, int(sum(r.missing.sum() for r in rows)), failed,
        [c.displacement_mm for c in cycles if c.complete],
        _summary(np.array([r.fit.a_left for r in rows])),
        _summary(np.array([r.fit.a_right for r in rows])), rising,
        {"first": float(foot[0]), "last": float(foot[-1])}, timing.dropped,
        sorted(set(duplicated) | set(timing.duplicated)), sync,
        [spec.min_area_px, spec.max_area_px], cycles, unusable, leds,
        pipe.ground_record(), failed / len(rows), max_unfitted_share,
        problem is not None, [problem] if problem else [], rows, events)


def _emit(sinks: Sequence[ev.Sink], e: ev.Event) -> None:
    for s in sinks:
        s.handle(e)


def _metadata(source: FrameSource, params: RobotParams, camera: CameraCalibration,
              spec: MarkerSpec, n_markers: int, leds_px: tuple) -> dict[str, str]:
    """What a session file records of an offline tracking (as a live run's, less the board)."""
    return {"software": f"inchworm-lab {__version__}", "rig": "video",
            "source": source.name, "origin": "inchworm-lab track",
            "robot_calibration_toml": params.to_toml_text(),
            "camera_calibration_json": json.dumps(jsonable(camera.as_dict())),
            "markers": str(n_markers), "marker_spec_json": json.dumps(jsonable(asdict(spec))),
            "leds_px_json": json.dumps(jsonable(list(leds_px)))}


def _leds(source: FrameSource, leds_px: tuple | None, progress: Progress) -> dict:
    """The LED discs given, or found in the video's first frames (left to right in the image:
    the left side's LED is the first, as the rig and synth place them)."""
    if leds_px is not None:
        return {"source": "given" if leds_px else "none", "discs_px": [list(d) for d in leds_px],
                "finding": "given as --leds" if leds_px else "no LEDs (--leds without discs)"}
    if source.frame_count is None:  # a live camera: its frames do not come again
        why = ("not searched on a live source (the search reads the first frames twice); give "
               "them as --leds")
        progress.note(f"sync LEDs {why}")
        return {"source": "none", "discs_px": [], "finding": why}
    n = min(source.frame_count, LED_SEARCH_FRAMES)
    task = progress.task("finding the sync LEDs", 2 * n, "frames")

    def frames():
        for f in itertools.islice(source.frames(), n):
            task.advance()
            yield f.image

    try:
        found = find_led_discs(frames)
    finally:
        task.close()
    if not found.discs_px:
        progress.note(f"sync LEDs not found: {found.reason}")
    return {"source": "found" if found.discs_px else "none",
            "discs_px": [list(d) for d in found.discs_px], "finding": found.reason}
