"""The inchworm-lab command line: `inchworm-lab COMMAND --help` explains each command."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .model.gait import GaitError, Trapezoid
from .model.params import ParameterError, RobotParams, load_params
from .model.shape import InfeasibleActuation

log = logging.getLogger("inchworm_lab")

CM_TO_MM = 10.0


class CliError(Exception):
    """A user error: printed without a traceback, exit status 2."""


# -- helpers -----------------------------------------------------------------------------------
def _add_subpixel(p) -> None:
    p.add_argument("--subpixel", choices=("centroid", "refine", "fit"), default="fit",
                   help="how a marker's centre is measured: fit (default) fits a uniform disc "
                        "over its surround, at the noise limit where markers are round dots "
                        "with a ring of uniform surround >= 1.5 px wide; refine re-centres "
                        "the background-subtracted intensity; centroid is the fastest")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", metavar="FILE", type=Path, default=None,
                   help="robot parameter TOML (default: the paper's robot, "
                        "calibration/paper-robot.toml)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON only")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")


def _add_gait(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("gait (the paper's asymmetric trapezoid, Fig. 6b)")
    d = Trapezoid()
    g.add_argument("--actuation-time", type=float, default=d.actuation_time_s, metavar="S",
                   help=f"seconds each SMA is on (default {d.actuation_time_s})")
    g.add_argument("--rise-time", type=float, default=d.rise_time_s, metavar="S",
                   help=f"ramp-on time (default {d.rise_time_s})")
    g.add_argument("--phase-shift", type=float, default=d.phase_shift_s, metavar="S",
                   help=f"delay of the second side (default {d.phase_shift_s})")
    g.add_argument("--period", type=float, default=d.period_s, metavar="S",
                   help=f"gait period (default {d.period_s})")
    g.add_argument("--amplitude", type=float, default=None, metavar="A",
                   help="actuation amplitude A, in the paper's units (default: the "
                        "calibration's a_max_cm, 0.75 for the paper's robot)")
    g.add_argument("--fall-time", type=float, default=d.fall_time_s, metavar="S",
                   help="deactivation time; 0 is the paper's step (default 0)")
    g.add_argument("--direction", choices=("forward", "reverse"), default="forward",
                   help="forward leads with the left SMA; reverse swaps the phase order")


def _gait(args, params: RobotParams):
    amp = params.a_max_cm if args.amplitude is None else args.amplitude
    return Trapezoid(args.actuation_time, args.rise_time, args.phase_shift, args.period, amp,
                     args.fall_time, 1 if args.direction == "forward" else -1)


def _emit(args, data: dict, text: str) -> None:
    if args.json:
        print(json.dumps(data, indent=2, default=_json_default))
    else:
        print(text)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _params(args) -> RobotParams:
    return load_params(args.calibration)


# -- shape -------------------------------------------------------------------------------------
def cmd_shape(args) -> int:
    from .model.contact import find_contacts, friction
    from .model.shape import ShapeModel

    params = _params(args)
    model = ShapeModel.of(params)
    al, ar = args.a_left, args.a_right
    d = float(model.delta_lambda(al, ar))
    com = float(model.com_x(al, ar, d))
    s_end = params.sigma_min_cm + d
    con = find_contacts(model, al, ar, d, params.f_gnd_cm)
    fr = friction(params, model, al, ar, d)
    segs = con.segments(0)
    out_segs = []
    for i, (a, b) in enumerate(segs):
        if i == 0:
            low, length = bool(fr.left_low[0]), float(fr.left_len_cm[0])
            where = "left foot" if len(segs) > 1 else "whole body"
        elif i == len(segs) - 1:
            low, length, where = bool(fr.right_low[0]), float(fr.right_len_cm[0]), "right foot"
        else:
            low, length, where = False, b - a, "interior"
        out_segs.append({
            "start_mm": a * CM_TO_MM, "end_mm": b * CM_TO_MM, "where": where,
            "length_used_mm": length * CM_TO_MM,
            "friction": "low" if low else "high",
            "mu_g_per_cm_s": params.mu_low_g_per_cm_s if low else params.mu_high_g_per_cm_s,
        })
    sig = np.linspace(0.0, s_end, args.points)
    height = model.height(sig, al, ar, d)
    bound = float(model.boundary_scale(al, ar)[0]) if (al or ar) else math.inf
    data = {
        "a_left": al, "a_right": ar,
        "delta_lambda_mm": d * CM_TO_MM,
        "feet_distance_mm": s_end * CM_TO_MM,
        "com_x_mm": com * CM_TO_MM,
        "mass_g": params.mass_g,
        "feasible_scale": bound,
        "contact_segments": out_segs,
        "curve_mm": np.stack([sig, height], axis=1) * CM_TO_MM,
    }
    text = (f"A = ({al:g}, {ar:g}): feet distance {s_end * CM_TO_MM:.6f} mm "
            f"(delta-lambda {d * CM_TO_MM:.6f} mm), CoM_x {com * CM_TO_MM:.6f} mm\n"
            f"feasible up to {bound:.6g} x this actuation\n"
            + "\n".join(f"  contact {s['where']:>10}: {s['start_mm']:8.3f} - {s['end_mm']:8.3f} "
                        f"mm, friction {s['friction']}" for s in out_segs))
    _emit(args, data, text)
    return 0


# -- simulate ----------------------------------------------------------------------------------
def _surrogate_tol_cm(tol_mm: float) -> float:
    """Surrogate resolution from the requested displacement tolerance: 1/100 of it, on a
    decade grid (so caches are reused), within [1e-11, 1e-6] cm."""
    tol_cm = tol_mm / CM_TO_MM / 100.0
    return float(min(1e-6, max(1e-11, 10.0 ** math.floor(math.log10(tol_cm)))))


def cmd_simulate(args) -> int:
    from .model.locomotion import Locomotion, choose_solver
    from .model.surrogate import load_surrogate

    params = _params(args)
    if args.sensitivity:
        from .model.sensitivity import run_sensitivity
        return run_sensitivity(args, params, _gait(args, params).gait(), _emit)
    gait = _gait(args, params).gait()
    sur = load_surrogate(params, _surrogate_tol_cm(args.tol))
    loc = Locomotion(params, sur)
    qs = loc.quasi_static(gait, args.cycles, samples_per_leg=8 if args.plot else 0)
    choice = choose_solver(loc, gait, args.tol / CM_TO_MM, qs)
    solver = choice.solver if args.solver == "auto" else args.solver
    if solver == "quasi-static":
        res = qs
    else:
        res = loc.dynamic(gait, args.cycles, rtol=args.rtol)
    per_cycle_mm = [v * CM_TO_MM for v in res.displacement_per_cycle_cm]
    data = {
        "solver": res.solver,
        "solver_requested": args.solver,
        "solver_reason": choice.reason,
        "time_constant_s": choice.time_constant_s,
        "displacement_per_cycle_mm": per_cycle_mm,
        "displacement_per_cycle_body_lengths": [v / (params.length_cm * CM_TO_MM)
                                                for v in per_cycle_mm],
        "quasi_static_displacement_per_cycle_mm": qs.displacement_per_cycle_cm[0] * CM_TO_MM,
        "estimated_error_mm": res.estimated_error_cm * CM_TO_MM,
        "surrogate_tol_mm": sur.tol_cm * CM_TO_MM,
        "surrogate_max_error_mm": sur.max_error_cm * CM_TO_MM,
        "gait": vars(_gait(args, params)),
        "cycles": args.cycles,
        "calibration": params.as_dict(),
    }
    if args.plot:
        _plot_simulation(res, args.plot, params)
        data["plot"] = str(args.plot)
    text = (f"solver: {res.solver} ({'auto: ' if args.solver == 'auto' else ''}"
            f"{choice.reason})\n"
            f"displacement per cycle: "
            + ", ".join(f"{v:.6f} mm" for v in per_cycle_mm)
            + f"  ({per_cycle_mm[-1] / (params.length_cm * CM_TO_MM) * 100:.3f}% of the body "
              f"length)\nestimated error: {res.estimated_error_cm * CM_TO_MM:.2g} mm "
              f"(surrogate tolerance {sur.tol_cm * CM_TO_MM:.0e} mm)")
    _emit(args, data, text)
    return 0


def _plot_simulation(res, path: Path, params: RobotParams) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    ax1.plot(res.t_s, res.a_left, color="tab:red", label="$A^L$")
    ax1.plot(res.t_s, res.a_right, color="tab:blue", label="$A^R$")
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right")
    ax1.set_title(f"{res.solver} simulation, {np.mean(res.displacement_per_cycle_cm) * 10:.2f}"
                  f" mm per cycle")
    ax2.plot(res.t_s, res.foot_x_cm * CM_TO_MM, color="k")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("left foot x (mm)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# -- board -------------------------------------------------------------------------------------
def cmd_board(args) -> int:
    from .board.driver import Board, BoardError, GaitCommand

    params = _params(args)
    try:
        with Board.open(args.port, timeout_s=args.timeout) as board:
            if args.action == "info":
                data = dict(board.info)
                text = "\n".join(f"{k}: {v}" for k, v in data.items())
            elif args.action == "ping":
                rtt = [board.ping() for _ in range(args.count)]
                data = {"port": args.port, "rtt_ms": [r * 1e3 for r in rtt]}
                text = (f"{args.port}: {len(rtt)} pings, round trip min "
                        f"{min(rtt) * 1e3:.2f} / median {np.median(rtt) * 1e3:.2f} / max "
                        f"{max(rtt) * 1e3:.2f} ms")
            elif args.action == "status":
                data = board.status()
                text = "\n".join(f"{k}: {v}" for k, v in data.items())
            elif args.action == "stop":
                board.stop()
                data = {"port": args.port, "stopped": True}
                text = f"{args.port}: outputs off"
            else:  # run-gait
                # the board is driven in PWM duty; --amplitude (model units) does not apply
                gait = GaitCommand.from_trapezoid(_gait(args, params), args.duty)
                from .progress import Progress
                bar = Progress(args.cycles, "gait cycles", enabled=not (args.quiet or args.json))
                board.set_gait(gait)
                board.start(args.cycles)
                done = 0
                deadline = args.cycles * gait.period_ms / 1000 + 5
                t0 = time.monotonic()
                while True:
                    st = board.status()
                    if st["cycle"] > done:
                        bar.advance(st["cycle"] - done)
                        done = st["cycle"]
                    if st["state"] != "running":
                        break
                    if time.monotonic() - t0 > deadline:
                        raise BoardError(f"{args.port}: gait did not finish in {deadline:g} s")
                    time.sleep(0.05)
                if st["fault_flags"]:
                    raise BoardError(f"{args.port}: board faulted: {', '.join(st['faults'])}")
                data = {"port": args.port, "gait": vars(gait), "status": st,
                        "telemetry_samples": len(board.telemetry),
                        "led_edges": len(board.led_edges)}
                text = (f"{args.port}: {st['cycle']} cycles done, {len(board.telemetry)} "
                        f"telemetry samples, {len(board.led_edges)} LED edges")
    except BoardError as exc:
        raise CliError(str(exc)) from None
    _emit(args, data, text)
    return 0


# -- calibrate-camera --------------------------------------------------------------------------
def cmd_calibrate_camera(args) -> int:
    from .camera.calibration import CalibrationError, calibrate
    from .progress import Progress

    try:
        cols, rows = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        raise CliError(f"--board must look like 6x9 (inner corners), got {args.board!r}") from None
    bar = Progress(len(args.images), "views", enabled=not (args.quiet or args.json))
    try:
        cal = calibrate(args.images, (cols, rows), args.square_mm, args.plane_view, bar)
    except CalibrationError as exc:
        raise CliError(str(exc)) from None
    cal.to_toml(args.output)
    data = cal.as_dict()
    data["output"] = str(args.output)
    scale = cal.mm_per_px()
    text = (f"{'PASSED' if cal.passed else 'FAILED'}: reprojection RMS {cal.rms_px:.4f} px over "
            f"{len(cal.views_used)} views ({len(cal.views_rejected)} rejected)\n"
            f"fx {cal.camera_matrix[0, 0]:.2f} fy {cal.camera_matrix[1, 1]:.2f} "
            f"cx {cal.camera_matrix[0, 2]:.2f} cy {cal.camera_matrix[1, 2]:.2f} px\n"
            + (f"locomotion plane: {scale:.5f} mm/px at the image centre\n" if scale else
               "locomotion plane scale unknown (no --plane-view)\n")
            + "".join(f"  rejected {k}: {v}\n" for k, v in cal.views_rejected.items())
            + f"written to {args.output}")
    _emit(args, data, text)
    return 0 if cal.passed else 1


# -- markers -----------------------------------------------------------------------------------
def cmd_markers(args) -> int:
    import cv2

    from .camera.markers import MarkerSpec, detect, draw_overlay

    spec = MarkerSpec.parse(args.color, count=args.count, min_area_px=args.min_area,
                            max_area_px=args.max_area, subpixel=args.subpixel)
    if args.overlay:
        args.overlay.mkdir(parents=True, exist_ok=True)
    data, lines, status = {}, [], 0
    for path in args.images:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        name = Path(path).name
        if image is None:
            data[name] = {"error": "not a readable image", "markers_px": [], "rejected": []}
            lines.append(f"{name}: not a readable image")
            status = 1
            continue
        det = detect(image, spec)
        entry = {"markers_px": det.centres_px.round(3).tolist(), "count": det.count,
                 "area_px": det.areas_px.tolist(), "rejected": det.rejected}
        if args.count is not None and det.count != args.count:
            entry["warning"] = f"expected {args.count} markers, found {det.count}"
            status = 1
        if args.overlay:
            out = args.overlay / (Path(path).stem + "-markers.png")
            cv2.imwrite(str(out), draw_overlay(image, det))
            entry["overlay"] = str(out)
        data[name] = entry
        lines.append(f"{name}: {det.count} markers"
                     + (f" ({entry['warning']})" if "warning" in entry else "")
                     + "".join(f"\n  ({x:.2f}, {y:.2f}) px" for x, y in det.centres_px)
                     + "".join(f"\n  rejected at ({r['centre_px'][0]:.1f}, "
                               f"{r['centre_px'][1]:.1f}): {r['reason']}" for r in det.rejected))
    _emit(args, data, "\n".join(lines))
    return status


# -- synth / track -------------------------------------------------------------------------------
def cmd_synth(args) -> int:
    from .camera.scene import SceneStyle, synthesize
    from .model.locomotion import Locomotion
    from .model.surrogate import load_surrogate
    from .progress import Progress

    params = _params(args)
    gait = _gait(args, params).gait()
    n = int(round(args.cycles * gait.period_s * args.fps)) + 1
    bar = Progress(n, "frames", enabled=not (args.quiet or args.json))
    style = SceneStyle(noise=args.noise, blur_px=args.blur, tether_x_mm=args.tether_x)
    truth = synthesize(args.out, Locomotion(params, load_surrogate(params)), gait, args.cycles,
                       args.fps, style=style, seed=args.seed, progress=bar, sma=args.sma)
    data = {"out": str(args.out), "frames": n, "fps": args.fps,
            "displacement_per_cycle_mm": truth["displacement_per_cycle_mm"],
            "leds_px": truth["leds_px"], "camera_calibration": str(args.out / "camera.toml")}
    _emit(args, data, f"{n} frames written to {args.out} (truth.json, camera.toml beside them)")
    return 0


def cmd_track(args) -> int:
    from .camera.calibration import CalibrationError, CameraCalibration
    from .camera.markers import MarkerSpec
    from .camera.sources import SourceError, count_frames, frames
    from .camera.sync import frame_timing, match_edges
    from .camera.track import TrackConfig, Tracker, cycle_displacements, led_edges
    from .model.shape_fit import ShapeFitter
    from .model.surrogate import load_surrogate
    from .progress import Progress

    params = _params(args)
    cal_path = args.camera_calibration or (Path(args.video) / "camera.toml")
    try:
        cal = CameraCalibration.from_toml(cal_path)
    except CalibrationError as exc:
        raise CliError(f"{exc} (give --camera-calibration)") from None
    if cal.plane_homography is None:
        raise CliError(f"{cal_path}: no locomotion-plane mapping; recalibrate with --plane-view")
    leds = []
    for text in args.leds or []:
        try:
            x, y, r = (float(v) for v in text.split(","))
        except ValueError:
            raise CliError(f"--leds takes X,Y,R in px, got {text!r}") from None
        leds.append((x, y, r))
    spec = MarkerSpec.parse(args.color, count=args.markers, max_area_px=args.max_area,
                            subpixel=args.subpixel)
    tracker = Tracker(ShapeFitter(load_surrogate(params)), cal,
                      TrackConfig(spec, n_markers=args.markers, leds_px=tuple(leds)))
    rows, t0 = [], time.perf_counter()
    duplicated, prev = [], None
    try:
        total = count_frames(args.video)
        bar = Progress(total or 1, "frames", enabled=not (args.quiet or args.json) and total > 0)
        for t, img in frames(args.video, fps=args.fps):
            if prev is not None and np.array_equal(img, prev):
                duplicated.append(len(rows))
            prev = img
            rows.append(tracker.step(img, t))
            bar.advance()
    except SourceError as exc:
        raise CliError(str(exc)) from None
    elapsed = time.perf_counter() - t0
    if not rows:
        raise CliError(f"{args.video}: no frames")
    t = np.array([r.t_s for r in rows])
    al = np.array([r.fit.a_left for r in rows])
    ar = np.array([r.fit.a_right for r in rows])
    foot = np.array([r.fit.pose[0] if r.fit.ok else np.nan for r in rows])
    missing = int(sum(r.missing.sum() for r in rows))
    edges = led_edges(t, np.array([r.led_level[0] for r in rows]), 128.0) if leds else []
    per_cycle = cycle_displacements(t, foot, edges)
    timing = frame_timing(t)
    sync = None
    if args.board_edges:
        try:
            board_us = json.loads(Path(args.board_edges).read_text())
            tm = match_edges([e[0] for e in edges if e[1] == 1],
                             np.asarray(board_us, float) / 1e6)
        except (OSError, ValueError) as exc:
            raise CliError(f"{args.board_edges}: {exc}") from None
        sync = {"scale": tm.scale, "offset_s": tm.offset_s, "drift_ppm": tm.drift_ppm,
                "matched_edges": tm.matched, "residual_rms_s": tm.residual_rms_s}
    data = {
        "frames": len(rows), "fps_processed": len(rows) / elapsed,
        "markers_missing": missing, "fits_failed": int(sum(not r.fit.ok for r in rows)),
        "displacement_per_cycle_mm": per_cycle,
        "a_left": _summary(al), "a_right": _summary(ar),
        "led_edges_s": [e[0] for e in edges if e[1] == 1],
        "foot_x_mm": {"first": float(foot[0]), "last": float(foot[-1])},
        "dropped_frames": timing.dropped,
        "duplicated_frames": sorted(set(duplicated) | set(timing.duplicated)),
        "video_to_board_time": sync,
    }
    if args.csv:
        with open(args.csv, "w", encoding="utf-8") as fh:
            fh.write("t_s,a_left,a_right,foot_x_mm,residual_rms_mm,markers_seen,ok\n")
            for r in rows:
                fh.write(f"{r.t_s:.6f},{r.fit.a_left:.6f},{r.fit.a_right:.6f},{r.fit.pose[0]:.4f},"
                         f"{r.fit.residual_rms_mm:.4f},{r.fit.n_markers},{int(r.fit.ok)}\n")
    text = (f"{len(rows)} frames at {data['fps_processed']:.1f} fps, {missing} marker-frames "
            f"missing, {data['fits_failed']} fits failed\n"
            f"displacement per cycle: " + (", ".join(f"{v:.3f} mm" for v in per_cycle) or "-"))
    _emit(args, data, text)
    return 0


def _summary(v: np.ndarray) -> dict:
    ok = np.isfinite(v)
    if not ok.any():
        return {"mean": None, "min": None, "max": None}
    return {"mean": float(v[ok].mean()), "min": float(v[ok].min()), "max": float(v[ok].max())}


# -- bench -------------------------------------------------------------------------------------
def cmd_bench(args) -> int:
    if args.target == "track":
        from .bench_track import run_track_bench
        return run_track_bench(args, _emit)
    from .bench import run_model_bench
    return run_model_bench(args, _params(args), _emit)


# -- entry point -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="inchworm-lab",
        description="Run, film, model and replay SMA inchworm locomotion experiments. "
                    "All lengths printed in mm; the model's units are documented in "
                    "docs/model.md.")
    ap.add_argument("--version", action="version", version=f"inchworm-lab {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("shape", help="the body shape, feet offset, CoM and contacts at one A",
                       description="Solve the arclength constraint for actuation A = "
                                   "(A_L, A_R) (paper eqs. 1-6, 11, 12) and report the shape.")
    p.add_argument("--a-left", type=float, required=True, metavar="X",
                   help="left actuation amplitude A_L (paper units; 0.75 is the paper's max)")
    p.add_argument("--a-right", type=float, required=True, metavar="Y",
                   help="right actuation amplitude A_R")
    p.add_argument("--points", type=int, default=101, help="curve samples in the output")
    _add_common(p)
    p.set_defaults(func=cmd_shape)

    p = sub.add_parser("simulate", help="predict displacement per gait cycle",
                       description="Simulate the robot under a trapezoid gait with the "
                                   "shape-centric model (quasi-static line integral or "
                                   "body-frame dynamics).")
    _add_gait(p)
    p.add_argument("--cycles", type=int, default=3, help="gait cycles (default 3)")
    p.add_argument("--solver", choices=("auto", "quasi-static", "dynamic"), default="auto",
                   help="auto picks quasi-static only where inertia is negligible at --tol")
    p.add_argument("--tol", type=float, default=1e-6, metavar="MM",
                   help="requested displacement accuracy in mm (default 1e-6); sets the "
                        "surrogate resolution and the solver choice")
    p.add_argument("--rtol", type=float, default=1e-8, help="ODE relative tolerance")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="save A(t) and the left-foot position (like the paper's Fig. 9)")
    p.add_argument("--sensitivity", action="store_true",
                   help="displacement per cycle over a grid of the paper's unstated "
                        "parameters (f_GND, c_min, friction rule, mu units)")
    _add_common(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("board", help="talk to the SMA driver board (real or simulated)",
                       description="Drive the board over any pyserial URL: /dev/ttyACM0, "
                                   "COM5, or sim://[?options] for the built-in simulated "
                                   "board. The coils are switched off on every exit.")
    p.add_argument("action", choices=("info", "ping", "status", "run-gait", "stop"))
    p.add_argument("--port", default="sim://", metavar="URL",
                   help="serial port or URL (default sim://, the simulated board)")
    p.add_argument("--timeout", type=float, default=1.0, help="reply timeout in s")
    p.add_argument("--count", type=int, default=10, help="pings to send (ping)")
    p.add_argument("--cycles", type=int, default=1, help="gait cycles (run-gait)")
    p.add_argument("--duty", type=int, default=750, metavar="PERMILLE",
                   help="PWM duty at full actuation, 0-1000 (run-gait; default 750); the "
                        "board caps it at its duty limit (default 800)")
    _add_gait(p)
    _add_common(p)
    p.set_defaults(func=cmd_board)

    p = sub.add_parser("calibrate-camera", help="camera intrinsics from checkerboard views",
                       description="Calibrate the camera from checkerboard images (OpenCV), "
                                   "reject unreadable, board-less and outlier views, apply a "
                                   "quality gate (exit status 1 when it fails) and write TOML.")
    p.add_argument("images", nargs="+", help="checkerboard images")
    p.add_argument("--board", default="6x9", help="inner corners COLSxROWS (default 6x9)")
    p.add_argument("--square-mm", type=float, required=True, help="checker square size, mm")
    p.add_argument("--plane-view", default=None, metavar="IMAGE",
                   help="a view with the board lying in the locomotion plane: gives px -> mm")
    p.add_argument("--output", type=Path, default=Path("calibration/camera.toml"))
    _add_common(p)
    p.set_defaults(func=cmd_calibrate_camera)

    p = sub.add_parser("markers", help="detect markers on still images (tune colours)",
                       description="Detect markers on stills, to tune the colour settings on "
                                   "a lab's own images. Centres in px, OpenCV convention.")
    p.add_argument("images", nargs="+", help="image files")
    p.add_argument("--color", default="blue",
                   help="blue, green, yellow, red, bright:N (grey threshold) or "
                        "H,S,V-H,S,V (OpenCV HSV)")
    p.add_argument("--count", type=int, default=None, help="expected markers per image")
    p.add_argument("--min-area", type=int, default=6, help="smallest blob in px")
    p.add_argument("--max-area", type=int, default=5000, help="largest blob in px")
    _add_subpixel(p)
    p.add_argument("--overlay", type=Path, default=None, metavar="DIR",
                   help="write annotated images here")
    _add_common(p)
    p.set_defaults(func=cmd_markers)

    p = sub.add_parser("synth", help="render a simulated camera scene of the robot",
                       description="Render side-view frames of the simulated robot walking "
                                   "the gait (PNG folder), with truth.json and camera.toml.")
    p.add_argument("out", type=Path, help="output folder")
    _add_gait(p)
    p.add_argument("--cycles", type=int, default=1)
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--noise", type=float, default=2.0, help="8-bit noise sigma")
    p.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma, px")
    p.add_argument("--tether-x", type=float, default=None, metavar="MM",
                   help="draw a tether crossing the scene at this x (occludes markers)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sma", action="store_true",
                   help="shape follows the SMA thermal model's lagged actuation (as the real "
                        "coils do, paper Fig. 8) instead of the command")
    _add_common(p)
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("track", help="track markers and fit A(t) over a video",
                       description="Track the body markers through a video or image folder, "
                                   "fit the shape A(t) and the pose per frame, and report the "
                                   "left-foot displacement per LED-marked gait cycle.")
    p.add_argument("video", help="video file, image folder or camera index")
    p.add_argument("--camera-calibration", type=Path, default=None,
                   help="camera TOML with a plane mapping (default: camera.toml in the folder)")
    p.add_argument("--fps", type=float, default=None, help="frame rate of an image folder")
    p.add_argument("--markers", type=int, default=7, help="markers on the body")
    p.add_argument("--color", default="bright:160", help="marker colour (see markers --help)")
    p.add_argument("--max-area", type=int, default=400, help="largest marker blob, px")
    _add_subpixel(p)
    p.add_argument("--leds", nargs="*", default=None, metavar="X,Y,R",
                   help="sync LED discs in px, left then right")
    p.add_argument("--csv", type=Path, default=None, help="per-frame fits as CSV")
    p.add_argument("--board-edges", type=Path, default=None, metavar="JSON",
                   help="the board's left-LED rising edges (a JSON list of board µs) to map "
                        "video time to board time")
    _add_common(p)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("bench", help="speed against error benchmarks",
                       description="Benchmarks that print speed and error side by side. "
                                   "Run with OMP_NUM_THREADS=1 for one-core numbers.")
    p.add_argument("target", choices=("model", "track"), help="what to benchmark")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for CI)")
    _add_common(p)
    p.set_defaults(func=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ParameterError, GaitError, InfeasibleActuation, CliError, ValueError) as exc:
        print(f"inchworm-lab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
