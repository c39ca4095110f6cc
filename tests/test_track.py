"""End to end on the simulated scene: synth -> track -> A(t) and displacement vs truth."""

import json
import shutil

import cv2
import numpy as np
import pytest

from inchworm_lab.cli import main


def _leds(truth):
    return [",".join(f"{v:.3f}" for v in led) for led in truth["leds_px"]]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    assert main(["synth", str(out), "--cycles", "2", "--fps", "6", "--quiet", "--json"]) == 0
    return out, json.loads((out / "truth.json").read_text())


def _track(capsys, folder, truth, *extra):
    csv = folder.parent / (folder.name + ".csv")
    capsys.readouterr()
    code = main(["track", str(folder), "--fps", str(truth["fps"]), "--leds", *_leds(truth),
                 "--csv", str(csv), "--json", "--quiet", *extra])
    out = json.loads(capsys.readouterr().out)
    return code, out, np.genfromtxt(csv, delimiter=",", names=True)


def test_track_recovers_shape_and_displacement(scene, capsys):
    folder, truth = scene
    code, out, rows = _track(capsys, folder, truth)
    assert code == 0 and out["frames"] == len(truth["t_s"])
    assert out["markers_missing"] == 0 and out["fits_failed"] == 0
    a_err = np.sqrt(np.mean((rows["a_left"] - truth["a_left"]) ** 2))
    assert a_err < 3e-3
    foot_err = np.max(np.abs(rows["foot_x_mm"] - truth["foot_x_mm"]))
    assert foot_err < 0.05
    # cycles between LED-marked starts: the first complete cycle, against the model
    assert len(out["displacement_per_cycle_mm"]) == 1
    assert out["displacement_per_cycle_mm"][0] == pytest.approx(
        truth["displacement_per_cycle_mm"][0], abs=0.05)
    assert out["led_edges_s"][0] == pytest.approx(0.0, abs=1 / truth["fps"])
    assert out["dropped_frames"] == 0 and out["duplicated_frames"] == []


def test_video_time_mapped_to_board_time(scene, capsys, tmp_path):
    folder, truth = scene
    # the board saw its left LED rise at t = 0 and 12 s of its own clock, 5 s after the video
    edges = tmp_path / "edges.json"
    edges.write_text(json.dumps([5_000_000, 17_000_000]))
    code, out, _ = _track(capsys, folder, truth, "--board-edges", str(edges))
    sync = out["video_to_board_time"]
    assert code == 0 and sync["matched_edges"] == 2
    assert sync["offset_s"] == pytest.approx(5.0, abs=1 / truth["fps"])


def test_occluding_tether_is_reported_not_invented(tmp_path, capsys):
    folder = tmp_path / "tether"
    # the tether sits over the body's middle for the whole clip
    assert main(["synth", str(folder), "--cycles", "1", "--fps", "4", "--tether-x", "45",
                 "--quiet", "--json"]) == 0
    truth = json.loads((folder / "truth.json").read_text())
    code, out, rows = _track(capsys, folder, truth)
    assert code == 0 and out["markers_missing"] > 0
    ok = rows["ok"] == 1
    assert ok.mean() > 0.9
    err = np.abs(rows["a_left"][ok] - np.array(truth["a_left"])[ok])
    assert np.max(err) < 0.02


def test_black_and_duplicated_frames_do_not_crash(scene, tmp_path, capsys):
    folder, truth = scene
    bad = tmp_path / "bad"
    shutil.copytree(folder, bad)
    frames = sorted(bad.glob("frame*.png"))
    cv2.imwrite(str(frames[5]), np.zeros((480, 640), np.uint8))          # black
    cv2.imwrite(str(frames[6]), np.full((480, 640), 255, np.uint8))      # saturated
    shutil.copy(frames[9], frames[10])                                    # duplicated
    code, out, rows = _track(capsys, bad, truth)
    assert code == 0 and out["frames"] == len(frames)
    assert rows["ok"][5] == 0 and rows["ok"][6] == 0  # flagged, not invented
    assert out["fits_failed"] == 2
    assert out["duplicated_frames"] == [10]


def test_unreadable_source_is_a_clear_error(capsys, tmp_path):
    code = main(["track", str(tmp_path / "nothing.avi"), "--camera-calibration",
                 str(tmp_path / "none.toml")])
    assert code == 2 and "camera calibration not found" in capsys.readouterr().err


def test_sma_lagged_scene_is_tracked(tmp_path, capsys):
    """The coils' thermal lag (simulated board's SMA model) drives the rendered shape: the
    fitted A trails the command but is recovered against the lagged truth."""
    folder = tmp_path / "sma"
    assert main(["synth", str(folder), "--cycles", "1", "--fps", "5", "--sma", "--quiet",
                 "--json"]) == 0
    truth = json.loads((folder / "truth.json").read_text())
    assert truth["sma_lag"]
    cmd_at_2s = 0.75  # the command reaches full amplitude at the end of the 2 s ramp
    i2 = int(2.0 * truth["fps"])
    assert truth["a_left"][i2] < cmd_at_2s - 0.05  # the coil lags its command
    code, out, rows = _track(capsys, folder, truth)
    assert code == 0 and out["fits_failed"] == 0
    assert np.sqrt(np.mean((rows["a_left"] - truth["a_left"]) ** 2)) < 3e-3


def test_a_board_run_filmed_maps_video_time_to_board_time(tmp_path, capsys):
    """board run-gait --edges, a scene filmed of that run, and track --board-edges: the
    video-to-board clock, with its residual in the JSON."""
    gait = ["--rise-time", "0.3", "--actuation-time", "0.6", "--phase-shift", "0.3",
            "--period", "2.7"]
    edges = tmp_path / "edges.json"
    assert main(["board", "run-gait", "--cycles", "3", "--port", "sim://filmed", *gait,
                 "--edges", str(edges), "--json", "--quiet"]) == 0
    board = json.loads(edges.read_text())
    assert len(board["rising_edges_us"]) == 3
    scene = tmp_path / "scene"
    assert main(["synth", str(scene), "--cycles", "3", "--fps", "10", *gait, "--board-edges",
                 str(edges), "--quiet", "--json"]) == 0
    truth = json.loads((scene / "truth.json").read_text())
    capsys.readouterr()
    code = main(["track", str(scene), "--fps", "10", "--leds", *_leds(truth),
                 "--board-edges", str(edges), "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    sync = out["video_to_board_time"]
    assert code == 0 and sync["matched_edges"] >= 2
    # the video starts 0.5 s before the board's first edge
    first_s = board["rising_edges_us"][0] / 1e6
    assert sync["offset_s"] == pytest.approx(first_s - 0.5, abs=0.1)
    assert sync["residual_rms_s"] < 0.1  # within a frame at 10 fps


@pytest.mark.parametrize("color", ["green", "red", "blue"])
def test_coloured_markers_are_tracked_on_colour_frames(capsys, tmp_path, color):
    """Issue 11: a colour video of coloured markers is read in colour and fitted on the
    marker's own colour (saturation x value, linear in a marker's coverage over a grey body),
    to the grey scene's accuracy (the bounds of test_track_recovers_shape_and_displacement)."""
    folder = tmp_path / color
    assert main(["synth", str(folder), "--cycles", "2", "--fps", "4", "--quiet", "--json",
                 "--marker-color", color]) == 0
    truth = json.loads((folder / "truth.json").read_text())
    assert cv2.imread(str(folder / "frame00010.png"), cv2.IMREAD_UNCHANGED).ndim == 3
    code, out, rows = _track(capsys, folder, truth, "--color", color)
    assert code == 0 and out["frames"] == len(truth["t_s"])
    assert out["markers_missing"] == 0 and out["fits_failed"] == 0
    assert np.sqrt(np.mean((rows["a_left"] - truth["a_left"]) ** 2)) < 3e-3
    assert np.max(np.abs(rows["foot_x_mm"] - truth["foot_x_mm"])) < 0.05
    assert out["displacement_per_cycle_mm"][0] == pytest.approx(
        truth["displacement_per_cycle_mm"][0], abs=0.05)


@pytest.mark.parametrize("size,radius_px", [((640, 480), 1.5), ((640, 480), 15.0),
                                            ((1920, 1080), 1.5), ((1920, 1080), 15.0)])
def test_marker_sizes_come_from_the_robot_and_the_camera(capsys, tmp_path, paper, size,
                                                        radius_px):
    """Issue 11: markers of 1.5 to 15 px radius at 640x480 and 1920x1080 are found with the
    default options: the accepted blob areas follow from the robot calibration's
    marker_diameter_mm and the camera calibration's plane scale."""
    from inchworm_lab.camera.scene import SceneCamera, SceneStyle
    from inchworm_lab.model.gait import Trapezoid
    from inchworm_lab.model.locomotion import Locomotion
    from inchworm_lab.studies.synth import synthesize

    w, h = size
    focal = 900.0 * w / 640
    cam = SceneCamera(w, h, focal, 300.0, origin_px=(60.0 * w / 640, 330.0 * h / 480))
    px_per_mm = focal / 300.0
    marker_mm = radius_px / px_per_mm
    style = SceneStyle(marker_radius_mm=marker_mm, ss=4 if w < 1000 else 2)
    robot = paper.replace(marker_diameter_mm=2 * marker_mm)
    folder = tmp_path / "scene"
    synthesize(folder, Locomotion(robot), Trapezoid(fall_time_s=1.0).gait(), 1, 0.5, cam=cam,
               style=style)
    calib = tmp_path / "robot.toml"
    robot.to_toml(calib)
    capsys.readouterr()
    truth = json.loads((folder / "truth.json").read_text())
    code = main(["track", str(folder), "--fps", "0.5", "--robot-calibration", str(calib),
                 "--leds", *_leds(truth), "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["markers_missing"] == 0, out
    lo, hi = out["marker_area_px"]
    assert lo < np.pi * radius_px ** 2 < hi


def test_without_leds_cycles_come_from_a_and_the_last_one_is_flagged(scene, capsys,
                                                                      tmp_path):
    """Issue 11: track reports every cycle it can bound. Without --leds the cycle starts are
    where the left side's fitted A rises; the cycle the video cuts short is reported as
    partial, not dropped; frames it cannot use are counted by reason."""
    folder, truth = scene
    capsys.readouterr()
    code = main(["track", str(folder), "--fps", str(truth["fps"]), "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and [c["bounded_by"] for c in out["cycles"]] == ["A(t)", "A(t)"]
    assert out["displacement_per_cycle_mm"][0] == pytest.approx(
        truth["displacement_per_cycle_mm"][0], abs=0.05)
    first, last = out["cycles"]
    assert first["complete"] and not last["complete"]
    assert last["end_s"] == pytest.approx(truth["t_s"][-1])
    # a video that starts mid-gait: the frames before the first complete one are counted
    cut = tmp_path / "cut"
    shutil.copytree(folder, cut)
    frames = sorted(cut.glob("frame*.png"))
    for f in frames[:3]:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        img[:, : img.shape[1] // 3] = 25  # the left markers out of view
        cv2.imwrite(str(f), img)
    capsys.readouterr()
    code = main(["track", str(cut), "--fps", str(truth["fps"]), "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    # only the three cut frames are lost: in the frames after them the lit sync LEDs (not
    # given as --leds) are two blobs too many, sorted out by the shape fit
    assert code == 0 and sum(out["unusable_frames"].values()) == 3
    assert all("4 of 7 markers" in why for why in out["unusable_frames"])
