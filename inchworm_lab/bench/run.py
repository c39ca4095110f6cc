"""`inchworm-lab bench run`: the live pipeline's per-frame budget, stage by stage, and the
real-time path end to end.

Stages per frame, on frames of the simulated scene (truth known):
    render   the simulated camera drawing the frame (a real camera's work, not the host's)
    decode   a real MJPEG camera's frame decoded (the host's capture cost)
    encode   JPEG encoding, for a camera that does not deliver JPEG (the simulated one does)
    detect   markers in their model-predicted windows (identity, px -> mm)
    fit      the A(t) fit and pose (warm-started)
    model    the fitted body for the overlay, and the per-cycle model work spread over the
             frames of a cycle (the measured-A prediction, the cycle bookkeeping)
    log      the session writer (MCAP, its thread's work included) and the rerun view
The host's budget is decode + detect + fit + model + log against the frame interval; the
headroom is the interval over that sum. Then the real-time path: a video of the scene played
at its own rate through the capture thread and the whole run loop with the simulated board
on the host clock, counting dropped frames.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from .. import events as ev
from ..camera.markers import MarkerSpec
from ..camera.pipeline import FramePipeline
from ..camera.scene import SceneStyle, render
from ..camera.sources import Frame
from ..camera.track import TrackConfig
from ..experiment.predict import displacement_between
from ..experiment.rig import RealRig, SceneOptions, SimulatedRig
from ..experiment.run import RunConfig, run_experiment
from ..model.command import GaitCommand
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.shape_fit import ShapeFitter
from ..session.writer import SessionWriter
from ..store import load_surrogate

TARGETS = (("640x480", 60.0), ("1920x1080", 30.0))


def _frames(fitter, opts: SceneOptions, n: int, seed: int = 0):
    """n frames of a walking body: A along a smooth loop, the foot creeping forward."""
    cam, style = opts.camera(), SceneStyle(noise=opts.noise, ss=opts.ss)
    rng = np.random.default_rng(seed)
    out, t_render = [], []
    for i in range(n):
        ph = 2 * np.pi * i / n
        a = (0.35 + 0.3 * np.sin(ph), 0.35 + 0.3 * np.sin(ph - 1.0))
        t0 = time.perf_counter()
        img, truth = render(fitter, cam, style, a[0], a[1], 15.0 + 0.02 * i, rng=rng)
        t_render.append(time.perf_counter() - t0)
        out.append((img, a))
    return out, float(np.median(t_render)), cam


def stage_rows(quick: bool = False) -> list[dict]:
    robot = RobotParams()
    sur = load_surrogate(robot)
    fitter = ShapeFitter(sur)
    fitter.prepare()
    loc = Locomotion(robot, sur)
    rows = []
    n = 30 if quick else 90
    for size, fps in TARGETS:
        opts = SceneOptions(fps=fps, size=size)
        frames, t_render, cam = _frames(fitter, opts, n)
        cal = cam.calibration()
        # the scene's mapping is the right way up: no frame held back (camera/ground.py)
        pipe = FramePipeline(fitter, cal, TrackConfig(MarkerSpec(brightness=160,
                                                                 max_area_px=8000),
                                                      height_axis="up"))
        t_enc, t_dec, t_det, t_fit, t_model, err = [], [], [], [], [], []
        events = []
        for i, (img, a) in enumerate(frames):
            t0 = time.perf_counter()
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            t1 = time.perf_counter()
            dec = np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE))
            t2 = time.perf_counter()
            (step,) = pipe.process(Frame(i, int(i * 1e9 / fps), dec, buf.tobytes()))
            fit = step.row.fit
            if i >= 3:  # warm: the first frames search the whole image
                t_enc.append(t1 - t0)
                t_dec.append(t2 - t1)
                t_det.append(pipe.timings.detect)
                t_fit.append(pipe.timings.fit)
                t_model.append(pipe.timings.model)
            if fit.ok:
                err.append((fit.a_left - a[0], fit.a_right - a[1]))
            events.append(step.event)
        # per-cycle model work (the measured-A prediction over one paper cycle: 12 s of
        # frames), spread over the cycle's frames
        k = int(12 * fps)
        ts = np.arange(k) / fps
        al = 0.35 + 0.3 * np.sin(2 * np.pi * ts / 12)
        ar = 0.35 + 0.3 * np.sin(2 * np.pi * ts / 12 - 1.0)
        t0 = time.perf_counter()
        displacement_between(loc, ts, al, ar, np.array([0.0, ts[-1]]))
        cycle_per_frame = (time.perf_counter() - t0) / k
        t_log_file, t_log_view = _log_cost(events)
        e = np.array(err)
        stages = {"render (simulated camera)": t_render, "decode": np.median(t_dec),
                  "encode": np.median(t_enc), "detect": np.median(t_det),
                  "fit": np.median(t_fit),
                  "model": np.median(t_model) + cycle_per_frame,
                  "log: session file": t_log_file, "log: rerun view": t_log_view}
        host = sum(v for name, v in stages.items() if name not in
                   ("render (simulated camera)", "encode"))
        rows.append({"size": size, "target_fps": fps,
                     "stages_ms": {k_: float(v) * 1e3 for k_, v in stages.items()},
                     "host_ms_per_frame": host * 1e3, "budget_ms": 1e3 / fps,
                     "headroom": (1.0 / fps) / host,
                     "a_rms_error": float(np.sqrt(np.mean(e ** 2))) if e.size else None,
                     "fits_ok": int(len(e)), "frames": n})
    return rows


def _log_cost(events: list[ev.Frame]) -> tuple[float, float]:
    """Seconds per frame for the session writer (until its file is closed) and the view."""
    from ..view.rerun_view import RerunView
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        w = SessionWriter(Path(tmp) / "bench.mcap")
        for e in events:
            w.handle(e)
        w.close()
        t_file = (time.perf_counter() - t0) / len(events)
        view = RerunView.open(rrd=Path(tmp) / "bench.rrd", max_image_fps=15)
        t0 = time.perf_counter()
        for e in events:
            view.handle(e)
        t_view = (time.perf_counter() - t0) / len(events)
        view.close()
    return t_file, t_view


def realtime_rows(quick: bool = False) -> list[dict]:
    """A video of the scene at each target rate through the real-time path."""
    robot = RobotParams()
    fitter = ShapeFitter(load_surrogate(robot))
    gait = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500,
                                 period_ms=3200)
    rows = []
    for size, fps in TARGETS:
        opts = SceneOptions(fps=fps, size=size)
        n = int(fps * (3.2 + 1.0))
        frames, _, cam = _frames(fitter, opts, n, seed=1)
        with tempfile.TemporaryDirectory() as tmp:
            video = Path(tmp) / "scene.avi"
            w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps,
                                (cam.width, cam.height), False)
            for img, _ in frames:
                w.write(img)
            w.release()
            rig = RealRig("sim://", str(video), cam.calibration())
            out = Path(tmp) / "rt.mcap"
            t0 = time.monotonic()
            try:
                res = run_experiment(rig, robot, RunConfig(gait, 1, MarkerSpec(
                    brightness=160, max_area_px=8000)), [SessionWriter(out)], out)
            finally:
                rig.close()
            wall = time.monotonic() - t0
        rows.append({"size": size, "video_fps": fps, "frames": res.frames,
                     "dropped": res.frames_dropped, "fits_failed": res.fits_failed,
                     "processed_fps": res.frames / max(res.session_s, 1e-9),
                     "exit_status": res.exit_status, "wall_s": wall})
    return rows


def simulated_rows(quick: bool = False) -> list[dict]:
    """The simulated rig's own budget: a default `run` (the paper's gait, 640x480 at 30 fps)
    on the virtual clock, each stage's cost per frame and how much faster than real time the
    loop runs (session time over the loop's wall time; setup, the kernels' and surrogates'
    loading, is reported apart)."""
    robot = RobotParams()
    cycles = 1 if quick else 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rig = SimulatedRig(robot)
        try:
            setup = time.perf_counter() - t0
            out = Path(tmp) / "sim.mcap"
            res = run_experiment(rig, robot, RunConfig(GaitCommand(), cycles),
                                 [SessionWriter(out)], out)
        finally:
            rig.close()
    n = max(res.frames, 1)
    st, own = dict(res.stage_s), dict(rig.stage_s)
    mjpeg = st.pop("camera") - sum(own.values())
    stages = {"render (region)": own["render"], "board (sim://, 1 kHz ticks)": own["board"],
              "twin (dynamic model, 10 ms legs)": own["twin"], "MJPEG encode + decode": mjpeg,
              **{f"pipeline: {k}": v for k, v in st.items() if k in
                 ("detect", "fit", "model", "encode")},
              "log (session file)": st["log"], "cycles (bookkeeping, prediction)": st["cycles"]}
    loop = sum(stages.values())
    rows.append({"size": rig.scene.size, "fps": rig.scene.fps, "frames": res.frames,
                 "exit_status": res.exit_status, "session_s": res.session_s,
                 "loop_s": loop, "setup_s": setup + res.wall_s - loop,
                 "times_real_time": res.session_s / loop,
                 "stages_ms": {k: v / n * 1e3 for k, v in stages.items()},
                 "budget_ms_for_10x": 1e3 / rig.scene.fps / 10})
    return rows
