"""`inchworm-lab bench track`: marker detection and the A(t) fit, speed against error.

Synthetic frames from the simulated scene (exact marker truth) at 640x480 and 1920x1080 and
several noise levels; our detector (full frame and model-ROI) beside OpenCV's
SimpleBlobDetector (and trackpy when installed), all timed in the same run on the same frames.
The Cramér-Rao bound of each marker's position is that of its disc over the noise-free scene
behind it: Fisher information sum over pixels of ((m - b) grad c)^2 / sigma^2, c the disc's
exact pixel coverage.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from functools import partial

import cv2
import numpy as np

from ..camera.disc import fisher_xy, paint
from ..camera.markers import SUBPIXEL, MarkerSpec, areas_for_radius, detect, detect_windows
from ..camera.scene import SceneCamera, SceneStyle, render
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter
from ..store import load_surrogate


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


def _score(found: list[np.ndarray], truths: list[np.ndarray]) -> tuple[np.ndarray, int, int]:
    """_match over frames: all errors, misses and false positives."""
    errs, miss, fp = [], 0, 0
    for f, t in zip(found, truths, strict=True):
        e, m, p = _match(f, t)
        errs.append(e)
        miss += m
        fp += p
    return (np.concatenate(errs) if errs else np.empty(0)), miss, fp


def _blob_detector(area_px: float):
    p = cv2.SimpleBlobDetector.Params()
    p.filterByColor, p.blobColor = True, 255
    p.minThreshold, p.maxThreshold, p.thresholdStep = 120, 220, 20
    p.filterByArea, p.minArea, p.maxArea = True, max(3.0, 0.3 * area_px), 4 * area_px
    p.filterByCircularity = p.filterByConvexity = p.filterByInertia = False
    return cv2.SimpleBlobDetector.create(p)


def _crb_sq(fitter, cam, style, a, foot, truth, noise) -> np.ndarray:
    """Per marker, the Cramér-Rao bound on its squared 2-D position error (px^2) for Gaussian
    noise `noise`: trace of the inverse Fisher information of the disc's centre, composited
    with exact coverage over the scene behind it (the marker alone moves; the body's edges
    carry no information about a marker)."""
    behind, _ = render(fitter, cam, style, a[0], a[1], foot, as_float=True, markers=False)
    behind = behind.astype(np.float64)
    r = style.marker_radius_mm * cam.focal_px / cam.distance_mm
    return np.array([np.trace(np.linalg.inv(fisher_xy(behind, x, y, r, style.marker)))
                     for x, y in truth]) * noise ** 2


def track_rows(quick: bool = False) -> list[dict]:
    params = RobotParams()
    fitter = ShapeFitter(load_surrogate(params))
    rng = np.random.default_rng(0)
    rows = []
    n_frames = 4 if quick else 12
    for width, height, focal in ((640, 480, 900.0), (1920, 1080, 2700.0)):
        cam = SceneCamera(width, height, focal, origin_px=(width * 0.1, height * 0.69))
        r_px = SceneStyle().marker_radius_mm * focal / cam.distance_mm
        marker_area = np.pi * r_px ** 2
        # blobs from 0.3x to 4x a marker's area, as SimpleBlobDetector's filter below
        spec = MarkerSpec(brightness=160, min_area_px=int(0.3 * marker_area),
                          max_area_px=int(4 * marker_area))
        half = int(np.ceil(r_px)) + 6  # marker radius + the tracker's margin
        blob = _blob_detector(marker_area)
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
            # RMS over frames and markers, as the errors are
            crb = float(np.sqrt(np.mean([_crb_sq(fitter, cam, style, a, f, t, noise)
                                         for (a, f), t in zip(states, truths, strict=True)])))
            # the model-ROI rows' predictions: 1 px off the truth (a warm-started track's
            # prediction from the previous frame errs by about that), made before timing
            preds = [t + _prediction_error(t) for t in truths]
            specs = {mode: dataclasses.replace(spec, subpixel=mode) for mode in SUBPIXEL}
            methods: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
                f"ours, full frame, {mode}": partial(_full_frame, spec=s)
                for mode, s in specs.items()}
            methods.update({f"ours, model ROI, {mode}": partial(_model_roi, spec=s, half=half)
                            for mode, s in specs.items()})
            methods["OpenCV SimpleBlobDetector"] = partial(_blobs, detector=blob)
            try:
                import trackpy  # noqa: F401
                diameter = int(2 * round(r_px) + 3) | 1
                methods["trackpy.locate"] = partial(_trackpy, diameter=diameter)
            except ImportError:
                pass
            for name, fn in methods.items():
                fn(frames[0], preds[0])  # warm up
                best = np.inf
                for _ in range(2 if quick else 3):
                    t0 = time.perf_counter()
                    found = [fn(im, p) for im, p in zip(frames, preds, strict=True)]
                    best = min(best, (time.perf_counter() - t0) / len(frames))
                e, miss, fp = _score(found, truths)
                rows.append({"size": f"{width}x{height}", "noise": noise, "method": name,
                             "ms_per_frame": best * 1e3,
                             "rms_px": float(np.sqrt(np.mean(e ** 2))) if e.size else np.nan,
                             "max_px": float(e.max()) if e.size else np.nan,
                             "misses": miss, "false_positives": fp, "crb_px": crb})
    rows += blur_rows(fitter, rng, quick)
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
    a_crb = np.sqrt(np.diag(fitter.cramer_rao(truth, 0.1))[:2])
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    rows.append({"size": "-", "noise": 0.1, "method": "A fit (warm start, 7 markers)",
                 "ms_per_frame": dt * 1e3, "rms_px": float(np.max(rms / a_crb)),
                 "max_px": np.nan, "misses": 0, "false_positives": 0, "crb_px": np.nan,
                 "a_rms": rms.tolist(), "a_crb": a_crb.tolist()})
    return rows


#: the blur rows' body: 6 mm thick, so that every marker has a uniform surround as wide as its
#: blurred edge reaches (r + 3 sigma + 1.5 px at sigma = 1.5 px), what a disc model assumes
BLUR_BODY_MM = 6.0


def _crb_sq_blurred(fitter, cam, style, a, foot, truth, noise) -> np.ndarray:
    """_crb_sq for a disc blurred by the style's Gaussian: the Fisher information of the
    blurred image's dependence on the centre, by central differences of the exactly painted
    disc, blurred."""
    sharp = dataclasses.replace(style, blur_px=0.0)
    behind, _ = render(fitter, cam, sharp, a[0], a[1], foot, as_float=True, markers=False)
    behind = behind.astype(np.float64)
    r = style.marker_radius_mm * cam.focal_px / cam.distance_mm
    h, out = 1e-3, []
    for x, y in truth:
        x0, y0 = int(x) - 20, int(y) - 20  # a patch: the blurred disc's whole reach
        patch = behind[max(y0, 0):y0 + 41, max(x0, 0):x0 + 41]
        grads = []
        for dx, dy in ((h, 0.0), (0.0, h)):
            p, q = patch.copy(), patch.copy()
            paint(p, x - max(x0, 0) + dx, y - max(y0, 0) + dy, r, style.marker)
            paint(q, x - max(x0, 0) - dx, y - max(y0, 0) - dy, r, style.marker)
            grads.append(cv2.GaussianBlur((p - q) / (2 * h), (0, 0), style.blur_px).ravel())
        g = np.array(grads)
        out.append(np.trace(np.linalg.inv(g @ g.T)))
    return np.array(out) * noise ** 2


def blur_rows(fitter, rng, quick: bool = False) -> list[dict]:
    """Markers under a Gaussian lens blur (sigma 0.5, 1, 1.5 px) at 640x480: the sharp disc
    fit against the blurred-disc fit (sigma known), against the blurred disc's bound."""
    cam = SceneCamera(640, 480, 900.0, origin_px=(64.0, 331.2))
    r_px = SceneStyle().marker_radius_mm * cam.focal_px / cam.distance_mm
    lo, hi = areas_for_radius(r_px)
    rows = []
    for blur in (0.5, 1.0, 1.5):
        style = SceneStyle(noise=2.0, blur_px=blur, body_thickness_mm=BLUR_BODY_MM)
        frames, truths, crbs = [], [], []
        for _ in range(4 if quick else 12):
            a = (float(rng.uniform(0, 0.7)), float(rng.uniform(0, 0.7)))
            foot = float(rng.uniform(10, 30))
            img, truth = render(fitter, cam, style, *a, foot, rng=rng)
            frames.append(img)
            truths.append(truth)
            crbs.append(_crb_sq_blurred(fitter, cam, style, a, foot, truth, 2.0))
        crb = float(np.sqrt(np.mean(np.concatenate(crbs))))
        for name, b in (("ours, full frame, fit (sharp disc)", 0.0),
                        ("ours, full frame, fit, blur known", blur)):
            spec = MarkerSpec(brightness=160, min_area_px=lo, max_area_px=hi, blur_px=b)
            detect(frames[0], spec)  # warm up
            t0 = time.perf_counter()
            found = [detect(im, spec).centres_px for im in frames]
            dt = (time.perf_counter() - t0) / len(frames)
            e, miss, fp = _score(found, truths)
            rows.append({"size": f"640x480 blur {blur:g}", "noise": 2.0, "method": name,
                         "ms_per_frame": dt * 1e3, "rms_px": float(np.sqrt(np.mean(e ** 2))),
                         "max_px": float(e.max()), "misses": miss, "false_positives": fp,
                         "crb_px": crb})
    return rows


def decode_vs_track(quick: bool = False) -> dict:
    """A 1080p MJPG video of the simulated scene; the bare decode rate and the offline track
    rate over the same file, in the same run, each the best of five alternating passes
    (after a tracker has run once, so that loading the compiled kernels is not counted)."""
    import tempfile
    from pathlib import Path

    from ..camera.pipeline import FramePipeline
    from ..camera.sources import VideoFileSource
    from ..camera.track import TrackConfig

    def frames(p):
        with VideoFileSource(p) as src:
            yield from src.frames()

    params = RobotParams()
    fitter = ShapeFitter(load_surrogate(params))
    cam = SceneCamera(1920, 1080, 2700.0, origin_px=(192.0, 745.0))
    n = 30 if quick else 90
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "scene.avi")
        writer = cv2.VideoWriter(path, cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (1920, 1080),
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
        # the scene's mapping is the right way up: no frame held back (camera/ground.py)
        config = TrackConfig(MarkerSpec(brightness=160, max_area_px=4000), height_axis="up")
        # the offline track's pipeline (no encoding: the video is the record)
        warm = FramePipeline(fitter, cam.calibration(), config, encode=False)
        for i, f in enumerate(frames(path)):  # loads the compiled kernels once
            warm.process(f)  # the first frame searches and fits cold, the next warm
            if i == 3:
                break
        # decode and track passes alternate; the best of five of each (the machine is shared)
        decode = track = 0.0
        for _ in range(5):
            t0 = time.perf_counter()
            count = sum(1 for _ in frames(path))
            decode = max(decode, count / (time.perf_counter() - t0))
            pipe = FramePipeline(fitter, cam.calibration(), config, encode=False)
            t0 = time.perf_counter()
            ok = sum(s.event.fit_ok for f in frames(path) for s in pipe.process(f))
            track = max(track, count / (time.perf_counter() - t0))
    return {"frames": count, "decode_fps": decode, "track_fps": track, "fits_ok": int(ok),
            "ratio": track / decode}


def _prediction_error(truth: np.ndarray) -> np.ndarray:
    """A fixed 1 px offset in a direction that differs per marker."""
    ang = np.arange(len(truth)) * 2.4
    return np.column_stack([np.cos(ang), np.sin(ang)])


def _full_frame(im, pred, spec):
    return detect(im, spec).centres_px


def _model_roi(im, pred, spec, half):
    return detect_windows(im, spec, pred, half)[0]


def _blobs(im, pred, detector):
    return np.array([k.pt for k in detector.detect(im)]).reshape(-1, 2)


def _trackpy(im, pred, diameter):
    import trackpy
    f = trackpy.locate(im, diameter, minmass=500)
    return f[["x", "y"]].to_numpy()
