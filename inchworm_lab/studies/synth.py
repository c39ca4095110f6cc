"""Render a simulated camera scene of the robot walking a gait to disk (PNG frames, lossless),
with its truth and the scene camera's exact calibration beside the frames."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..camera.scene import SceneCamera, SceneStyle, render
from ..errors import UsageError
from ..model.gait import Gait
from ..model.locomotion import Locomotion
from ..model.shape_fit import ShapeFitter
from ..model.sma import sma_actuation
from ..progress import SILENT, Progress

#: the most frames one call renders (a guard against a frame rate typed in the wrong unit)
MAX_FRAMES = 100_000
#: what synthesize writes (and so what it may remove when told to overwrite)
OUTPUTS = ("frame*.png", "truth.json", "camera.toml", "left.png", "both.png", "right.png",
           "relaxed.png")


@dataclass(frozen=True)
class SynthResult:
    out: Path
    frames: int
    fps: float
    displacement_per_cycle_mm: list[float]
    leds_px: list[list[float]]          # (x, y, r) of the left and right LED discs
    camera_calibration: Path
    truth: Path


def _led_levels(edges: list[tuple[int, int, int]], led: int, board_us: np.ndarray
                ) -> np.ndarray:
    """An LED's level (0/1) at board times, from its edges (off before the first)."""
    mine = sorted((b, level) for b, which, level in edges if which == led)
    if not mine:
        return np.zeros(board_us.size)
    times = np.array([m[0] for m in mine], float)
    levels = np.array([m[1] for m in mine], float)
    idx = np.searchsorted(times, board_us, side="right") - 1
    return np.where(idx >= 0, levels[np.clip(idx, 0, None)], 0.0)


def frame_count(gait: Gait, cycles: int, fps: float) -> int:
    period = gait.period_s or gait.duration_s
    return int(round(cycles * period * fps)) + 1


def prepare_folder(out: Path, overwrite: bool) -> None:
    """Refuse a path that is a file, and a folder holding files unless `overwrite`, which then
    removes what an earlier synthesize wrote there (and refuses anything else)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    if not out.exists():
        return
    present = [p for p in out.iterdir()]
    if not present:
        return
    ours = {p for pattern in OUTPUTS for p in out.glob(pattern)}
    if not overwrite:
        raise UsageError(f"{out}: the folder is not empty ({len(present)} entries); give "
                         "--overwrite to replace an earlier scene, or another folder")
    others = [p.name for p in present if p not in ours]
    if others:
        raise UsageError(f"{out}: holds files that are not a rendered scene "
                         f"({', '.join(sorted(others)[:3])}...): choose another folder")
    for p in ours:
        p.unlink()


def synthesize(out_dir: str | Path, locomotion: Locomotion, gait: Gait, cycles: int = 1,
               fps: float = 10.0, cam: SceneCamera | None = None,
               style: SceneStyle | None = None, seed: int = 0, x_start_mm: float = 15.0,
               sma: bool = False, overwrite: bool = False,
               board_edges: list[tuple[int, int, int]] | None = None,
               board_lead_s: float = 0.5, progress: Progress = SILENT) -> SynthResult:
    """Render `cycles` gait cycles into `out_dir` with `truth.json` (A(t), foot x(t), marker
    px, LED states) and `camera.toml`. The motion comes from the dynamic model; with `sma` the
    shape follows the SMA-lagged actuation instead of the command (paper Fig. 8), while the
    LEDs still mark the command. With `board_edges` ((board µs, led, level), from `board
    run-gait --edges`), the LEDs switch when the board's did, the video starting
    `board_lead_s` before the board's first edge: a film of that board run."""
    if cycles < 1:
        raise UsageError(f"cycles must be >= 1, got {cycles}")
    if not 0 < fps <= 1000:
        raise UsageError(f"fps must lie in (0, 1000], got {fps}")
    n = frame_count(gait, cycles, fps)
    if n > MAX_FRAMES:
        raise UsageError(f"{n} frames requested (cycles x period x fps); at most {MAX_FRAMES}")
    out = Path(out_dir)
    prepare_folder(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    cam, style = cam or SceneCamera(), style or SceneStyle()
    fitter = ShapeFitter(locomotion.surrogate)
    period = gait.period_s or gait.duration_s
    shape_gait = sma_actuation(gait, cycles, locomotion.params) if sma else gait
    sim = locomotion.dynamic(shape_gait, 1 if sma else cycles,
                             samples_per_piece=4 if sma else 40)
    t = np.arange(n) / fps
    cmd_l, cmd_r = gait.at(t)
    if board_edges:
        b0 = min(e[0] for e in board_edges)
        board_t = b0 + (t - board_lead_s) * 1e6
        cmd_l, cmd_r = (_led_levels(board_edges, led, board_t) for led in (0, 1))
    al, ar = shape_gait.at(t)
    foot = np.interp(t, sim.t_s, sim.foot_x_cm) * 10.0 + x_start_mm
    rng = np.random.default_rng(seed)
    truth: dict = {
        "t_s": t.tolist(), "a_left": al.tolist(), "a_right": ar.tolist(),
        "foot_x_mm": foot.tolist(), "markers_px": [], "leds": [],
        # per cycle from the foot at the cycle boundaries (the lagged gait is one sampled
        # stretch, not a repeated cycle)
        "displacement_per_cycle_mm": np.diff(np.interp(
            np.arange(cycles + 1) * period, sim.t_s, sim.foot_x_cm) * 10).tolist(),
        "sma_lag": sma}
    task = progress.task("rendering frames", n, "frames")
    try:
        for i, ti in enumerate(t):
            leds = (bool(cmd_l[i] > 0), bool(cmd_r[i] > 0))
            img, px = render(fitter, cam, style, float(al[i]), float(ar[i]), float(foot[i]),
                             leds, float(ti), rng)
            cv2.imwrite(str(out / f"frame{i:05d}.png"), img)
            truth["markers_px"].append(px.tolist())
            truth["leds"].append(leds)
            task.advance()
    finally:
        task.close()
    scale = cam.focal_px / cam.distance_mm
    truth["leds_px"] = [[*cam.project(np.array([xz]))[0].tolist(), style.led_radius_mm * scale]
                        for xz in style.led_xz_mm]
    truth["fps"] = fps
    (out / "truth.json").write_text(json.dumps(truth))
    cam.calibration().to_toml(out / "camera.toml")
    return SynthResult(out, n, fps, truth["displacement_per_cycle_mm"], truth["leds_px"],
                       out / "camera.toml", out / "truth.json")


#: the calibration stills `synthesize_stills` writes, in `inchworm-lab calibrate`'s order
STILLS = ("left", "both", "right", "relaxed")


@dataclass(frozen=True)
class StillsResult:
    out: Path
    images: dict[str, Path]             # role -> PNG
    actuation: dict[str, list[float]]   # role -> (A_L, A_R) rendered
    camera_calibration: Path
    truth: Path


def synthesize_stills(out_dir: str | Path, fitter: ShapeFitter,
                      full_left: float | None = None, full_right: float | None = None,
                      cam: SceneCamera | None = None, style: SceneStyle | None = None,
                      seed: int = 0, x_start_mm: float = 15.0, overwrite: bool = False
                      ) -> StillsResult:
    """Render the calibration stills of paper Fig. 7a (left SMA fully on, both on, right on,
    relaxed) of `fitter`'s robot into `out_dir`, with `camera.toml` and `truth.json` (the
    robot's shape parameters, marker fractions and each still's A): stills to try `inchworm-lab
    calibrate` on, and to check it against. Full actuation defaults to the robot's gains."""
    p = fitter.params
    al = p.gain_left if full_left is None else full_left
    ar = p.gain_right if full_right is None else full_right
    out = Path(out_dir)
    prepare_folder(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    cam, style = cam or SceneCamera(), style or SceneStyle()
    rng = np.random.default_rng(seed)
    act = {"left": (al, 0.0), "both": (al, ar), "right": (0.0, ar), "relaxed": (0.0, 0.0)}
    images = {}
    for role in STILLS:
        img, _ = render(fitter, cam, style, *act[role], x_start_mm, rng=rng)
        images[role] = out / f"{role}.png"
        cv2.imwrite(str(images[role]), img)
    truth = {"stills": {r: str(images[r].name) for r in STILLS},
             "actuation": {r: list(a) for r, a in act.items()},
             "alpha": p.alpha, "beta": p.beta, "sigma_min_mm": p.sigma_min_cm * 10,
             "length_mm": p.length_cm * 10, "marker_fractions": fitter.fractions.tolist()}
    (out / "truth.json").write_text(json.dumps(truth, indent=1))
    cam.calibration().to_toml(out / "camera.toml")
    return StillsResult(out, images, {r: list(a) for r, a in act.items()},
                        out / "camera.toml", out / "truth.json")
