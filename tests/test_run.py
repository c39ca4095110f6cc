"""Experiments end to end: the simulated rig against its hidden twin, the session file (MCAP,
read by rerun's own tools), replay, and every way a run can end badly."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from inchworm_lab import events as ev
from inchworm_lab.cli import main
from inchworm_lab.experiment.replay import replay
from inchworm_lab.experiment.rig import RealRig, SceneOptions, SimulatedRig
from inchworm_lab.experiment.run import RunConfig, run_experiment
from inchworm_lab.model.command import GaitCommand
from inchworm_lab.model.params import RobotParams
from inchworm_lab.session.reader import read_session
from inchworm_lab.session.writer import SessionWriter

# a short gait: 3.2 s cycles, each side on for 1 s (2.2 s cooling > the board's 2 s minimum)
SHORT = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500,
                              period_ms=3200, duty_permille=750)
RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")


class Collect:
    def __init__(self, stop_after=None):
        self.events, self.closed, self.stop_after = [], False, stop_after

    def handle(self, e):
        self.events.append(e)
        if self.stop_after is not None and sum(isinstance(x, ev.Frame)
                                               for x in self.events) >= self.stop_after:
            self.stop_after = None  # once, as a user's Ctrl-C
            raise KeyboardInterrupt

    def close(self):
        self.closed = True


#: SHORT's 1 s pulses barely warm the default thermal coils (docs/twin.md): these runs film
#: the model's lag coils, so that the robot bends (the ground is found) and walks
LAG_SCENE = "scene://?fps=15&coil=lag"


def _run(tmp_path, cycles=2, scene=LAG_SCENE, port="sim://", extra=()):
    rig = SimulatedRig(RobotParams(), SceneOptions.parse(scene), port)
    path = tmp_path / "session.mcap"
    sinks = [SessionWriter(path), *extra]
    try:
        res = run_experiment(rig, RobotParams(), RunConfig(SHORT, cycles), sinks, path)
    finally:
        rig.close()
    return res, path


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    # the markers where the fit assumes them (marker_sigma_mm=0): the twin's default glues
    # them up to ~0.6 mm off (docs/twin.md), a bias the fit's stated sigma of A cannot and
    # should not cover; the pipeline's accuracy against its own sigma is tested without it.
    # And the model's lag coils (coil=lag): SHORT's 1 s pulses do not warm the default
    # thermal coils past their transformation start, and the robot would stand still
    return _run(tmp_path_factory.mktemp("run"), cycles=2,
                scene="scene://?fps=15&marker_sigma_mm=0&coil=lag")


def test_simulated_run_measures_what_the_hidden_twin_did(simulated):
    res, _ = simulated
    assert res.exit_status == "ok" and res.coils_off_confirmed and res.simulated
    assert [c.cycle for c in res.cycles] == [1, 2] and all(c.complete for c in res.cycles)
    for c in res.cycles:
        assert c.twin_mm > 0.5, c  # the twin walks: there is something to measure
        assert abs(c.measured_mm - c.twin_mm) < 0.2, c
        # the model does not know the twin's friction: prediction and truth genuinely differ
        assert abs(c.predicted_open_loop_mm - c.twin_mm) > 0.01, c
        assert np.isfinite(c.predicted_measured_a_mm)
    assert res.fits_failed == 0 and res.frames_dropped == 0
    # A(t) within its stated uncertainty: ~95% inside 2 sigma for Gaussian errors
    assert min(res.twin["a_within_2_sigma"]) > 0.85
    assert max(res.twin["a_error_over_sigma_rms"]) < 1.5
    assert res.twin["hidden_calibration"]["mu_low_g_per_cm_s"] != RobotParams().mu_low_g_per_cm_s
    # the sync LED seen by the camera against the board's edges: the scene renders the LED's
    # state at the frame time, so the edge is placed within one frame of the board's
    v = res.video_to_board
    assert v is not None and v["matched_edges"] == 2 and 0 <= v["latency_ms"] <= 1000 / 15


def test_the_figure_traces_agree_with_the_cycle_table(simulated, tmp_path):
    """The session figure's curves over time are the table's numbers: at each cycle's bounds
    the measured curve and both predictions step by the cycle's measured and predicted
    displacement (one computation, drawn two ways)."""
    res, path = simulated
    again = replay(path, traces=True)
    tr = again.traces
    assert tr is not None and len(tr.cycle_bounds_s) == len(res.cycles)
    for c, (s0, s1) in zip(res.cycles, tr.cycle_bounds_s, strict=True):
        # measured: the same interpolation of the fitted foot as the cycle's
        meas = np.interp(s1, tr.t_s, tr.measured_mm) - np.interp(s0, tr.t_s, tr.measured_mm)
        assert meas == pytest.approx(c.measured_mm, abs=2e-3)
        # the command's curve runs on the board's clock, the bounds on the session's: they
        # agree to the clock map's error (~0.1 ms, ~1e-4 mm at the robot's speed)
        cmd = np.interp([s0, s1], tr.command_t_s, tr.from_command_mm)
        assert cmd[1] - cmd[0] == pytest.approx(c.predicted_open_loop_mm, abs=1e-3)
        a = np.interp([s0, s1], tr.t_s, tr.from_measured_a_mm)
        assert a[1] - a[0] == pytest.approx(c.predicted_measured_a_mm, abs=0.01)
    assert np.all(np.isfinite(tr.sigma_measured_mm)) and np.all(tr.sigma_measured_mm > 0)
    png = tmp_path / "s.png"
    assert main(["replay", str(path), "--plot", str(png), "--quiet"]) == 0
    assert png.stat().st_size > 20_000


def test_the_session_file_holds_the_whole_run(simulated):
    res, path = simulated
    s = read_session(path)
    # the board's firmware build, its limits and why it last reset are in the record
    meta = s.metadata["session"]
    assert json.loads(meta["board_json"])["build"]
    board = json.loads(meta["board_limits_json"])
    assert board["limits"]["duty_cap_permille"] == 800 and board["reset_cause"]
    assert s.complete and s.exit_status == "ok" and s.problem is None
    assert len(s.frames) == res.frames
    assert [f.index for f in s.frames] == list(range(res.frames))
    assert all(f.image_format == "jpeg" and f.data[:2] == b"\xff\xd8" for f in s.frames)
    assert len(s.of(ev.Telemetry)) > 10 and len(s.of(ev.LedEdge)) >= 4
    assert [c.measured_mm for c in s.cycles] == [c.measured_mm for c in res.cycles]
    meta = s.metadata["session"]
    assert RobotParams.from_toml_text(meta["robot_calibration_toml"]) == RobotParams()
    assert json.loads(meta["gait_json"])["period_ms"] == 3200 and meta["rig"] == "simulated"
    assert "twin_calibration_toml" in meta and meta["software"].startswith("inchworm-lab")
    # the twin's whole hidden description, to score an identification against (docs/twin.md)
    twin = json.loads(meta["twin_json"])
    assert twin["coils"]["coil"] == "lag" and twin["motion"]["motion"] == "dynamic"
    assert twin["hidden_calibration"] == json.loads(json.dumps(res.twin["hidden_calibration"]))
    # log times are capture times, in order, on the session's (epoch) clock
    t = np.array([f.t_ns for f in s.frames])
    assert np.all(np.diff(t) > 0) and t[0] > 1.5e18
    cmds = [c.name for c in s.of(ev.Command)]
    assert cmds[:2] == ["SET_GAIT", "START"] and cmds[-1] == "STOP"


@pytest.mark.skipif(not Path(RERUN).exists(), reason="the rerun CLI is not installed")
def test_rerun_accepts_the_session_and_its_replay(simulated, tmp_path):
    _, path = simulated
    check = subprocess.run([RERUN, "mcap", "check", str(path)], capture_output=True,
                           text=True, env={**os.environ, "RERUN_ANALYTICS": "0"})
    assert check.returncode == 0, check.stderr
    rrd = tmp_path / "converted.rrd"
    conv = subprocess.run([RERUN, "mcap", "convert", str(path), "-o", str(rrd)],
                          capture_output=True, text=True)
    assert conv.returncode == 0, conv.stderr
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True)
    images = [ln for ln in printed.stdout.splitlines() if "/camera/image" in ln
              and "EncodedImage:blob" in ln]
    assert images, printed.stdout[-2000:]
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(path), "--rrd", str(out), "--quiet"]) == 0
    verify = subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr


def test_replay_retracks_and_refits_to_the_same_cycles(simulated, tmp_path, capsys):
    res, path = simulated
    for how in ({"retrack": True}, {"refit": True}):
        again = replay(path, **how)
        assert again.recomputed and len(again.cycles) == 2
        for a, b in zip(again.cycles, res.cycles, strict=True):
            assert a.measured_mm == pytest.approx(b.measured_mm, abs=0.02)
            assert a.predicted_open_loop_mm == pytest.approx(b.predicted_open_loop_mm)
            assert a.twin_mm == b.twin_mm
    code = main(["replay", str(path), "--csv", str(tmp_path / "f.csv"), "--plot",
                 str(tmp_path / "f.png"), "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert code == 0 and d["result"]["complete"] and len(d["result"]["cycles"]) == 2
    rows = np.genfromtxt(tmp_path / "f.csv", delimiter=",", names=True)
    assert rows.size == res.frames and (tmp_path / "f.png").stat().st_size > 20_000


def test_a_file_cut_short_is_read_up_to_where_it_ends(simulated, tmp_path, capsys):
    _, path = simulated
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    s = read_session(cut)
    assert not s.complete and s.problem
    n = len(s.frames)
    assert 0 < n < len(read_session(path).frames)
    assert [f.index for f in s.frames] == list(range(n))  # nothing before the cut is lost
    assert main(["replay", str(cut), "--quiet"]) == 0
    assert "cut short" in capsys.readouterr().out


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    out = tmp_path / "killed.mcap"
    env = {**os.environ, "INCHWORM_LAB_HOME": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "inchworm_lab", "run", "--cycles", "100",
                             "--out", str(out), "--quiet", "--json"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while (not out.exists() or out.stat().st_size < 1_500_000) and \
                time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(np.random.default_rng().uniform(0.3, 1.5))
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    s = read_session(out)
    assert not s.complete
    frames = s.frames
    assert [f.index for f in frames] == list(range(len(frames)))
    # every frame made more than 1 s before the kill is in the file
    assert frames[-1].publish_ns >= killed_ns - 1_000_000_000, (
        (killed_ns - frames[-1].publish_ns) / 1e9)
    assert s.metadata["session"]["rig"] == "simulated"
    # and `session repair` makes it a whole file that rerun's checker accepts
    fixed = tmp_path / "repaired.mcap"
    assert main(["session", "repair", str(out), str(fixed), "--quiet"]) == 0
    r = read_session(fixed)
    assert r.whole and [f.index for f in r.frames] == [f.index for f in frames]
    check = subprocess.run([RERUN, "mcap", "check", str(fixed)], capture_output=True,
                           text=True)
    assert check.returncode == 0, check.stdout + check.stderr


def test_unplugged_board_ends_the_run_cleanly(tmp_path):
    res, path = _run(tmp_path, cycles=3, port="sim://?unplug_at_s=4.0")
    assert res.exit_status == "error" and "disconnected" in res.message
    assert not res.coils_off_confirmed and "heartbeat timeout" in res.message
    assert [c.complete for c in res.cycles] == [True, False]  # the partial cycle, flagged
    s = read_session(path)
    assert s.complete and s.exit_status == "error" and "disconnected" in \
        s.metadata["session_end"]["message"]


def test_a_board_reset_during_a_run_ends_it(tmp_path):
    """Issue 18: a reset mid-run read as success (exit ok, cycle 2 = 0.000 mm, faults=16 in the
    telemetry, no warning). Any fault the board reports ends the run, with its name."""
    res, path = _run(tmp_path, cycles=3, port="sim://?reset_at_s=5")
    assert res.exit_status == "error" and "reset" in res.message, res.message
    assert res.cycles[0].complete and not any(c.complete for c in res.cycles[1:])
    s = read_session(path)
    assert s.complete and s.exit_status == "error" and "fault" in \
        s.metadata["session_end"]["message"]
    # the session's log (foxglove.Log on /log) has the fault when the board sent it, the
    # partial cycle and the end, each an error or warning
    lines = s.of(ev.LogMessage)
    fault = next(e for e in lines if e.name == "board")
    assert fault.level == ev.ERROR and "reset" in fault.message
    tel = next(t for t in s.of(ev.Telemetry) if t.faults)
    assert fault.t_ns == tel.t_ns
    assert any(e.level == ev.WARNING and "cycle 2 ended early" in e.message for e in lines)
    assert lines[-1].level == ev.ERROR and lines[-1].message.startswith("run ended: error")
    assert "reset" in lines[-1].message


def test_a_fault_latched_before_the_run_stops_it_before_the_camera_runs(tmp_path):
    """The camera now runs before START; a board with a latched fault (it would refuse START)
    is said first, by name, not read as a fault "during cycle 1"."""
    res, path = _run(tmp_path, cycles=1, port="sim://?fault=estop")
    assert res.exit_status == "error" and "latched faults: estop" in res.message, res.message
    assert res.frames == 0 and res.coils_off_confirmed
    assert read_session(path).exit_status == "error"


def test_camera_loss_ends_the_run_with_the_coils_off(tmp_path):
    res, path = _run(tmp_path, cycles=3, scene=LAG_SCENE + "&lose_at_s=2.5")
    assert res.exit_status == "error" and "camera loss" in res.message
    assert res.coils_off_confirmed
    s = read_session(path)
    assert s.complete and s.exit_status == "error"
    assert s.of(ev.Command)[-1].name == "STOP"


def test_ctrl_c_ends_the_run_with_the_coils_off(tmp_path):
    collect = Collect(stop_after=20)
    res, path = _run(tmp_path, cycles=3, extra=(collect,))
    assert res.exit_status == "interrupted" and res.coils_off_confirmed and collect.closed
    assert read_session(path).exit_status == "interrupted"


def _busy_processes(n: int = 2) -> list[subprocess.Popen]:
    """Processes that keep a core each busy: the loaded machine of issue 18's determinism."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def test_the_simulated_rig_gives_the_same_table_under_load():
    """Issue 18: the simulated rig is deterministic whatever the load. Ten runs, with two busy
    processes beside them, give one table bit for bit (and cycle 1 measured in each: the
    camera runs before START, so frames lie before the first cycle's start)."""
    busy = _busy_processes()
    tables = []
    try:
        for _ in range(10):
            rig = SimulatedRig(RobotParams(), SceneOptions.parse("scene://?fps=10&coil=lag"),
                               "sim://")
            try:
                res = run_experiment(rig, RobotParams(), RunConfig(SHORT, 1), [])
            finally:
                rig.close()
            assert res.exit_status == "ok", res.message
            tables.append((res.frames, res.warm_up["frames"], [
                (c.cycle, c.start_ns - rig.epoch_ns, c.end_ns - rig.epoch_ns, c.measured_mm,
                 c.predicted_open_loop_mm, c.predicted_measured_a_mm, c.twin_mm, c.complete)
                for c in res.cycles]))
    finally:
        for p in busy:
            p.kill()
            p.wait()
    assert all(t == tables[0] for t in tables), tables
    (cycle,) = tables[0][2]
    assert cycle[-1] and np.isfinite(cycle[3]) and abs(cycle[3] - cycle[6]) < 0.2, cycle


def test_run_command_json_and_bad_rigs(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("INCHWORM_LAB_HOME", str(tmp_path))
    code = main(["run", "--cycles", "1", "--camera", "scene://?fps=10&coil=lag", "--period", "3.2",
                 "--rise-time", "0.5", "--actuation-time", "1", "--phase-shift", "0.5",
                 "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert code == 0 and d["exit_status"] == "ok" and len(d["cycles"]) == 1
    # the camera's run before START, in the JSON and in the table's text
    assert d["warm_up"]["frames"] == 5 and d["warm_up"]["max_lag_ms"] == 0.0
    from inchworm_lab.cli.tables import cycle_table
    from inchworm_lab.experiment.run import RunResult
    res = RunResult(**{k: d[k] for k in ("exit_status", "message", "simulated", "frames",
                                         "frames_dropped", "fits_failed", "session_s",
                                         "wall_s", "body_length_mm", "warm_up")},
                    session=None, cycles=[], predicted_open_loop_mm=[], markers_missing=0,
                    coils_off_confirmed=True)
    text = cycle_table(res)
    assert "camera before START: 5 frames over 0.40 s, the pipeline keeping up" in text
    assert Path(d["session"]).parent == tmp_path / "sessions"
    assert main(["run", "--camera", "0"]) == 2
    assert "needs --camera-calibration" in capsys.readouterr().err
    assert main(["run", "--port", "/dev/ttyACM7"]) == 2
    assert "films the simulated board only" in capsys.readouterr().err
    assert main(["run", "--camera", "scene://?fps=-3"]) == 2
    assert "fps" in capsys.readouterr().err


def _video_of(session_path: Path, out: Path, fps: float) -> Path:
    s = read_session(session_path)
    first = cv2.imdecode(np.frombuffer(s.frames[0].data, np.uint8), cv2.IMREAD_GRAYSCALE)
    w = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"MJPG"), fps,
                        (first.shape[1], first.shape[0]), False)
    for f in s.frames:
        w.write(cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_GRAYSCALE))
    w.release()
    return out


@pytest.mark.parametrize("board", ["sim://", "fil"])
def test_a_video_stands_in_for_a_camera_in_real_time(simulated, tmp_path, request, board):
    """The real-time path (capture thread, queue, drops) with a video played at its own rate
    and a board on the host clock (the simulated one, or the firmware-in-the-loop pty)."""
    if board == "fil":
        board = request.getfixturevalue("fil_port")
    _, path = simulated
    video = _video_of(path, tmp_path / "v.avi", 15.0)
    cal = SceneOptions().camera().calibration()
    rig = RealRig(board, str(video), cal)
    out = tmp_path / "rt.mcap"
    t0 = time.monotonic()
    try:
        res = run_experiment(rig, RobotParams(), RunConfig(SHORT, 1), [SessionWriter(out)], out)
    finally:
        rig.close()
    wall = time.monotonic() - t0
    assert res.exit_status == "ok", res.message
    assert res.coils_off_confirmed and not res.simulated
    # issue 18: START went out before the first frame was read, so no frame lay before cycle
    # 1's start and it was never measured; the camera now runs first
    assert [c.cycle for c in res.cycles] == [1] and np.isfinite(res.cycles[0].measured_mm)
    assert res.warm_up["frames"] >= 5 and res.warm_up["max_lag_ms"] <= 2 * 1000 / 15
    assert wall >= 3.2  # real time: the gait's cycle, not as fast as the frames decode
    assert res.frames + res.frames_dropped >= 3.2 * 15 * 0.9
    s = read_session(out)
    assert s.complete and len(s.frames) == res.frames and s.metadata["session"]["rig"] == "real"


@pytest.mark.slow
def test_cycle_1_is_measured_on_every_loaded_firmware_in_the_loop_run(simulated, tmp_path,
                                                                       request):
    """Issue 18's study: FIL_LOADED_RUNS (an environment variable; the issue's study is 20)
    runs of `run --camera VIDEO --port FIL-PTY` with two busy processes beside them, each
    ending ok with cycle 1 measured. Opt-in (about 10 s a run): the single run above is the
    suite's; `FIL_LOADED_RUNS=20 pytest tests/test_run.py -k loaded -s`."""
    if "FIL_LOADED_RUNS" not in os.environ:
        pytest.skip("the loaded study runs when FIL_LOADED_RUNS is set (e.g. 20)")
    runs = int(os.environ["FIL_LOADED_RUNS"])
    board = request.getfixturevalue("fil_port")
    _, path = simulated
    video = _video_of(path, tmp_path / "v.avi", 15.0)
    cal = SceneOptions().camera().calibration()
    busy = _busy_processes()
    outcomes = []
    try:
        for k in range(runs):
            rig = RealRig(board, str(video), cal)
            try:
                res = run_experiment(rig, RobotParams(), RunConfig(SHORT, 1), [])
            finally:
                rig.close()
            ok = (res.exit_status == "ok" and [c.cycle for c in res.cycles] == [1]
                  and np.isfinite(res.cycles[0].measured_mm))
            outcomes.append(ok)
            print(f"run {k + 1}: {res.exit_status} {res.message or ''} cycle 1 "
                  f"{res.cycles[0].measured_mm if res.cycles else '-'}", flush=True)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    print(f"cycle 1 measured on {sum(outcomes)} of {runs} loaded runs", flush=True)
    assert all(outcomes)


def test_bench_run_reports_every_stage_and_the_real_time_path(capsys):
    """Structure and accuracy only: speed is the benchmark's to report, not a test's."""
    assert main(["bench", "run", "--quick", "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    for r in d["stages"]:
        assert {"decode", "detect", "fit", "model", "log: session file"} <= set(r["stages_ms"])
        assert r["fits_ok"] == r["frames"] and r["a_rms_error"] < 2e-3
    assert [r["exit_status"] for r in d["realtime"]] == ["ok", "ok"]
    assert all(r["fits_failed"] == 0 for r in d["realtime"])


SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample-simulated.mcap"


def test_the_committed_sample_session_replays(tmp_path, capsys):
    """A session recorded by an earlier build: read, re-fitted, plotted."""
    s = read_session(SAMPLE)
    assert s.complete and s.exit_status == "ok" and len(s.cycles) == 1
    c = s.cycles[0]
    assert abs(c.measured_mm - c.twin_mm) < 0.2
    again = replay(SAMPLE, refit=True)
    assert again.cycles[0].measured_mm == pytest.approx(c.measured_mm, abs=0.02)
    assert main(["replay", str(SAMPLE), "--plot", str(tmp_path / "s.png"), "--quiet"]) == 0
    assert "complete" in capsys.readouterr().out
