"""`inchworm-lab bench track`: marker detection and the A(t) fit, speed against error.

Synthetic frames from the simulated scene (exact marker truth) at 640x480 and 1920x1080 and
several noise levels; our detector (full frame and model-ROI) beside OpenCV's
SimpleBlobDetector (and trackpy when installed), all timed in the same run on the same frames.
The Cramér-Rao bound of each marker's position is computed from the noise-free rendering:
Fisher information sum((dI/dx)^2) / sigma^2 over a window around the marker.
"""

from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from .camera.markers import MarkerSpec, detect, detect_windows
from .camera.scene import SceneCamera, SceneStyle, render
from .model.params import RobotParams
from .model.shape_fit import ShapeFitter
from .model.surrogate import load_surrogate


def _match(found: np.ndarray, truth: np.ndarray, radius: float = 3.0):
    """Nearest-truth errors (px) of detections within `radius`; misses and false positives."""
    if found.size == 0:
        return np.empty(0), len(truth), 0
    d = np.linalg.norm(found[:, None] - truth[None], axis=-1)
    errs, used = [], set()
    for i in np.argsort(d.min(axis=1)):
        j = int(np.argmin(d[i]))
        if d[i, j] <= radius and j not in used:
            used.add(j)
            errs.append(d[i, j])
    return np.array(errs), len(truth) - len(used), len(found) - len(used)


def _blob_detector(area_px: float):
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor, p.blobColor = True, 255
    p.minThreshold, p.maxThreshold, p.thresholdStep = 120, 220, 20
    p.filterByArea, p.minArea, p.maxArea = True, max(3.0, 0.3 * area_px), 4 * area_px
    p.filterByCircularity = p.filterByConvexity = p.filterByInertia = False
    return cv2.SimpleBlobDetector_create(p)


def _crb(fitter, cam, style, a, foot, truth, noise, mm_per_px):
    """RMS over markers of sqrt(CRB_x^2 + CRB_y^2) in px for 8-bit noise `noise`."""
    h_px = 0.05
    plus, _ = render(fitter, cam, style, *a, foot + h_px * mm_per_px, as_float=True)
    minus, _ = render(fitter, cam, style, *a, foot - h_px * mm_per_px, as_float=True)
    dx = (plus.astype(float) - minus.astype(float)) / (2 * h_px)  # the noise-free image
    half = int(np.ceil(style.marker_radius_mm / mm_per_px)) + 3
    out = []
    for x, y in truth:
        x0, y0 = int(x) - half, int(y) - half
        win = dx[max(y0, 0):y0 + 2 * half + 1, max(x0, 0):x0 + 2 * half + 1]
        fisher = float(np.sum(win ** 2)) / noise ** 2
        out.append(1.0 / np.sqrt(fisher) if fisher > 0 else np.inf)
    c = np.array(out)
    return float(np.sqrt(np.mean(2 * c ** 2)))  # isotropic: x and y alike


def track_rows(quick: bool = False) -> list[dict]:
    params = RobotParams()
    fitter = ShapeFitter(load_surrogate(params))
    rng = np.random.default_rng(0)
    rows = []
    n_frames = 4 if quick else 12
    for width, height, focal in ((640, 480, 900.0), (1920, 1080, 2700.0)):
        cam = SceneCamera(width, height, focal, origin_px=(width * 0.1, height * 0.69))
        spec = MarkerSpec(brightness=160, max_area_px=int(400 * (focal / 900) ** 2),
                          min_area_px=6)
        marker_area = np.pi * (1.2 * focal / 300) ** 2
        half = int(np.ceil(1.2 * focal / 300)) + 6  # marker radius + the tracker's margin
        blob = _blob_detector(marker_area)
        mm_per_px = cam.distance_mm / cam.focal_px
        for noise in (2.0, 5.0, 10.0):
            style = SceneStyle(noise=noise)
            frames, truths, states = [], [], []
            for _ in range(n_frames):
                a = (float(rng.uniform(0, 0.7)), float(rng.uniform(0, 0.7)))
                foot = float(rng.uniform(10, 30))
                img, truth = render(fitter, cam, style, *a, foot, rng=rng)
                frames.append(img)
                truths.append(truth)
                states.append((a, foot))
            crb = np.mean([_crb(fitter, cam, style, a, f, t, noise, mm_per_px)
                           for (a, f), t in zip(states[:2], truths[:2], strict=True)])
            fast = dataclasses.replace(spec, refine=False)
            methods = {
                "ours, full frame": lambda im, t, s=fast: detect(im, s).centres_px,
                "ours, full frame, refined": lambda im, t, s=spec: detect(im, s).centres_px,
                # windows around a prediction 1 px off the truth (a warm-started track's
                # prediction from the previous frame errs by about that)
                "ours, model ROI": lambda im, t, s=fast, h=half: detect_windows(
                    im, s, t + _prediction_error(t), h)[0],
                "ours, model ROI, refined": lambda im, t, s=spec, h=half: detect_windows(
                    im, s, t + _prediction_error(t), h)[0],
                "OpenCV SimpleBlobDetector": lambda im, t, b=blob: np.array(
                    [k.pt for k in b.detect(im)]).reshape(-1, 2),
            }
            try:
                import trackpy  # noqa: F401
                diameter = int(2 * round(1.2 * focal / 300) + 3) | 1
                methods["trackpy.locate"] = lambda im, t, d=diameter: _trackpy(im, d)
            except ImportError:
                pass
            for name, fn in methods.items():
                fn(frames[0], truths[0])  # warm up
                best = np.inf
                for _ in range(2 if quick else 3):
                    t0 = time.perf_counter()
                    found = [fn(im, t) for im, t in zip(frames, truths, strict=True)]
                    best = min(best, (time.perf_counter() - t0) / len(frames))
                errs, miss, fp = [], 0, 0
                for f, t in zip(found, truths, strict=True):
                    e, m, p = _match(f, t)
                    errs.append(e)
                    miss += m
                    fp += p
                e = np.concatenate(errs) if errs else np.empty(0)
                rows.append({"size": f"{width}x{height}", "noise": noise, "method": name,
                             "ms_per_frame": best * 1e3,
                             "rms_px": float(np.sqrt(np.mean(e ** 2))) if e.size else np.nan,
                             "max_px": float(e.max()) if e.size else np.nan,
                             "misses": miss, "false_positives": fp, "crb_px": crb})
    # the A(t) fit, warm-started, at 0.1 mm marker noise
    truth = np.array([0.6, 0.45, 100.0, 30.0, -0.02])
    clean = fitter.model_mm(truth)
    prev = fitter.fit(clean)
    prev = fitter.fit(clean + rng.normal(0, 0.1, clean.shape), guess=prev)  # loads the kernel
    errs, n = [], 40 if quick else 150
    t0 = time.perf_counter()
    for _ in range(n):
        prev = fitter.fit(clean + rng.normal(0, 0.1, clean.shape), guess=prev)
        errs.append([prev.a_left - truth[0], prev.a_right - truth[1]])
    dt = (time.perf_counter() - t0) / n
    crb = np.sqrt(np.diag(fitter.cramer_rao(truth, 0.1))[:2])
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    rows.append({"size": "-", "noise": 0.1, "method": "A fit (warm start, 7 markers)",
                 "ms_per_frame": dt * 1e3, "rms_px": float(np.max(rms / crb)),
                 "max_px": np.nan, "misses": 0, "false_positives": 0, "crb_px": np.nan,
                 "a_rms": rms.tolist(), "a_crb": crb.tolist()})
    return rows


def decode_vs_track(quick: bool = False) -> dict:
    """A 1080p MJPG video of the simulated scene; the bare decode rate and the offline track
    rate over the same file, in the same run, each the best of three alternating passes
    (after a tracker has run once, so that loading the compiled kernels is not counted)."""
    import tempfile
    from pathlib import Path

    from .camera.sources import frames
    from .camera.track import TrackConfig, Tracker

    params = RobotParams()
    fitter = ShapeFitter(load_surrogate(params))
    cam = SceneCamera(1920, 1080, 2700.0, origin_px=(192.0, 745.0))
    n = 30 if quick else 90
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "scene.avi")
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (1920, 1080),
                                 False)
        if not writer.isOpened():
            return {"error": "this OpenCV build cannot write MJPG video"}
        rng = np.random.default_rng(3)
        for i in range(n):
            a = 0.35 + 0.3 * np.sin(i / 9.0)
            img, _ = render(fitter, cam, SceneStyle(noise=2.0), a, 0.7 - a, 20.0 + i * 0.05,
                            rng=rng)
            writer.write(img)
        writer.release()
        config = TrackConfig(MarkerSpec(brightness=160, max_area_px=4000))
        warm = Tracker(fitter, cam.calibration(), config)  # loads the compiled kernels once
        for i, (t, img) in enumerate(frames(path)):
            warm.step(img, t)  # the first frame searches and fits cold, the next warm
            if i == 3:
                break
        # decode and track passes alternate; the best of three of each (the machine is shared)
        decode = track = 0.0
        for _ in range(3):
            t0 = time.perf_counter()
            count = sum(1 for _ in frames(path))
            decode = max(decode, count / (time.perf_counter() - t0))
            tracker = Tracker(fitter, cam.calibration(), config)
            t0 = time.perf_counter()
            ok = sum(tracker.step(img, t).fit.ok for t, img in frames(path))
            track = max(track, count / (time.perf_counter() - t0))
    return {"frames": count, "decode_fps": decode, "track_fps": track, "fits_ok": int(ok),
            "ratio": track / decode}


def _prediction_error(truth: np.ndarray) -> np.ndarray:
    """A fixed 1 px offset in a direction that differs per marker."""
    ang = np.arange(len(truth)) * 2.4
    return np.column_stack([np.cos(ang), np.sin(ang)])


def _trackpy(im, diameter):
    import trackpy
    f = trackpy.locate(im, diameter, minmass=500)
    return f[["x", "y"]].to_numpy()


def run_track_bench(args, emit) -> int:
    rows = track_rows(args.quick)
    dec = decode_vs_track(args.quick)
    lines = [f"{'size':<10} {'noise':>5} {'method':<30} {'ms/frame':>9} {'RMS px':>8} "
             f"{'max px':>7} {'miss':>5} {'FP':>4} {'CRB px':>7} {'RMS/CRB':>8}"]
    for r in rows[:-1]:
        lines.append(f"{r['size']:<10} {r['noise']:5.0f} {r['method']:<30} "
                     f"{r['ms_per_frame']:9.3f} {r['rms_px']:8.3f} {r['max_px']:7.3f} "
                     f"{r['misses']:5d} {r['false_positives']:4d} {r['crb_px']:7.3f} "
                     f"{r['rms_px'] / r['crb_px']:8.2f}")
    a = rows[-1]
    lines.append(f"A fit: {a['ms_per_frame'] * 1e3:.0f} us/frame, RMS error in A "
                 f"{a['a_rms'][0]:.2e} / {a['a_rms'][1]:.2e} = {a['rms_px']:.2f}x its "
                 f"Cramér-Rao bound ({a['a_crb'][0]:.2e} / {a['a_crb'][1]:.2e}) at 0.1 mm noise")
    if "error" in dec:
        lines.append(f"track vs decode: {dec['error']}")
    else:
        lines.append(f"offline track of a 1080p MJPG video: {dec['track_fps']:.1f} fps against a "
                     f"bare decode rate of {dec['decode_fps']:.1f} fps ({100 * dec['ratio']:.0f}%),"
                     f" {dec['fits_ok']}/{dec['frames']} fits ok")
    emit(args, {"rows": rows, "decode_vs_track": dec}, "\n".join(lines))
    return 0
