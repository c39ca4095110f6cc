"""Issue 18: which side of the locomotion plane is the ground comes from the data, not from the
camera calibration's plane mapping; too many frames not fitted is an error; the reasons for
frames not used are grouped by kind.

The video here is not the project's scene: it is drawn with OpenCV's own primitives
(cv2.polylines for the body, cv2.circle for seven markers and two sync LEDs) along a gait path
chosen here (A_L, A_R and the left foot's x per cycle, a known 2 mm per cycle), encoded as MJPG
in an .avi. The markers sit where the robot's beta shape puts them (the fit's model), so a
mapping the right way up fits every frame; the same video is tracked with the mapping's height
axis up, mirrored (down, as a checkerboard read top-down gives it), and with the image turned
by 90 degrees and the mapping turned with it.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from inchworm_lab.camera.calibration import CameraCalibration
from inchworm_lab.camera.ground import (
    DECIDE_FRAMES,
    MIN_BULGE_SHARE,
    GroundError,
    GroundFinder,
    chord_bulge,
    oriented,
)
from inchworm_lab.camera.track import group_unused, unused_kind
from inchworm_lab.cli import main
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.shape_fit import marker_body_points_cm, marker_fractions
from inchworm_lab.store import load_surrogate

W, H = 640, 480
FPS = 30.0
PERIOD_S = 2.0
CYCLES = 3
LEAD_S = 0.5                # the body lies flat this long before the first cycle
STEP_MM = 2.0               # the left foot's advance per cycle
PX_PER_MM = 5.0
ORIGIN_PX = (60.0, 330.0)   # where the plane's (0, 0) is, the ground line at y = 330 px
A_PEAK_CM = 0.5
LEDS = ((40.0, 40.0, 10.0), (600.0, 40.0, 10.0))
#: the same fits in every orientation: A within this (cm; 0.2% of the 0.5 cm peak) on every
#: frame, the displacement per cycle within 0.01 mm (the issue's bound)
A_TOL_CM = 1e-3
DISPLACEMENT_TOL_MM = 0.01


def _bump(u, a, b):
    """0 outside [a, b], a sin^2 hump inside."""
    v = np.clip((u - a) / (b - a), 0.0, 1.0)
    return np.sin(np.pi * v) ** 2


def gait_path(t_s: np.ndarray) -> dict:
    """The path drawn: per cycle the left side rises and falls, then the right, and the left
    foot advances STEP_MM in between (smoothly); before the first cycle the body lies flat."""
    k = np.floor((t_s - LEAD_S) / PERIOD_S)
    u = (t_s - LEAD_S) / PERIOD_S - k
    on = t_s >= LEAD_S
    a_left = np.where(on, A_PEAK_CM * _bump(u, 0.05, 0.55), 0.0)
    a_right = np.where(on, A_PEAK_CM * _bump(u, 0.35, 0.85), 0.0)
    ramp = np.clip((u - 0.2) / 0.6, 0.0, 1.0)
    foot = 10.0 + STEP_MM * np.where(on, k + ramp * ramp * (3 - 2 * ramp), 0.0)
    led_left = on & (u < 0.5)
    return {"a_left": a_left, "a_right": a_right, "foot_x_mm": foot, "led_left": led_left,
            "led_right": on & ~led_left}


def _to_px(xz_mm: np.ndarray) -> np.ndarray:
    return np.column_stack([ORIGIN_PX[0] + PX_PER_MM * xz_mm[:, 0],
                            ORIGIN_PX[1] - PX_PER_MM * xz_mm[:, 1]])


def _rotate_px(px: np.ndarray) -> np.ndarray:
    """Where a pixel of the upright image lies once cv2.rotate turns it clockwise."""
    return np.column_stack([H - 1 - px[:, 1], px[:, 0]])


def write_gait_video(path, rotate: bool = False, marker_bgr=(235, 235, 235)) -> dict:
    """The gait video (MJPG .avi), drawn with OpenCV primitives only; returns its truth."""
    robot = RobotParams()
    sur = load_surrogate(robot)
    fractions = marker_fractions(robot, 7)
    n = int(round((LEAD_S + CYCLES * PERIOD_S + 0.3) * FPS))
    t = np.arange(n) / FPS
    truth = gait_path(t)
    size = (H, W) if rotate else (W, H)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), FPS, size)
    assert writer.isOpened()
    sh = 4  # sub-pixel drawing: coordinates in 1/16 px
    for i in range(n):
        al, ar, x0 = truth["a_left"][i], truth["a_right"][i], truth["foot_x_mm"][i]
        img = np.full((H, W, 3), 25, np.uint8)
        d = float(sur.delta_lambda(al, ar))
        sig = np.linspace(0.0, robot.sigma_min_cm + d, 80)
        body = np.column_stack([sig, sur.shape.height(sig, al, ar, d)]) * 10.0 + [x0, 0.0]
        markers = marker_body_points_cm(sur, fractions, np.array([al]),
                                        np.array([ar]))[0] * 10.0 + [x0, 0.0]
        pts = np.round(_to_px(body) * 16).astype(np.int32)
        cv2.polylines(img, [pts], False, (90, 90, 90), int(3.0 * PX_PER_MM), cv2.LINE_AA,
                      shift=sh)
        for x, y in _to_px(markers):
            cv2.circle(img, (int(round(x * 16)), int(round(y * 16))),
                       int(round(robot.marker_diameter_mm / 2 * PX_PER_MM * 16)),
                       marker_bgr, -1, cv2.LINE_AA, shift=sh)
        for (x, y, r), lit in zip(LEDS, (truth["led_left"][i], truth["led_right"][i]),
                                  strict=True):
            cv2.circle(img, (int(x), int(y)), int(r), (250, 250, 250) if lit else (40, 40, 40),
                       -1, cv2.LINE_AA)
        writer.write(cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE) if rotate else img)
    writer.release()
    truth["t_s"] = t
    starts = LEAD_S + PERIOD_S * np.arange(CYCLES)
    truth["displacement_per_cycle_mm"] = [STEP_MM] * CYCLES
    truth["cycle_starts_s"] = starts
    return truth


def plane_mapping(flip_height: bool = False, rotate: bool = False, flip_x: bool = False
                  ) -> np.ndarray:
    """Pixels -> plane mm of the video: x along the ground, the height axis up (or, flipped,
    into the ground); for the turned image, the same plane through the turned pixels."""
    s, (ox, oy) = PX_PER_MM, ORIGIN_PX
    h = np.array([[1 / s, 0.0, -ox / s], [0.0, -1 / s, oy / s], [0.0, 0.0, 1.0]])
    h = np.diag([-1.0 if flip_x else 1.0, -1.0 if flip_height else 1.0, 1.0]) @ h
    if rotate:  # a turned pixel (x', y') came from (y', H - 1 - x')
        h = h @ np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, H - 1.0], [0.0, 0.0, 1.0]])
    return h


def write_calibration(path, flip_height: bool = False, rotate: bool = False,
                      flip_x: bool = False) -> None:
    w, h = (H, W) if rotate else (W, H)
    k = np.array([[800.0, 0.0, w / 2], [0.0, 800.0, h / 2], [0.0, 0.0, 1.0]])
    CameraCalibration((w, h), k, np.zeros(5), 0.0, {}, [], {}, (9, 6), 10.0,
                      plane_mapping(flip_height, rotate, flip_x), "drawn").to_toml(path)


def leds_arg(rotate: bool) -> list[str]:
    out = []
    for x, y, r in LEDS:
        if rotate:
            (x, y), = _rotate_px(np.array([[x, y]]))
        out.append(f"{x:.1f},{y:.1f},{r:.1f}")
    return out


def track(capsys, tmp_path, video, name, *extra, flip=False, rotate=False, flip_x=False):
    cal = tmp_path / f"{name}.toml"
    write_calibration(cal, flip, rotate, flip_x)
    csv = tmp_path / f"{name}.csv"
    capsys.readouterr()
    code = main(["track", str(video), "--camera-calibration", str(cal), "--leds",
                 *leds_arg(rotate), "--csv", str(csv), "--json", "--quiet", *extra])
    cap = capsys.readouterr()
    out = json.loads(cap.out) if cap.out.strip() else None
    rows = np.genfromtxt(csv, delimiter=",", names=True) if csv.exists() else None
    return code, out, rows, cap.err


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("drawn")
    upright, turned = folder / "gait.avi", folder / "gait-turned.avi"
    return upright, turned, write_gait_video(upright), write_gait_video(turned, rotate=True)


@pytest.fixture(scope="module")
def tracked(videos, tmp_path_factory):
    """The video tracked in each orientation (each once: they are compared pairwise)."""
    upright, turned, truth, _ = videos
    folder = tmp_path_factory.mktemp("tracked")
    out = {}

    import contextlib
    import io
    for name, video, flip, rot in (("up", upright, False, False),
                                   ("down", upright, True, False),
                                   ("turned", turned, False, True),
                                   ("turned-down", turned, True, True)):
        cal = folder / f"{name}.toml"
        write_calibration(cal, flip, rot)
        csv = folder / f"{name}.csv"
        so, se = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            code = main(["track", str(video), "--camera-calibration", str(cal), "--leds",
                         *leds_arg(rot), "--csv", str(csv), "--json", "--quiet"])
        out[name] = (code, json.loads(so.getvalue()), np.genfromtxt(csv, delimiter=",",
                                                                   names=True), se.getvalue())
    return out, truth


def test_the_drawn_video_is_measured_right_way_up(tracked):
    """The reference: the mapping the right way up fits every frame, and measures the path
    drawn (2 mm per cycle) and its A(t)."""
    out, truth = tracked
    code, res, rows, err = out["up"]
    assert code == 0, err
    assert res["fits_failed"] == 0 and res["too_many_unfitted"] is False
    assert res["ground"]["decided"] and res["ground"]["flipped"] is False
    assert res["ground"]["source"] == "data"
    assert res["displacement_per_cycle_mm"] == pytest.approx(
        truth["displacement_per_cycle_mm"], abs=0.05)
    assert np.max(np.abs(rows["a_left"] - truth["a_left"])) < 0.01
    assert np.max(np.abs(rows["foot_x_mm"] - truth["foot_x_mm"])) < 0.1


@pytest.mark.parametrize("name", ["down", "turned", "turned-down"])
def test_a_mirrored_or_turned_mapping_gives_the_same_result(tracked, name):
    """Issue 18, done when: the height axis up, down and turned by 90 degrees give the same
    displacement per cycle (within 0.01 mm) and the same fits (A within 1e-3 cm on every
    frame; the turned video is encoded anew, so its pixels differ by the JPEG's rounding)."""
    out, _ = tracked
    _, ref, ref_rows, _ = out["up"]
    code, res, rows, err = out[name]
    assert code == 0, err
    assert res["fits_failed"] == 0 and res["frames"] == ref["frames"]
    assert res["ground"]["flipped"] is name.endswith("down")
    assert res["ground"]["agreeing"] == res["ground"]["bent_frames"] >= DECIDE_FRAMES
    assert len(res["displacement_per_cycle_mm"]) == len(ref["displacement_per_cycle_mm"])
    assert np.max(np.abs(np.subtract(res["displacement_per_cycle_mm"],
                                     ref["displacement_per_cycle_mm"]))) < DISPLACEMENT_TOL_MM
    for col in ("a_left", "a_right"):
        assert np.max(np.abs(rows[col] - ref_rows[col])) < A_TOL_CM, col
    assert np.max(np.abs(rows["foot_x_mm"] - ref_rows["foot_x_mm"])) < DISPLACEMENT_TOL_MM
    assert np.array_equal(rows["ok"], ref_rows["ok"])
    if name == "down":  # the same pixels, the mapping flipped and flipped back: exactly equal
        assert np.array_equal(rows["a_left"], ref_rows["a_left"])
        assert res["displacement_per_cycle_mm"] == ref["displacement_per_cycle_mm"]


def test_the_mapping_as_given_fails_the_check(videos, tmp_path, capsys):
    """The old behaviour (the height axis down taken as it is, --height-axis up) fits the body
    bending into the ground: most frames fail, and track says so with exit status 3, a
    warning, `too_many_unfitted`, and the reasons grouped by kind."""
    upright, _, _, _ = videos
    code, res, _, err = track(capsys, tmp_path, upright, "as-given", "--height-axis", "up",
                              flip=True)
    assert code == 3
    assert res["too_many_unfitted"] is True and res["fits_failed"] > 0.05 * res["frames"]
    assert res["unfitted_share"] == pytest.approx(res["fits_failed"] / res["frames"])
    assert "warning:" in err and "could not be fitted" in err
    assert res["ground"]["source"] == "given" and res["ground"]["flipped"] is False
    kinds = {u["kind"]: u for u in res["unusable_frames"]}
    assert "residual RMS above 1.0 mm" in kinds, kinds
    assert sum(u["frames"] for u in res["unusable_frames"]) == res["fits_failed"]
    assert kinds["residual RMS above 1.0 mm"]["worst"] > 1.0
    # and --max-unfitted 100 lets it through with the numbers as they are
    code, res, _, err = track(capsys, tmp_path, upright, "allowed", "--height-axis", "up",
                              "--max-unfitted", "100", flip=True)
    assert code == 0 and res["too_many_unfitted"] is False and "warning" not in err


def test_the_data_decides_a_given_height_axis_down_too(videos, tmp_path, capsys, tracked):
    """--height-axis down on the flipped mapping is the same as finding it."""
    upright, _, _, _ = videos
    out, _ = tracked
    code, res, rows, err = track(capsys, tmp_path, upright, "given-down", "--height-axis",
                                 "down", flip=True)
    assert code == 0, err
    assert res["ground"]["source"] == "given" and res["ground"]["flipped"] is True
    assert res["displacement_per_cycle_mm"] == pytest.approx(
        out["up"][1]["displacement_per_cycle_mm"], abs=1e-9)


def test_a_colour_video_of_green_markers_too(tmp_path, capsys):
    """The issue's case: a colour gait video, its markers green (read in colour, --color
    green), the mapping's height axis down: found, and the same as the right way up."""
    video = tmp_path / "green.avi"
    truth = write_gait_video(video, marker_bgr=(40, 200, 40))
    _, up, _, _ = track(capsys, tmp_path, video, "green-up", "--color", "green")
    code, down, _, err = track(capsys, tmp_path, video, "green-down", "--color", "green",
                               flip=True)
    assert code == 0, err
    assert up["fits_failed"] == down["fits_failed"] == 0 and down["ground"]["flipped"]
    assert down["displacement_per_cycle_mm"] == up["displacement_per_cycle_mm"]
    assert up["displacement_per_cycle_mm"] == pytest.approx(
        truth["displacement_per_cycle_mm"], abs=0.05)


def test_the_mapping_x_axis_names_the_feet(videos, tmp_path, capsys, tracked):
    """What the data does not decide: the mapping's x sign. Its x axis run the other way, the
    left foot is the end at its lower x (the drawn right foot), and the robot is measured as
    its mirror image: the sides' A swapped, the displacement along that x (negative)."""
    upright, _, _, _ = videos
    out, _ = tracked
    _, ref, ref_rows, _ = out["up"]
    code, res, rows, err = track(capsys, tmp_path, upright, "x-mirrored", flip_x=True)
    assert code == 0, err
    assert res["fits_failed"] == 0 and res["ground"]["flipped"] is False
    assert np.max(np.abs(rows["a_left"] - ref_rows["a_right"])) < A_TOL_CM
    assert np.max(np.abs(rows["a_right"] - ref_rows["a_left"])) < A_TOL_CM
    assert np.max(np.abs(np.add(res["displacement_per_cycle_mm"],
                                ref["displacement_per_cycle_mm"]))) < DISPLACEMENT_TOL_MM


def test_a_body_that_never_bends_is_refused_with_the_fix(tmp_path, capsys):
    """Flat in every frame: the data cannot decide, and track says how to give it."""
    video = tmp_path / "flat.avi"
    robot = RobotParams()
    sur = load_surrogate(robot)
    fr = marker_fractions(robot, 7)
    wr = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), FPS, (W, H))
    for i in range(20):
        img = np.full((H, W, 3), 25, np.uint8)
        m = marker_body_points_cm(sur, fr, np.array([0.0]), np.array([0.0]))[0] * 10 + [
            10.0 + 0.05 * i, 0.0]
        for x, y in _to_px(m):
            cv2.circle(img, (int(round(x * 16)), int(round(y * 16))), 80, (235, 235, 235), -1,
                       cv2.LINE_AA, shift=4)
        wr.write(img)
    wr.release()
    code, res, _, err = track(capsys, tmp_path, video, "flat")
    assert code == 2 and res is None
    assert "lies flat" in err and "--height-axis" in err


# -- the pure parts --------------------------------------------------------------------------
@given(st.floats(-math.pi / 4, math.pi / 4), st.floats(0.3, 8.0), st.floats(-50, 50),
       st.floats(-50, 50))
def test_the_bulge_follows_the_body_through_any_rotation_and_mirror(theta, height, x, y):
    """A body bending to +y of its chord, turned and moved anywhere: the bulge is positive
    and the same size; mirrored top to bottom, negative."""
    u = np.linspace(0.0, 1.0, 7)
    body = np.column_stack([60.0 * u, height * np.sin(np.pi * u) ** 2])
    c, s = math.cos(theta), math.sin(theta)
    placed = body @ np.array([[c, s], [-s, c]]) + [x, y]
    ref = chord_bulge(body).bulge_mm
    assert ref > 0
    assert chord_bulge(placed).bulge_mm == pytest.approx(ref, rel=1e-9, abs=1e-9)
    assert chord_bulge(placed * [1, -1]).bulge_mm == pytest.approx(-ref, rel=1e-9, abs=1e-9)


def test_the_finder_waits_for_bent_frames_and_decides_once_they_agree():
    u = np.linspace(0.0, 1.0, 7)
    flat = np.column_stack([60.0 * u, np.zeros(7)])
    bent = np.column_stack([60.0 * u, -4.0 * np.sin(np.pi * u) ** 2])  # bends to -y
    f = GroundFinder(hold_frames=50)
    for _ in range(10):
        assert f.add(flat) is None
    assert f.add(None) is None  # a frame with a marker missing says nothing
    # just under the threshold is not bent
    slight = bent * [1.0, 0.9 * MIN_BULGE_SHARE * 60.0 / abs(chord_bulge(bent).bulge_mm)]
    assert f.add(slight) is None and not f.down
    decision = None
    for _ in range(DECIDE_FRAMES):
        decision = f.add(bent)
    assert decision is not None and decision.flipped and decision.source == "data"
    assert decision.bent_frames == decision.agreeing == DECIDE_FRAMES
    assert decision.frames_seen == 12 + DECIDE_FRAMES
    assert decision.median_bulge_mm == pytest.approx(-chord_bulge(bent).bulge_mm)


def test_the_finder_refuses_after_its_frames_and_on_mixed_evidence():
    u = np.linspace(0.0, 1.0, 7)
    flat = np.column_stack([60.0 * u, np.zeros(7)])
    f = GroundFinder(hold_frames=5)
    for _ in range(4):
        f.add(flat)
    with pytest.raises(GroundError, match="lies flat.*--height-axis"):
        f.add(flat)
    up = np.column_stack([60.0 * u, 4.0 * np.sin(np.pi * u) ** 2])
    f = GroundFinder(hold_frames=6)
    for p in (up, up * [1, -1], up, up * [1, -1], up):
        assert f.add(p) is None
    with pytest.raises(GroundError, match="both sides"):
        f.add(up * [1, -1])


def test_a_body_across_the_mapping_x_axis_is_refused():
    """The mapping's x axis must run along the ground (the displacement is measured on it)."""
    u = np.linspace(0.0, 1.0, 7)
    body = np.column_stack([60.0 * u, 4.0 * np.sin(np.pi * u) ** 2])
    steep = body @ np.array([[0.5, 0.866], [-0.866, 0.5]])  # turned by 60 degrees
    f = GroundFinder()
    with pytest.raises(GroundError, match="60 degrees"):
        for _ in range(DECIDE_FRAMES):
            f.add(steep)


def test_oriented_flips_only_the_height_axis():
    cal = CameraCalibration((W, H), np.eye(3), np.zeros(5), 0.0, {}, [], {}, (9, 6), 10.0,
                            plane_mapping())
    from inchworm_lab.camera.ground import GroundOrientation
    px = np.array([[100.0, 200.0], [300.5, 50.25]])
    flipped = oriented(cal, GroundOrientation(True, "data"))
    assert np.array_equal(flipped.pixels_to_plane_mm(px),
                          cal.pixels_to_plane_mm(px) * [1, -1])
    assert oriented(cal, GroundOrientation(False, "data")) is cal
    assert np.allclose(flipped.plane_mm_to_pixels(flipped.pixels_to_plane_mm(px)), px)


def test_reasons_are_grouped_by_kind():
    reasons = ([f"residual RMS {v:.3g} mm above 1.0" for v in (1.2, 3.21, 1.05, 2.5)]
               + ["only 2 markers seen (need 3)", "only 0 markers seen (need 3)"]
               + ["4 of 7 markers before the first complete frame"] * 3
               + ["something new happened at 12 px"])
    groups = group_unused(reasons)
    assert [(g.kind, g.frames) for g in groups] == [
        ("residual RMS above 1.0 mm", 4), ("markers missing before the first complete frame",
                                           3),
        ("fewer than 3 markers seen", 2), ("something new happened at N px", 1)]
    assert groups[0].worst == pytest.approx(3.21)
    assert str(groups[0]) == "residual RMS above 1.0 mm: 4 frames (max 3.21 mm)"
    assert groups[2].worst == 0 and "fewest 0 markers" in str(groups[2])
    assert unused_kind("residual RMS nan mm above 1.0")[0] == "residual RMS above 1.0 mm"
    assert sum(g.frames for g in groups) == len(reasons)


# -- a live run ------------------------------------------------------------------------------
def _simulated_run(tmp_path, flip: bool, **cfg):
    """Two short cycles on the simulated rig, its plane mapping flipped where asked (as a
    checkerboard read top-down gives it)."""
    from inchworm_lab.camera.ground import GroundOrientation
    from inchworm_lab.experiment.rig import SceneOptions, SimulatedRig
    from inchworm_lab.experiment.run import RunConfig, run_experiment
    from inchworm_lab.model.command import GaitCommand
    from inchworm_lab.session.writer import SessionWriter

    gait = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500,
                                 period_ms=3200, duty_permille=750)
    # the lag coils: this short gait barely warms the default thermal ones (docs/twin.md)
    rig = SimulatedRig(RobotParams(), SceneOptions.parse("scene://?fps=15&coil=lag"),
                       "sim://")
    if flip:
        rig.calibration = oriented(rig.calibration, GroundOrientation(True, "given"))
    path = tmp_path / "session.mcap"
    try:
        res = run_experiment(rig, RobotParams(), RunConfig(gait, 2, **cfg),
                             [SessionWriter(path)], path)
    finally:
        rig.close()
    return res, path


def test_a_run_finds_the_ground_from_the_data(tmp_path):
    """A run whose plane mapping points into the ground finds it, flips it, and measures the
    hidden twin as a run the right way up does (test_run.py's bound); the session's end record
    says what was decided, and replay --refit decides the same from the recorded markers."""
    from inchworm_lab.experiment.replay import replay
    from inchworm_lab.session.reader import read_session

    res, path = _simulated_run(tmp_path, flip=True)
    assert res.exit_status == "ok", res.message
    assert res.ground["decided"] and res.ground["flipped"] and res.ground["source"] == "data"
    assert res.fits_failed == 0 and not res.too_many_unfitted
    assert [c.complete for c in res.cycles] == [True, True]
    for c in res.cycles:
        assert abs(c.measured_mm - c.twin_mm) < 0.2, c
    s = read_session(path)
    assert len(s.frames) == res.frames  # the frames held back went to the file too
    recorded = json.loads(s.metadata["session_end"]["ground_json"])
    assert recorded["flipped"] is True and recorded["bent_frames"] >= DECIDE_FRAMES
    again = replay(path, refit=True)
    assert again.fits_failed == 0
    assert [c.measured_mm for c in again.cycles] == pytest.approx(
        [c.measured_mm for c in res.cycles], abs=1e-6)


def test_a_run_with_the_mapping_taken_as_given_is_an_error(tmp_path):
    """The old behaviour (the flipped mapping taken as it is): most frames fail, and the run's
    status says so (not "ok") with the reasons grouped; allowed with max_unfitted_share 1."""
    res, path = _simulated_run(tmp_path, flip=True, height_axis="up")
    assert res.exit_status == "error" and "could not be fitted" in res.message, res.message
    assert res.too_many_unfitted and res.fits_failed > 0.05 * res.frames
    assert res.unusable_frames[0].kind == "residual RMS above 1.0 mm"
    assert sum(u.frames for u in res.unusable_frames) == res.fits_failed
    (tmp_path / "allowed").mkdir()
    res, _ = _simulated_run(tmp_path / "allowed", flip=True, height_axis="up",
                            max_unfitted_share=1.0)
    assert not res.too_many_unfitted and "could not be fitted" not in res.message


@pytest.mark.parametrize("argv,why", [
    (["track", "{video}", "--height-axis", "sideways"], "invalid choice"),
    (["track", "{video}", "--max-unfitted", "150"], "--max-unfitted"),
    (["run", "--max-unfitted", "-1"], "--max-unfitted"),
    (["run", "--height-axis", "left"], "invalid choice"),
])
def test_bad_ground_options_are_one_line_errors(argv, why, tmp_path, capsys):
    video = tmp_path / "v.avi"
    video.write_bytes(b"")
    capsys.readouterr()
    code = main([a.format(video=video) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and why in err


@given(st.lists(st.floats(1.0001, 1e3), min_size=1, max_size=40),
       st.integers(0, 2), st.integers(0, 5))
def test_grouping_keeps_every_frame_and_the_worst(residuals, missing, few):
    reasons = ([f"residual RMS {v:.3g} mm above 1.0" for v in residuals]
               + ["only 1 markers seen (need 3)"] * missing
               + [f"{k} of 7 markers before the first complete frame" for k in range(few)])
    groups = {g.kind: g for g in group_unused(reasons)}
    assert sum(g.frames for g in groups.values()) == len(reasons)
    rms = groups["residual RMS above 1.0 mm"]
    assert rms.frames == len(residuals)
    assert rms.worst == max(float(f"{v:.3g}") for v in residuals)
    if few:
        assert groups["markers missing before the first complete frame"].worst == 0
    assert len(groups) == 1 + (missing > 0) + (few > 0)
