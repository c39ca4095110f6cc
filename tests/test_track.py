"""End to end on the simulated scene: synth -> track -> A(t) and displacement vs truth."""

import json
import shutil

import cv2
import numpy as np
import pytest

from inchworm_lab.cli import main
from inchworm_lab.store import write_robot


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


def test_a_tracked_video_is_a_session_file(scene, capsys, tmp_path):
    """track --session: the same frame events a live run records, which replay opens and
    re-fits to the same A(t) (one frame pipeline for both)."""
    from inchworm_lab.experiment.replay import replay
    from inchworm_lab.session.reader import read_session

    folder, truth = scene
    out = tmp_path / "tracked.mcap"
    code, _, rows = _track(capsys, folder, truth, "--session", str(out))
    assert code == 0
    s = read_session(out)
    assert s.complete and s.exit_status == "ok" and s.metadata["session"]["rig"] == "video"
    assert len(s.frames) == len(truth["t_s"])
    assert all(f.data[:2] == b"\xff\xd8" for f in s.frames)  # the frames, as JPEG
    np.testing.assert_allclose([f.a_left for f in s.frames], rows["a_left"], atol=1e-6)
    again = replay(out, refit=True)
    np.testing.assert_allclose([f.a_left for f in again.frame_events], rows["a_left"],
                               atol=1e-6)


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
    write_robot(robot, calib)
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
    code = main(["track", str(folder), "--fps", str(truth["fps"]), "--leds", "--json",
                 "--quiet"])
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
    code = main(["track", str(cut), "--fps", str(truth["fps"]), "--leds", "--json",
                 "--quiet"])
    out = json.loads(capsys.readouterr().out)
    # only the three cut frames are lost: in the frames after them the lit sync LEDs (not
    # given as --leds) are two blobs too many, sorted out by the shape fit
    assert code == 0 and sum(u["frames"] for u in out["unusable_frames"]) == 3
    (kind,) = out["unusable_frames"]  # grouped by kind (issue 18)
    assert kind["kind"] == "markers missing before the first complete frame"
    assert "4 of 7 markers" in kind["example"] and kind["worst"] == 4


def test_the_sync_leds_are_found_where_not_given(scene, capsys):
    """Issue 11: without --leds, track finds the two discs that switch as a whole; the
    cycles are then bounded by their edges as with the discs given."""
    folder, truth = scene
    code, given, _ = _track(capsys, folder, truth)
    capsys.readouterr()
    assert main(["track", str(folder), "--fps", str(truth["fps"]), "--json", "--quiet"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["leds"]["source"] == "found" and given["leds"]["source"] == "given"
    np.testing.assert_allclose(np.array(found["leds"]["discs_px"])[:, :2],
                               np.array(truth["leds_px"])[:, :2], atol=0.05)
    assert [c["bounded_by"] for c in found["cycles"]] == ["leds", "leds"]
    np.testing.assert_allclose(found["led_edges_s"], given["led_edges_s"], atol=0.02)
    assert found["displacement_per_cycle_mm"] == pytest.approx(
        given["displacement_per_cycle_mm"], abs=1e-3)


def _real_background_video(path, leds, flicker, mover=True, n=48, fps=12.0):
    """A real webcam frame (shared/data/real, very dark, JPEG) as the background of a
    synthetic MJPG video: two discs that switch together on a schedule, a lamp flicker of
    `flicker` levels over the whole frame, a bright dot moving across like a marker."""
    from pathlib import Path
    bg = cv2.imread(str(Path(__file__).parents[2] / "shared/data/real/msoro-top-view/"
                        "frame-640x480-red.jpg"))
    if bg is None:
        pytest.skip("shared/data/real is not beside the checkout")
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 480))
    for i in range(n):
        img = cv2.add(bg, np.full_like(bg, flicker if i % 2 else 0))
        if mover:  # one crossing the frame, one jiggling about its place (a round path)
            cv2.circle(img, (100 + 8 * i, 120 + 3 * i), 4, (230, 230, 230), -1, cv2.LINE_AA)
            cv2.circle(img, (300 + round(4 * np.cos(i)), 300 + round(4 * np.sin(i))), 4,
                       (230, 230, 230), -1, cv2.LINE_AA)
        for j, (x, y, r) in enumerate(leds):
            if (i // 6 + j) % 3:  # on for 12 of 18 frames, the two out of step
                cv2.circle(img, (round(x * 16), round(y * 16)), round(r * 16), (60, 255, 60),
                           -1, cv2.LINE_AA, shift=4)
        wr.write(img)
    wr.release()


def test_the_led_search_on_a_real_background_takes_no_marker_or_flicker_for_an_led(tmp_path):
    """On ground not made here (a real, dark JPEG webcam frame, re-encoded as MJPG): the two
    LEDs are found within a fraction of a pixel, through a lamp flicker of 15 levels and past
    marker-like dots (one crossing the frame, one jiggling in a round path); without the
    LEDs, neither dot is taken for one, nor a flicker of 60 levels over the whole frame."""
    from inchworm_lab.camera.sources import VideoFileSource
    from inchworm_lab.camera.sync import find_led_discs

    leds = [(412.3, 88.6, 3.5), (441.8, 90.2, 3.5)]
    video = tmp_path / "leds.avi"
    _real_background_video(video, leds, flicker=15)
    with VideoFileSource(video) as src:
        got = find_led_discs(lambda: (f.image for f in src.frames()))
    assert len(got.discs_px) == 2, got.reason
    np.testing.assert_allclose(np.array(got.discs_px)[:, :2], np.array(leds)[:, :2], atol=0.3)
    # the radius at half the step: MJPG's 4:2:0 chroma spreads a green disc by ~0.6 px
    np.testing.assert_allclose(np.array(got.discs_px)[:, 2], 3.5, atol=0.75)
    for flicker, why in ((15, "0 discs switched on and off together"),
                         (60, "no round blob changed")):
        plain = tmp_path / f"plain{flicker}.avi"
        _real_background_video(plain, [], flicker=flicker)
        with VideoFileSource(plain) as src:
            none = find_led_discs(lambda s=src: (f.image for f in s.frames()))
        assert none.discs_px == () and why in none.reason, none
        if flicker == 15:
            assert none.candidates >= 1  # the jiggling dot's round path, rejected as partial


def test_the_led_search_leaves_a_live_source_alone(scene):
    """A live camera's frames do not come again: no search (it would eat the first frames
    twice), and the result says to give the LEDs."""
    from inchworm_lab.camera.calibration import CameraCalibration
    from inchworm_lab.camera.markers import MarkerSpec
    from inchworm_lab.camera.sources import ImageFolderSource
    from inchworm_lab.model.params import RobotParams
    from inchworm_lab.studies.track_video import track_video

    folder, truth = scene

    src = ImageFolderSource(folder, truth["fps"])
    src.frame_count = None  # as a CaptureSource reports
    r = track_video(src, RobotParams(), CameraCalibration.from_toml(folder / "camera.toml"),
                    MarkerSpec.parse("bright:160", count=7))
    assert r.leds["source"] == "none" and "live source" in r.leds["finding"]
    assert r.frames == len(truth["t_s"]) and r.cycles[0].bounded_by == "A(t)"
