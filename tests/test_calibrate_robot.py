"""Calibrating a robot from three stills: stills rendered by the simulated scene from known
parameters (both sides of alpha, beta = 2, other lengths and marker layouts, sensor noise, lens
distortion known to the camera calibration), mirrored and rotated plane mappings, and the
inputs that must be refused."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from inchworm_lab.board.gait_file import read_gait
from inchworm_lab.camera.calibration import calibrate as calibrate_camera
from inchworm_lab.camera.scene import SceneCamera, SceneStyle, render
from inchworm_lab.cli import main
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.shape_fit import marker_body_points_cm
from inchworm_lab.store import read_robot
from inchworm_lab.studies.calibrate_robot import (
    RobotCalibrationError,
    _exact,
    calibrate_robot,
)

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "checkerboard-640x480"


class _Scene:
    """What the scene renderer needs of a fitter, from the exact shape model (no surrogate
    to build for every robot)."""

    def __init__(self, params: RobotParams, fractions):
        self.params = params
        self.sur = _exact(params)
        self.shape = self.sur.shape
        self.fractions = np.asarray(fractions, float)

    def body_points_mm(self, al, ar):
        return marker_body_points_cm(self.sur, self.fractions, np.array([al]),
                                     np.array([ar]))[0] * 10.0


SETS = {
    # name: robot, full actuation left/right, marker fractions, camera
    "paper": (RobotParams(), 0.70, 0.60, np.linspace(0, 1, 7), SceneCamera()),
    "below-2": (RobotParams(alpha=1.7, beta=1.8, sigma_min_cm=6.0, length_cm=8.0,
                            a_max_cm=0.7), 0.60, 0.55, np.linspace(0, 1, 7), SceneCamera()),
    # alpha > beta: each bump peaks past its middle, so a one-side still's bulge leans to the
    # other foot
    "above-2-inset": (RobotParams(alpha=3.1, beta=2.6, sigma_min_cm=7.0, length_cm=9.5,
                                  a_max_cm=0.8), 0.75, 0.70,
                      np.array([0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95]), SceneCamera()),
    "mixed-9-markers-720p": (RobotParams(alpha=1.8, beta=2.7, sigma_min_cm=5.5,
                                         length_cm=7.2, a_max_cm=0.6), 0.5, 0.58,
                             np.linspace(0, 1, 9),
                             SceneCamera(1280, 720, 1800.0, distance_mm=300.0,
                                         dist_coeffs=(-0.06, 0.08, 0.0, 0.0, 0.0),
                                         origin_px=(128.0, 500.0))),
}


def _stills(folder: Path, name: str, seed: int = 0, noise: float = 2.0):
    p, al, ar, fr, cam = SETS[name]
    folder.mkdir(parents=True, exist_ok=True)
    scene = _Scene(p, fr)
    rng = np.random.default_rng(seed)
    paths = {}
    for role, a in (("left", (al, 0.0)), ("both", (al, ar)), ("right", (0.0, ar)),
                    ("relaxed", (0.0, 0.0))):
        img, _ = render(scene, cam, SceneStyle(noise=noise), a[0], a[1], 15.0, rng=rng)
        paths[role] = folder / f"{role}.png"
        cv2.imwrite(str(paths[role]), img)
    return paths, cam.calibration()


def _fit(paths, cal, n):
    return calibrate_robot(paths["left"], paths["both"], paths["right"], cal,
                           relaxed=paths["relaxed"], n_markers=n)


@pytest.mark.parametrize("name", list(SETS))
def test_the_fit_recovers_known_robots(tmp_path, name):
    p, al, ar, fr, _ = SETS[name]
    paths, cal = _stills(tmp_path, name)
    r = _fit(paths, cal, len(fr))
    assert r.passed, r.reasons
    assert r.alpha.value == pytest.approx(p.alpha, rel=0.01)
    assert r.beta.value == pytest.approx(p.beta, rel=0.01)
    assert r.sigma_min_mm.value == pytest.approx(p.sigma_min_cm * 10, abs=0.1)
    assert r.length_mm.value == pytest.approx(p.length_cm * 10, abs=0.1)
    assert r.a_full_left.value == pytest.approx(al, rel=0.01)
    assert r.a_full_right.value == pytest.approx(ar, rel=0.01)
    assert np.allclose([f.value for f in r.marker_fractions], fr, atol=2e-3)
    assert r.rms_mm < 0.02
    # the written robot carries the fit, and the base calibration's friction
    assert r.params.marker_fractions == pytest.approx(tuple(fr), abs=2e-3)
    assert r.params.mu_high_g_per_cm_s == RobotParams().mu_high_g_per_cm_s


@pytest.mark.slow
def test_the_stated_uncertainties_cover_the_errors(tmp_path):
    """50 seeded noisy repetitions: the 2-sigma intervals of alpha, beta, sigma_min, L and
    both amplitudes cover the true errors at least 90% of the time."""
    hits, z = [], []
    for name in ("paper", "below-2"):
        p, al, ar, fr, _ = SETS[name]
        truth = np.array([p.alpha, p.beta, p.sigma_min_cm * 10, p.length_cm * 10, al, ar])
        for seed in range(25):
            paths, cal = _stills(tmp_path / f"{name}-{seed}", name, seed=100 + seed)
            r = _fit(paths, cal, len(fr))
            u = (r.alpha, r.beta, r.sigma_min_mm, r.length_mm, r.a_full_left, r.a_full_right)
            est = np.array([v.value for v in u])
            sd = np.array([v.sigma for v in u])
            hits.append(np.abs(est - truth) <= 2 * sd)
            z.append((est - truth) / sd)
    coverage = np.mean(hits, axis=0)
    rms_z = np.sqrt(np.mean(np.square(z), axis=0))
    print(f"\n2-sigma coverage over 50 repetitions (alpha, beta, sigma_min, L, a_L, a_R): "
          f"{np.round(coverage, 2).tolist()}; RMS of error/sigma {np.round(rms_z, 2).tolist()}")
    assert np.all(coverage >= 0.9)
    # ... and are not so wide as to say nothing: the detector-bias floor makes them
    # conservative (RMS error/sigma 0.25-0.5 measured), not a hundred times too wide
    assert np.all(rms_z > 0.1)


def test_jpeg_stills_through_the_lab_webcams_lens(tmp_path):
    """Stills through a lens with the distortion calibrated from the lab's real checkerboard
    views (not a lens of ours), saved as quality-75 JPEG like a webcam's, of a robot whose
    bumps lean the other way (alpha > beta)."""
    views = sorted(REAL.glob("*.png"))
    if len(views) != 20:
        pytest.skip("shared/data/real not present")
    real = calibrate_camera(views, (6, 9), 25.0)
    f = float(real.camera_matrix[0, 0])
    cam = SceneCamera(focal_px=f, distance_mm=f / 3.0,
                      dist_coeffs=tuple(float(v) for v in real.dist_coeffs.ravel()[:5]))
    p = RobotParams(alpha=2.4, beta=1.9, sigma_min_cm=6.2, length_cm=8.5, a_max_cm=0.7)
    scene, rng, paths = _Scene(p, np.linspace(0, 1, 7)), np.random.default_rng(3), {}
    for role, a in (("left", (0.65, 0)), ("both", (0.65, 0.6)), ("right", (0, 0.6)),
                    ("relaxed", (0, 0))):
        img, _ = render(scene, cam, SceneStyle(noise=3.0), *a, 15.0, rng=rng)
        paths[role] = tmp_path / f"{role}.jpg"
        cv2.imwrite(str(paths[role]), img, [cv2.IMWRITE_JPEG_QUALITY, 75])
    r = _fit(paths, cam.calibration(), 7)
    assert r.passed, r.reasons
    assert r.alpha.value == pytest.approx(2.4, rel=0.01)
    assert r.beta.value == pytest.approx(1.9, rel=0.01)
    assert r.sigma_min_mm.value == pytest.approx(62.0, abs=0.2)
    assert r.length_mm.value == pytest.approx(85.0, abs=0.2)
    assert r.a_full_left.value == pytest.approx(0.65, rel=0.01)
    assert r.a_full_right.value == pytest.approx(0.60, rel=0.01)


def test_mirrored_and_rotated_plane_mappings_give_the_same_robot(tmp_path):
    paths, cal = _stills(tmp_path, "paper")
    ref = _fit(paths, cal, 7)
    h = cal.plane_homography
    c, s = np.cos(0.7), np.sin(0.7)
    maps = {"rotated": np.array([[c, -s, 40.0], [s, c, -25.0], [0, 0, 1]]),
            "mirrored": np.diag([-1.0, 1.0, 1.0]),
            "mirrored-rotated": np.array([[-c, s, 5.0], [s, c, 9.0], [0, 0, 1]])}
    for name, m in maps.items():
        cal.plane_homography = m @ h
        r = _fit(paths, cal, 7)
        for a, b in ((r.alpha, ref.alpha), (r.beta, ref.beta),
                     (r.sigma_min_mm, ref.sigma_min_mm), (r.length_mm, ref.length_mm),
                     (r.a_full_left, ref.a_full_left), (r.a_full_right, ref.a_full_right)):
            assert a.value == pytest.approx(b.value, rel=1e-5, abs=1e-5), name


def test_a_robot_filmed_from_the_other_side(tmp_path):
    """The same stills flipped left to right (the robot walking the other way in the image):
    the left foot is found from where the left SMA's bulge leans, not from the image."""
    paths, cal = _stills(tmp_path, "paper")
    ref = _fit(paths, cal, 7)
    flipped = {}
    for role, path in paths.items():
        flipped[role] = tmp_path / f"flipped-{role}.png"
        cv2.imwrite(str(flipped[role]), cv2.flip(cv2.imread(str(path)), 1))
    # the mirrored camera: its principal point mirrored with the image, undistorted pixels
    # mirrored about x = w - 1 before the plane mapping
    w = cal.image_size[0]
    flip = np.array([[-1.0, 0, w - 1], [0, 1, 0], [0, 0, 1]])
    cal.camera_matrix = cal.camera_matrix.copy()
    cal.camera_matrix[0, 2] = w - 1 - cal.camera_matrix[0, 2]
    cal.plane_homography = cal.plane_homography @ flip
    r = _fit(flipped, cal, 7)
    assert r.passed, r.reasons
    for a, b in ((r.alpha, ref.alpha), (r.beta, ref.beta), (r.sigma_min_mm, ref.sigma_min_mm),
                 (r.length_mm, ref.length_mm)):
        assert abs(a.value - b.value) <= 3 * max(a.sigma, b.sigma)
    assert r.a_full_left.value == pytest.approx(ref.a_full_left.value, abs=3e-3)


@pytest.fixture()
def paper_stills(tmp_path):
    return _stills(tmp_path / "paper", "paper")


def test_stills_in_the_wrong_order_are_named(paper_stills):
    paths, cal = paper_stills
    with pytest.raises(RobotCalibrationError, match="another order: give them as LEFT BOTH "
                                                    "RIGHT = left.png both.png right.png"):
        calibrate_robot(paths["both"], paths["left"], paths["right"], cal,
                        relaxed=paths["relaxed"])


def test_the_wrong_marker_count_is_named(paper_stills):
    paths, cal = paper_stills
    with pytest.raises(RobotCalibrationError, match="7 markers found, 6 expected"):
        calibrate_robot(paths["left"], paths["both"], paths["right"], cal,
                        relaxed=paths["relaxed"], n_markers=6)


def test_a_side_not_actuated_as_claimed_is_named(paper_stills, tmp_path):
    paths, cal = paper_stills
    p, al, ar, fr, cam = SETS["paper"]
    # a "right" still in which only the left side is on: no robot fits it as a right-on
    # body (with either end as the left foot), the verdict says so; the command writes nothing
    img, _ = render(_Scene(p, fr), cam, SceneStyle(), 0.6, 0.0, 15.0)
    wrong = tmp_path / "right-not-on.png"
    cv2.imwrite(str(wrong), img)
    r = calibrate_robot(paths["left"], paths["both"], wrong, cal, relaxed=paths["relaxed"])
    assert not r.passed
    assert any("residual RMS" in x for x in r.reasons), r.reasons
    assert any("RIGHT the right alone" in x for x in r.reasons), r.reasons
    cam_toml, out = tmp_path / "camera.toml", tmp_path / "robot.toml"
    cal.to_toml(cam_toml)
    assert main(["calibrate", str(paths["left"]), str(paths["both"]), str(wrong), "--relaxed",
                 str(paths["relaxed"]), "--camera-calibration", str(cam_toml), "--out",
                 str(out)]) == 1
    assert not out.exists()
    # a relaxed body given as the "left" still: its feet are as far apart as relaxed
    with pytest.raises(RobotCalibrationError, match="does not show the left side actuated|"
                                                    "another order"):
        calibrate_robot(paths["relaxed"], paths["both"], paths["right"], cal,
                        relaxed=paths["relaxed"])


def test_a_camera_without_a_plane_mapping_is_refused(paper_stills):
    paths, cal = paper_stills
    cal.plane_homography = None
    with pytest.raises(RobotCalibrationError, match="no locomotion-plane mapping"):
        _fit(paths, cal, 7)


def test_an_inconsistent_length_and_other_sizes_are_refused(paper_stills, tmp_path):
    paths, cal = paper_stills
    with pytest.raises(RobotCalibrationError, match="shorter than the body"):
        calibrate_robot(paths["left"], paths["both"], paths["right"], cal, length_mm=60.0)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(paths["right"])), (320, 240)))
    with pytest.raises(RobotCalibrationError, match="differ in size"):
        calibrate_robot(paths["left"], paths["both"], small, cal, relaxed=paths["relaxed"])


def test_the_command_writes_a_robot_the_other_commands_read(tmp_path, capsys):
    """The documented path: `synth --stills`, then `calibrate` on what it wrote."""
    folder = tmp_path / "stills"
    assert main(["synth", str(folder), "--stills", "--quiet"]) == 0
    assert "inchworm-lab calibrate" in capsys.readouterr().out
    paths = {r: folder / f"{r}.png" for r in ("left", "both", "right", "relaxed")}
    cam = folder / "camera.toml"
    out, png = tmp_path / "robot.toml", tmp_path / "fit.png"
    code = main(["calibrate", str(paths["left"]), str(paths["both"]), str(paths["right"]),
                 "--relaxed", str(paths["relaxed"]), "--camera-calibration", str(cam),
                 "--out", str(out), "--plot", str(png), "--json", "--quiet"])
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert code == 0 and d["calibration"]["passed"] and Path(d["output"]) == out
    robot = read_robot(out)
    assert robot.alpha == pytest.approx(2.0, rel=0.01) and len(robot.marker_fractions) == 7
    assert png.stat().st_size > 20_000
    assert main(["shape", "--a-left", "0.3", "--a-right", "0.2", "--robot-calibration",
                 str(out), "--quiet"]) == 0
    # stills that cannot be fitted write nothing
    out2 = tmp_path / "none.toml"
    code = main(["calibrate", str(paths["both"]), str(paths["left"]), str(paths["right"]),
                 "--relaxed", str(paths["relaxed"]), "--camera-calibration", str(cam),
                 "--out", str(out2)])
    assert code == 2 and not out2.exists() and "another order" in capsys.readouterr().err


@pytest.mark.parametrize("side", ["left", "both", "right"])
def test_the_stills_gait_files_hold_the_side_they_name(side):
    g = read_gait(Path(__file__).resolve().parents[1] / "calibration" / f"stills-{side}-on.toml")
    on = (g.left.duty_permille > 0, g.right.duty_permille > 0)
    assert on == {"left": (True, False), "both": (True, True), "right": (False, True)}[side]
    for s in (g.left, g.right):
        assert s.on_ms <= 8000 and s.rise_ms < s.on_ms and s.duty_permille in (0, 800)
    assert g.period_ms - max(g.left.on_ms, g.right.on_ms) >= 1000   # the coils cool


def test_the_fits_memo_gives_what_evaluating_afresh_gives(monkeypatch):
    """The residual and the Jacobian through the fit's memo (a residual and then the
    Jacobian at one point, then another point, then the first again) equal the same calls
    with nothing remembered, to the bit; a vector changed after its call is not mistaken for
    the one remembered; the memo stays bounded."""
    import inchworm_lab.studies.calibrate_robot as cr
    p = RobotParams()
    k, roles = 7, ["left", "both", "right", "relaxed"]
    th0 = np.r_[2.0, 2.3, p.sigma_min_cm * 10 * 0.9, p.length_cm * 10, 0.8, 0.7,
                np.linspace(0, 1, k), np.tile([1.0, 2.0, 0.05], len(roles))]
    rng = np.random.default_rng(3)
    meas = {r: rng.normal(size=(k, 2)) * 30 for r in roles}
    points = [th0, th0 + np.r_[0.01, -0.02, 0.3, 0.1, -0.05, 0.02, np.zeros(k + 12)], th0]

    def calls(memo_on):
        if not memo_on:
            monkeypatch.setattr(cr, "_memo", lambda lay, key, make: make())
        lay = cr._Layout(k, roles, True)
        out = []
        for th in points:
            th = th.copy()
            out.append(cr._residual(th, lay, p, th0[3], meas))
            out.append(cr._jacobian(th, lay, p, th0[3], meas))
            th[:6] += 0.05  # changed in place after the calls
            out.append(cr._residual(th, lay, p, th0[3], meas))
            assert len(lay.memo) <= cr.MEMO_SIZE
        monkeypatch.undo()
        return out

    fresh, remembered = calls(False), calls(True)
    for a, b in zip(fresh, remembered, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(fresh[0], fresh[2])  # the changed vector's residual differs
    assert np.any(fresh[1][:, 5] != 0) and np.any(fresh[1][:, 4] != fresh[1][:, 5])
