"""The robot as a Cosserat rod (experiment/rod.py, docs/rod.md): its parameters, its
mechanics against closed forms, the simulated camera filming it, and the recorded rod
sessions replayed (these need no PyElastica)."""

from __future__ import annotations

import builtins
from pathlib import Path

import numpy as np
import pytest

from inchworm_lab.cli import main
from inchworm_lab.errors import InchwormError, UsageError
from inchworm_lab.experiment import rod as rodmod
from inchworm_lab.experiment.replay import replay
from inchworm_lab.experiment.rig import SceneOptions
from inchworm_lab.experiment.rod import RodError, RodParams, RodUnavailable
from inchworm_lab.model.params import RobotParams
from inchworm_lab.session.reader import read_session

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
CALIBRATION = Path(__file__).resolve().parents[1] / "calibration"
ROD_SESSIONS = {"forward": RECORDINGS / "rod-forward.mcap",
                "reverse": RECORDINGS / "rod-reverse.mcap"}
needs_elastica = pytest.mark.skipif(not rodmod.available(),
                                    reason="the rod needs PyElastica: pip install -e '.[rod]'")


# -- without PyElastica --------------------------------------------------------------------

def test_the_rod_without_pyelastica_is_one_line_naming_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_elastica(name, *args, **kwargs):
        if name == "elastica" or name.startswith("elastica."):
            raise ImportError("No module named 'elastica'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_elastica)
    with pytest.raises(RodUnavailable) as e:
        rodmod.Rod(RodParams(), (0.68, 0.655), np.linspace(0, 1, 7))
    assert isinstance(e.value, InchwormError) and "\n" not in str(e.value)
    assert ".[rod]" in str(e.value)
    assert not rodmod.available()


def test_rod_params_of_the_calibration():
    robot = RobotParams()
    p = RodParams.of(robot)
    assert p.length_mm == pytest.approx(robot.length_cm * 10)
    assert p.rho0_g_per_cm == robot.rho0_g_per_cm
    assert p.mass_g == pytest.approx(42.72)
    assert p.mu_body == (robot.coulomb_mu_high,) * 2 and p.mu_dfm == (robot.coulomb_mu_low,) * 2
    r = RodParams.of(robot, dfm="ratchet")  # slides forward on the low coefficient only
    assert r.mu_dfm == (robot.coulomb_mu_low, robot.coulomb_mu_high)
    # the whole section at silicone's density: 4.5 cm^2 for 4.8 g/cm
    assert p.section_area_m2 * 1e4 == pytest.approx(4.486, abs=1e-3)


@pytest.mark.parametrize("bad", [{"elements": 3}, {"dt_us": 0.0}, {"coil_left": (0.6, 0.2)},
                                 {"coil_pull_n": -1.0}, {"dfm": "velcro"},
                                 {"mu_body": (0.8,)}, {"dfm_length_mm": 50.0},
                                 {"youngs_modulus_pa": float("nan")}])
def test_rod_params_refuse_what_cannot_be_a_body(bad):
    with pytest.raises(RodError):
        RodParams(**bad)


def test_the_scene_url_names_the_rod_and_refuses_the_twins_options():
    o = SceneOptions.parse("scene://?physics=rod&rod_elements=12&rod_dt_us=150")
    assert (o.physics, o.rod_elements, o.rod_dt_us) == ("rod", 12, 150.0)
    assert SceneOptions.parse("scene://").physics == "twin"
    with pytest.raises(UsageError, match="physics must be one of"):
        SceneOptions.parse("scene://?physics=fem")
    for key in ("drift=0.1", "friction=coulomb", "mass_scale=2", "f_gnd_mm=0.3"):
        with pytest.raises(UsageError, match="the rod has its own"):
            SceneOptions.parse(f"scene://?physics=rod&{key}")
    with pytest.raises(UsageError, match="need physics=rod"):
        SceneOptions.parse("scene://?rod_elements=30")
    with pytest.raises(UsageError, match="rod_elements in"):
        SceneOptions.parse("scene://?physics=rod&rod_elements=2")


# -- the rod itself (CI smoke tests: fractions of a second of rod time) --------------------

@needs_elastica
def test_the_rod_at_rest_has_the_calibrations_length_and_lies_on_the_ground():
    rod = rodmod.Rod(RodParams.of(RobotParams()), (0.68, 0.655), np.linspace(0, 1, 7),
                     x_start_mm=15.0, settle_s=0.1)
    assert rod.length_mm() == pytest.approx(89.0, abs=1e-3)
    c = rod.centreline_mm()
    # on the ground under its weight: sagged by the ground spring's static deflection only
    # (rho0 g / k = 0.47 N/m / 2.5e5 N/m^2 = 0.019 mm)
    assert np.all(np.abs(c[:, 1] + 0.0188) < 0.005)
    assert rod.normal_load_n().sum() == pytest.approx(0.04272 * 9.81, rel=0.02)
    m = rod.markers_mm()
    assert m[0] == pytest.approx(c[0], abs=1e-9) and m[-1] == pytest.approx(c[-1], abs=1e-9)
    assert np.diff(m[:, 0]) == pytest.approx(np.full(6, 89.0 / 6), abs=1e-3)


@needs_elastica
def test_a_coil_bends_its_half_into_a_hump_and_the_other_foot_grips():
    rod = rodmod.Rod(RodParams.of(RobotParams()), (0.68, 0.655), np.linspace(0, 1, 7),
                     settle_s=0.05)
    x_right = rod.centreline_mm()[-1, 0]
    rod.advance([(0, 0.0, 0.0), (300_000, 0.68, 0.0)])   # the coil ramped on over 0.3 s
    assert rod.t_us == 300_000 and rod.a == (0.68, 0.0)
    c = rod.centreline_mm()
    assert np.all(np.isfinite(c))
    n = len(c) - 1
    left, right = c[: n // 2], c[int(0.75 * n):]   # the coil spans 0.05-0.62 of the body
    assert left[:, 1].max() > 2.0            # the left half rises (mm)
    assert np.abs(right[:, 1]).max() < 0.5   # the right quarter stays down
    assert rod.feet_distance_mm() < 88.0     # the feet come closer
    # the flat right foot grips on its silicone, the lifted left one slides on its tip
    assert rod.foot_x_mm - 15.0 > 1.0
    assert abs(c[-1, 0] - x_right) < 0.3 * (rod.foot_x_mm - 15.0)
    assert rod.delta(0, 300_000) == pytest.approx(rod.foot_x_mm - 15.0, abs=1e-9)


@needs_elastica
def test_a_time_step_past_the_stability_limit_is_a_clear_error_not_a_flying_rod():
    rod = rodmod.Rod(RodParams(dt_us=500.0), (0.68, 0.655), np.linspace(0, 1, 7),
                     settle_s=0.0)
    with pytest.raises(RodError, match="blew up.*500.0 µs") as e:
        rod.advance([(0, 0.0, 0.0), (1_000_000, 0.68, 0.0)])
    assert "\n" not in str(e.value)


@needs_elastica
def test_a_tendon_bends_a_free_weightless_rod_uniformly_along_its_span_and_linearly():
    """A tendon in a channel parallel to the centre line: a uniform bending moment T d over
    its span and nothing outside (no gravity, no ground: the rod far above it), so a
    uniform curvature T d / E I there (measured within 1%), zero elsewhere, proportional to
    T, of the sign that raises a hump."""
    p = RodParams(gravity_m_s2=0.0, air_damping_per_s=40.0, stiffening_factor=0.0,
                  coil_left=(0.1, 0.5), coil_right=(0.8, 0.9))
    curv = []
    for tension in (0.15, 0.3):
        rod = rodmod.Rod(p, (1.0, 1.0), np.linspace(0, 1, 7), settle_s=0.0)
        rod.rod.position_collection[2] += 0.05
        rod._run(np.zeros(int(0.4 / p.dt_s)), np.array(tension / p.coil_pull_n),
                 np.array(0.0))
        k = np.asarray(rod.rod.kappa[1])
        a, b = rod.coils[0].first, rod.coils[0].last
        inside, outside = k[a:b - 1], np.concatenate([k[:a - 1], k[b:]])
        assert np.ptp(inside) < 0.01 * np.abs(inside).mean()
        assert np.abs(outside).max() < 0.05 * np.abs(inside).mean()
        curv.append(inside.mean())
        c = rod.centreline_mm()
        mid = c[(a + b) // 2, 1]
        assert mid > c[a, 1] and mid > c[b, 1]      # a hump, not a sag
    assert curv[1] / curv[0] == pytest.approx(2.0, rel=0.01)
    assert abs(curv[1]) == pytest.approx(p.free_curvature_per_m(0.3), rel=0.02)


@needs_elastica
def test_the_simulated_rig_films_the_rods_markers_where_the_rod_has_them():
    from inchworm_lab.camera.markers import MarkerSpec, detect
    from inchworm_lab.experiment.rig import SimulatedRig

    rig = SimulatedRig(RobotParams(), SceneOptions.parse(
        "scene://?physics=rod&marker_sigma_mm=0&noise=0&rod_elements=12"))
    try:
        img, _ = rig.frame_at(0, leds=False)
        truth = rig.cam.project(rig.twin.markers_mm())
        det = detect(img, MarkerSpec.parse("bright:150", count=7))
        assert det.count == 7
        got = det.centres_px[np.argsort(det.centres_px[:, 0])]
        assert np.abs(got - truth[np.argsort(truth[:, 0])]).max() < 0.1
        desc = rig.twin_description()
        assert desc is not None and desc["motion"]["physics"] == "rod"
        assert desc["motion"]["rod"]["elements"] == 12
    finally:
        rig.close()


# -- the recorded rod sessions (no PyElastica needed) -----------------------------------------

@pytest.mark.parametrize("gait", sorted(ROD_SESSIONS))
def test_the_recorded_rod_sessions_replay(gait, tmp_path, capsys):
    path = ROD_SESSIONS[gait]
    s = read_session(path)
    assert s.complete and len(s.cycles) == 3
    assert '"physics": "rod"' in s.metadata["session"]["twin_json"]
    sign = 1.0 if gait == "forward" else -1.0
    for c in s.cycles:
        # the camera measures the rod's own motion; the reversed gait walks backwards
        assert sign * c.measured_mm > 2.0
        assert abs(c.measured_mm - c.twin_mm) < 0.1
    again = replay(path, refit=True)
    assert [c.measured_mm for c in again.cycles] == pytest.approx(
        [c.measured_mm for c in s.cycles], abs=0.02)
    assert main(["replay", str(path), "--plot", str(tmp_path / "r.png"), "--quiet"]) == 0
    assert (tmp_path / "r.png").stat().st_size > 0
    capsys.readouterr()


def test_the_rod_report_is_the_sessions_numbers_in_the_papers_terms(tmp_path):
    from inchworm_lab.experiment.rod_report import RodReportError, plot_rod_report, rod_report

    paths = [ROD_SESSIONS["forward"], ROD_SESSIONS["reverse"]]
    r = rod_report(paths, reference=RECORDINGS / "sample-simulated.mcap")
    assert r.marker_sigma_mm is not None and 0 < r.marker_sigma_mm < 0.1
    for sr, path in zip(r.sessions, paths, strict=True):
        s = read_session(path)
        assert [c.measured_mm for c in sr.cycles] == [c.measured_mm for c in s.cycles]
        for row in sr.cycles:
            assert row.error_command == pytest.approx(
                row.predicted_command_mm / row.measured_mm - 1.0, abs=1e-12)
        fitted = [f.residual_rms_mm for f in s.frames if f.fit_ok]
        assert sr.residuals.max_mm == max(fitted)
        assert sr.residuals.median_mm == pytest.approx(float(np.median(fitted)))
        # the rod's bent frames are not beta curves: far above the markers' own noise
        assert sr.residuals.bent_median_mm > 10 * r.marker_sigma_mm
    with pytest.raises(RodReportError, match="not a session of the rod"):
        rod_report([RECORDINGS / "sample-simulated.mcap"])
    assert plot_rod_report(r, paths, tmp_path / "r.png").stat().st_size > 10_000


def test_identify_on_one_rod_session_predicts_the_other_as_its_measured_a_does():
    """identify fits the actuator from the rod's forward session; on the reversed session
    the prediction from the command then follows the prediction from the measured A(t):
    what is left between them and the measured displacement is the shape and contact, which
    identify does not fit (docs/rod.md §4); with the contact fitted too the command's
    prediction comes within 5 %."""
    from inchworm_lab.experiment.rod_report import rod_report
    from inchworm_lab.studies.identify import identify

    # the Coulomb law alone (the law identify chooses on this session with both fitted, at
    # twice the cost: the same predictions to 0.001 mm, docs/rod.md §4)
    result = identify([ROD_SESSIONS["forward"]], starts=4, friction_laws=("coulomb",))
    assert result.params.sma_model == "thermal"
    rep = rod_report([ROD_SESSIONS["reverse"]], robot=result.params).sessions[0]
    assert rep.recalibrated is not None
    for before, after in zip(rep.cycles, rep.recalibrated, strict=True):
        assert after.measured_mm == pytest.approx(before.measured_mm)
        assert after.predicted_command_mm < 0 and after.measured_mm < 0
        # before: the calibration's lag; after: the identified thermal coils
        assert abs(after.predicted_command_mm - after.predicted_measured_a_mm) < \
            abs(before.predicted_command_mm - before.predicted_measured_a_mm)
        # identify now fits the contact too (a Coulomb law, f_GND and c_min of the rod's
        # forward session): from the command the held-out reverse session is predicted
        # within 5 % (measured +2.7 / -2.6 / -3.0 %), where the actuator alone left -30 %
        assert abs(after.error_command) < 0.05


def test_stills_filmed_on_the_simulated_rig_calibrate_the_twin(tmp_path, capsys):
    """The stills pipeline `calibrate` is shown the rod's stills through: on the twin (whose
    shape is the model's) its stills calibrate back to the calibration's shape."""
    from inchworm_lab.experiment.rig_stills import film_stills

    f = film_stills(tmp_path / "s", RobotParams(), "scene://?marker_sigma_mm=0")
    assert sorted(f.images) == ["both", "left", "relaxed", "right"]
    assert f.actuation["relaxed"] == [0.0, 0.0] and f.actuation["left"][1] == 0.0
    assert f.actuation["left"][0] > 0.6 and f.actuation["both"][1] > 0.6
    with pytest.raises(UsageError, match="not empty"):
        film_stills(tmp_path / "s", RobotParams(), "scene://")
    d = f.out
    assert main(["calibrate", str(d / "left.png"), str(d / "both.png"), str(d / "right.png"),
                 "--relaxed", str(d / "relaxed.png"), "--camera-calibration",
                 str(f.camera_calibration), "--out", str(tmp_path / "robot.toml"),
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("PASSED")
    assert main(["synth", str(tmp_path / "x"), "--scene", "scene://?physics=rod"]) == 2
    assert "give --stills" in capsys.readouterr().err


@needs_elastica
def test_the_rods_stills_calibrate_only_with_their_misfit_stated(tmp_path, capsys):
    """The rod's four stills, filmed as a bench films them: `calibrate` refuses them at its
    default limit (the rod is not one beta shape: 1.2 mm RMS), and with `--max-rms-um`
    raised it passes, says it passed above the default, puts the residual into the TOML and
    returns the rod's shape (calibration/rod-robot.toml, docs/rod.md §3)."""
    from inchworm_lab.experiment.rig_stills import film_stills
    from inchworm_lab.store import read_robot

    f = film_stills(tmp_path / "s", RobotParams(), "scene://?physics=rod&marker_sigma_mm=0")
    d = f.out
    args = ["calibrate", str(d / "left.png"), str(d / "both.png"), str(d / "right.png"),
            "--length-mm", "89", "--camera-calibration", str(f.camera_calibration),
            "--out", str(tmp_path / "robot.toml"), "--quiet"]
    assert main(args) == 1
    text = capsys.readouterr().out
    assert text.startswith("FAILED") and "do not fit one beta-shaped body" in text
    assert not (tmp_path / "robot.toml").exists()
    assert main([*args, "--max-rms-um", "200"]) == 2        # below the default: refused
    capsys.readouterr()
    assert main([*args, "--max-rms-um", "1500"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("PASSED") and "accepted above the default limit" in text
    toml = (tmp_path / "robot.toml").read_text()
    assert "accepted above the default limit" in toml and "residual RMS" in toml
    got, kept = read_robot(tmp_path / "robot.toml"), read_robot(CALIBRATION / "rod-robot.toml")
    for name in ("alpha", "beta", "sigma_min_cm", "gain_left", "gain_right"):
        assert getattr(got, name) == pytest.approx(getattr(kept, name), rel=2e-3), name


def test_the_rods_own_calibration_predicts_its_sessions():
    """The rod sessions re-fitted and re-predicted under the rod's own stills' calibration
    (calibration/rod-robot.toml): the measured displacement is the markers', unchanged; the
    predictions move by the shape's change (docs/rod.md §4: -5 % from the command, -27 %
    from the measured A(t), against -3.5 % and -27 % under the paper robot's calibration)."""
    from inchworm_lab.experiment.rod_report import rod_report
    from inchworm_lab.store import read_robot

    rep = rod_report([ROD_SESSIONS["forward"]], robot=read_robot(CALIBRATION / "rod-robot.toml"),
                     refit=True).sessions[0]
    assert rep.recalibrated is not None
    for before, after in zip(rep.cycles, rep.recalibrated, strict=True):
        assert after.measured_mm == pytest.approx(before.measured_mm, abs=0.02)
        assert after.predicted_command_mm != pytest.approx(before.predicted_command_mm,
                                                           abs=1e-3)
        assert -0.08 < after.error_command < 0 and -0.35 < after.error_measured_a < -0.2


def test_track_on_the_rod_sessions_frames_measures_what_the_run_measured(tmp_path, capsys):
    """The offline tracker on the recorded rod session's camera frames (an image folder
    with the scene camera's calibration and LEDs): the same displacement per cycle as the
    live run measured."""
    import json

    from inchworm_lab.camera.scene import SceneStyle

    s = read_session(ROD_SESSIONS["forward"])
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in s.frames:
        (folder / f"frame{f.index:05d}.jpg").write_bytes(f.data)
    cam = SceneOptions.parse("scene://?physics=rod").camera()
    cam.calibration().to_toml(folder / "camera.toml")
    style = SceneStyle()
    scale = cam.focal_px / cam.distance_mm
    leds = [f"{x:.2f},{y:.2f},{style.led_radius_mm * scale + 1:.2f}"
            for x, y in (cam.project(np.array([xz]))[0] for xz in style.led_xz_mm)]
    assert main(["track", str(folder), "--fps", "5", "--leds", *leds, "--json",
                 "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    got = [c["displacement_mm"] for c in d["cycles"]]
    assert got == pytest.approx([c.measured_mm for c in s.cycles], abs=0.01)
