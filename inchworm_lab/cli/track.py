"""`inchworm-lab track`: markers, A(t) and displacement per cycle over a recorded video."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..board.edges import read_rising_edges_us
from ..camera.calibration import CameraCalibration
from ..camera.ground import HEIGHT_AXES
from ..camera.markers import MarkerSpec, areas_for_radius
from ..camera.sources import open_source
from ..camera.track import MAX_UNFITTED_SHARE
from ..errors import UsageError
from ..session.csvfile import write_frames_csv
from ..session.writer import SessionWriter
from ..studies.track_video import require_plane, track_video
from ._common import add_output, add_robot, robot
from ._types import existing_file, float_in, int_in, output_file, refuse_existing
from .markers import add_body_markers, add_subpixel

#: the exit status of a track that finished but could not fit more than --max-unfitted of
#: its frames (2 is a bad input, 1 a bug)
EXIT_UNFITTED = 3


def led_disc(text: str) -> tuple[float, float, float]:
    try:
        x, y, r = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--leds takes X,Y,R in px, got {text!r}") from None
    if not (x >= 0 and y >= 0 and 0 < r < 1e4):
        raise argparse.ArgumentTypeError(f"{text}: x, y must be >= 0 and the radius > 0 px")
    return x, y, r


def camera_calibration_file(text: str) -> Path:
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"camera calibration not found: {text}")
    return Path(text)


def add_ground(p) -> None:
    """--height-axis and --max-unfitted, as track and run take them."""
    p.add_argument("--height-axis", choices=HEIGHT_AXES, default="auto",
                   help="which way the camera calibration's plane mapping points away from "
                        "the ground: auto (default: from the first clearly bent frames, the "
                        "body bending away from the ground), up (its y axis as it is) or "
                        "down (flipped)")
    p.add_argument("--max-unfitted", type=float_in(0.0, 100.0), default=100 * MAX_UNFITTED_SHARE,
                   metavar="PERCENT",
                   help="more than this share of the frames not fitted is an error: a warning, "
                        "`too_many_unfitted` in the JSON, a non-zero exit status (default "
                        f"{100 * MAX_UNFITTED_SHARE:g}; 100 to go on regardless)")


def register(sub) -> None:
    p = sub.add_parser("track", help="track markers and fit A(t) over a video",
                       description="Track the body markers through a video or image folder, "
                                   "fit the shape A(t) and the pose per frame, and report the "
                                   "left-foot displacement per LED-marked gait cycle. Exit "
                                   "status 3: tracked, but more than --max-unfitted of the "
                                   "frames could not be fitted.")
    p.add_argument("video", help="video file, image folder or camera index")
    p.add_argument("--camera-calibration", type=camera_calibration_file, default=None,
                   metavar="TOML",
                   help="camera calibration with a plane mapping (default: camera.toml in "
                        "the image folder)")
    p.add_argument("--fps", type=float_in(0.0, 10_000.0, lo_open=True), default=None,
                   help="frame rate of an image folder")
    add_body_markers(p)
    p.add_argument("--min-area", type=int_in(1, 10**7), default=None,
                   help="smallest marker blob, px (default: from the robot calibration's "
                        "marker_diameter_mm and the camera's plane scale)")
    p.add_argument("--max-area", type=int_in(1, 10**7), default=None,
                   help="largest marker blob, px (default: from the marker size, as "
                        "--min-area)")
    add_subpixel(p)
    p.add_argument("--leds", nargs="*", type=led_disc, default=None, metavar="X,Y,R",
                   help="sync LED discs in px, left then right; without discs: the video "
                        "has no LEDs; default: found in the first 600 frames (fixed round "
                        "discs that switch on and off as a whole)")
    p.add_argument("--csv", type=output_file, default=None, help="per-frame fits as CSV")
    p.add_argument("--session", type=output_file, default=None, metavar="MCAP",
                   help="also write the tracked video as a session file (the frames, markers "
                        "and fits a live run records), for `replay` and Foxglove")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the session file --session names when it exists")
    add_ground(p)
    p.add_argument("--board-edges", type=existing_file, default=None, metavar="JSON",
                   help="the board's LED edges (`board run-gait --edges`, or a JSON list of "
                        "the left LED's rising edges in board µs) to map video time to "
                        "board time")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    params = robot(args)  # every input is read before the first frame
    if args.camera_calibration is None and not Path(args.video).is_dir():
        raise UsageError(f"{args.video}: give --camera-calibration (only an image folder "
                         "written by synth carries its own camera.toml)")
    cal_path = args.camera_calibration or (Path(args.video) / "camera.toml")
    cal = require_plane(CameraCalibration.from_toml(cal_path), str(cal_path))
    edges = read_rising_edges_us(args.board_edges) if args.board_edges else None
    scale = cal.mm_per_px()
    assert scale is not None  # require_plane
    lo, hi = areas_for_radius(0.5 * params.marker_diameter_mm / scale)
    spec = MarkerSpec.parse(args.color, count=args.markers,
                            min_area_px=args.min_area or lo, max_area_px=args.max_area or hi,
                            subpixel=args.subpixel, blur_px=args.blur)
    refuse_existing(args.session, args.overwrite, "--session")
    sinks = [SessionWriter(args.session)] if args.session else []
    with open_source(args.video, fps=args.fps, grey=spec.brightness is not None) as src:
        r = track_video(src, params, cal, spec, args.markers,
                        None if args.leds is None else tuple(args.leds), edges,
                        out.progress, sinks, args.height_axis, args.max_unfitted / 100)
    if args.csv:
        write_frames_csv(r.frame_events, args.csv)
    text = (f"{r.frames} frames at {r.fps_processed:.1f} fps, {r.markers_missing} "
            f"marker-frames missing, {r.fits_failed} fits failed (marker blobs of "
            f"{spec.min_area_px}-{spec.max_area_px} px)\n"
            "displacement per cycle: "
            + (", ".join(f"{v:.3f} mm" for v in r.displacement_per_cycle_mm) or "-")
            + (f" (cycles bounded by {r.cycles[0].bounded_by})" if r.cycles else ""))
    if r.leds["source"] == "found":
        text += "\nsync LEDs found at " + ", ".join(
            f"({x:.1f}, {y:.1f}) r {rad:.1f} px" for x, y, rad in r.leds["discs_px"])
    elif r.leds["source"] == "none" and args.leds is None:
        text += f"\nsync LEDs not found: {r.leds['finding']}"
    partial = [c for c in r.cycles if not c.complete]
    if partial:
        text += "\n" + "; ".join(f"partial cycle from {c.start_s:.2f} s: {c.displacement_mm:.3f} "
                                 f"mm over {c.end_s - c.start_s:.2f} s" for c in partial)
    if r.unusable_frames:
        text += "\nframes not used: " + "; ".join(str(u) for u in r.unusable_frames)
    if r.ground.get("decided"):
        text += f"\nground: {r.ground['summary']}"
    out.emit(r, text)
    for w in r.warnings:
        print(f"inchworm-lab track: warning: {w}", file=sys.stderr)
    return EXIT_UNFITTED if r.too_many_unfitted else 0
