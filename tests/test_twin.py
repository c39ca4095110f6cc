"""The simulated rig's twin (experiment/twin.py, docs/twin.md): the dynamic model carried frame by
frame, its quasi-static limit, the Coulomb option, friction drift along the track, the markers'
placement errors, the URL that sets it all and the record that states it."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board.coils import CoilSpec
from inchworm_lab.camera.markers import MarkerSpec
from inchworm_lab.camera.track import TrackConfig, Tracker
from inchworm_lab.cli import main
from inchworm_lab.errors import UsageError
from inchworm_lab.experiment.rig import (
    SceneOptions,
    SimulatedRig,
    _board_url,
    displaced_markers,
    marker_offsets,
)
from inchworm_lab.experiment.twin import DEFAULT_HIDDEN, FrictionDrift, Twin, hidden_params
from inchworm_lab.jsonable import jsonable
from inchworm_lab.model.command import GaitCommand, duty_table
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.sma import respond

# 3.2 s cycles, each side on for 1 s (as tests/test_run.py's)
SHORT = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500,
                              period_ms=3200, duty_permille=750)
FRAME = 30  # board ms per frame (a 33 fps camera), a multiple of the twin's 10 ms legs


def _path(cycles=1, gait=SHORT):
    """The actuation (board µs, A_L, A_R) at every board ms: the calibration's lag under the
    gait (any path serves; this one is exact and cheap)."""
    table = np.concatenate([duty_table(gait, 800)] * cycles) / 1000.0
    a = respond(RobotParams(), table, 1e-3)
    return [(i * 1000, float(a[i, 0]), float(a[i, 1])) for i in range(a.shape[0])]


def _walk(twin, path, frame=FRAME, reset_momentum=False):
    """Feed the path in frame-sized pieces, as the rig does; the foot x at the end."""
    for k in range(0, len(path), frame):
        twin.advance(path[k:k + frame + 1])
        if reset_momentum:
            twin.omega_cm_s = 0.0
    return twin.foot_x_mm - twin.x_start_mm


@pytest.fixture(scope="module")
def hidden(paper):
    return hidden_params(paper, **DEFAULT_HIDDEN)


def test_the_dynamic_twin_tends_to_the_quasi_static_model_as_the_mass_vanishes(hidden, surrogate):
    """Inertia's effect is first order in the mass (docs/model.md: Omega trails its
    quasi-static value by m/c): at the robot's mass the dynamic twin moves measurably apart
    from the quasi-static model (by design: 1.1 mm on this short gait's 1.5 mm), at 1e-3 and
    1e-5 of it the gap shrinks in proportion, and at 1e-5 it is within 1e-3 mm per cycle (the
    camera's resolution; measured 2e-4 mm; the ODE's own error, about rtol 1e-7 of the path,
    is 1e-6 mm)."""
    path = _path()
    qs = _walk(Twin(hidden, surrogate=surrogate, motion="quasi-static"), path)
    gap = {s: _walk(Twin(hidden, surrogate=surrogate, mass_scale=s), path) - qs
           for s in (1.0, 1e-3, 1e-5)}
    print(f"quasi-static {qs:.6f} mm; dynamic - quasi-static by mass scale: {gap}")
    assert abs(gap[1.0]) > 0.05
    assert abs(gap[1e-5]) < 1e-3
    assert 0.5 < (gap[1e-3] / gap[1e-5]) / 100 < 2.0   # first order in m


def test_the_dynamic_state_is_carried_from_call_to_call(hidden, surrogate):
    """Advanced frame by frame the twin moves as when given the whole path at once (the same
    10 ms legs, the momentum carried across calls); with the momentum dropped at each call,
    it would not."""
    path = _path()
    whole = Twin(hidden, surrogate=surrogate)
    whole.advance(path)
    framed = _walk(Twin(hidden, surrogate=surrogate), path)
    assert framed == pytest.approx(whole.foot_x_mm - whole.x_start_mm, abs=1e-9)
    forgetful = _walk(Twin(hidden, surrogate=surrogate), path, reset_momentum=True)
    assert abs(forgetful - framed) > 0.01
    # the history is the truth at any board time: monotone times, the last one the foot's
    h = np.array(whole.history)
    assert np.all(np.diff(h[:, 0]) >= 0) and h[-1, 1] == whole.foot_x_mm
    assert whole.delta(0, path[-1][0]) == pytest.approx(whole.foot_x_mm - whole.x_start_mm)


def test_the_coulomb_twin_runs_and_moves_otherwise(hidden, surrogate):
    path = _path()
    coulomb = _walk(Twin(hidden.replace(friction_law="coulomb"), surrogate=surrogate), path)
    viscous = _walk(Twin(hidden, surrogate=surrogate), path)
    print(f"one short cycle: Coulomb {coulomb:.4f} mm, viscous {viscous:.4f} mm")
    assert np.isfinite(coulomb) and abs(coulomb) > 1e-3 and abs(coulomb - viscous) > 0.05


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.5), st.integers(0, 2**31), st.floats(-500.0, 2000.0),
       st.floats(0.0, 5.0))
def test_friction_drift_is_bounded_smooth_and_seeded(amp, seed, x, dx):
    d = FrictionDrift.seeded(amp, seed)
    lo, hi = d.scales(x)
    assert abs(lo - 1) <= amp + 1e-12 and abs(hi - 1) <= amp + 1e-12
    lo2, hi2 = d.scales(x + dx)
    slope = amp * 2 * np.pi / 100.0  # the shortest wavelength, 100 mm
    assert abs(lo2 - lo) <= slope * dx + 1e-12 and abs(hi2 - hi) <= slope * dx + 1e-12
    assert FrictionDrift.seeded(amp, seed) == d
    assert FrictionDrift.seeded(0.0, seed).scales(x) == (1.0, 1.0)


def test_friction_drift_moves_the_ratio_and_the_twin(hidden, surrogate):
    d = FrictionDrift.seeded(0.3, 4)
    x = np.linspace(0, 400, 401)
    lo, hi = np.array([d.scales(v) for v in x]).T
    assert np.ptp(lo / hi) > 0.1   # the ratio drifts, not only the level
    path = _path()
    seen = []
    twin = Twin(hidden, surrogate=surrogate, drift=d, x_start_mm=100.0)
    for k in range(0, len(path), FRAME):
        twin.advance(path[k:k + FRAME + 1])
        seen.append(twin.loc.params.mu_low_g_per_cm_s / twin.loc.params.mu_high_g_per_cm_s)
    plain = _walk(Twin(hidden, surrogate=surrogate, x_start_mm=100.0), path)
    assert np.ptp(seen) > 0 and abs(twin.foot_x_mm - 100.0 - plain) > 0.01
    # the law's coefficients are the hidden ones times the drift at the body's mid-point
    p = twin.loc.params
    assert hidden.mu_low_g_per_cm_s * 0.7 <= p.mu_low_g_per_cm_s <= hidden.mu_low_g_per_cm_s * 1.3
    assert p.coulomb_mu_low / hidden.coulomb_mu_low == pytest.approx(
        p.mu_low_g_per_cm_s / hidden.mu_low_g_per_cm_s)


def test_marker_offsets_are_seeded_and_of_their_sigma():
    a, b = marker_offsets(7, 0.2, 3), marker_offsets(7, 0.2, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, marker_offsets(7, 0.2, 4))
    assert np.all(marker_offsets(7, 0.0, 3) == 0)
    many = marker_offsets(20000, 0.2, 1)
    assert np.std(many) == pytest.approx(0.2, rel=0.05) and np.max(np.abs(many)) <= 0.6 + 1e-12


def test_marker_offsets_move_along_the_bodys_tangent_and_normal():
    s = np.linspace(0, 80, 801)
    flat = np.column_stack([s, np.zeros_like(s)])
    pts = flat[[100, 400, 700]]
    off = np.array([[0.3, 0.0], [0.0, -0.2], [0.1, 0.1]])
    np.testing.assert_allclose(displaced_markers(pts, flat, off), pts + off, atol=1e-12)
    # on an arc, each marker moves by its offset's length, the tangential part along the arc
    th = np.linspace(0, np.pi, 2001)
    arc = 40 * np.column_stack([-np.cos(th), np.sin(th)])
    at = arc[[300, 1000, 1700]]
    moved = displaced_markers(at, arc, off)
    np.testing.assert_allclose(np.linalg.norm(moved - at, axis=1),
                               np.linalg.norm(off, axis=1), rtol=1e-9)
    radial = at / np.linalg.norm(at, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sum((moved - at) * radial, axis=1), off[:, 1], atol=1e-3)


@pytest.fixture(scope="module")
def rig(paper, surrogate):
    r = SimulatedRig(paper, SceneOptions.parse("scene://?noise=0&marker_sigma_mm=0.5&seed=2"))
    yield r
    r.close()


def test_the_camera_sees_the_markers_where_they_were_glued(rig):
    """Rendered at their offsets: the detected centres are the displaced places (to the
    detector's accuracy), not the nominal ones the fit assumes, so the fit's residual grows."""
    a, foot = (0.3, 0.2), 20.0
    img = rig.render(*a, foot, 0.0, np.random.default_rng(0))
    tracker = Tracker(rig.fitter, rig.calibration, TrackConfig(
        MarkerSpec(brightness=160, max_area_px=4000), leds_px=rig.leds_px))
    res = tracker.step(img, 0.0)
    v = rig.fitter.markers.evaluate(*a) * 10.0
    nominal = np.column_stack([v[:7], v[7:]])
    from inchworm_lab.camera.scene import body_curve
    curve = body_curve(rig.fitter, *a, foot) - [foot, 0.0]
    glued = displaced_markers(nominal, curve, rig.marker_offsets_mm)
    px_glued = rig.cam.project(glued + [foot, 0.0])
    px_nominal = rig.cam.project(nominal + [foot, 0.0])
    err_glued = np.linalg.norm(res.markers_px - px_glued, axis=1)
    err_nominal = np.linalg.norm(res.markers_px - px_nominal, axis=1)
    shift = np.linalg.norm(px_glued - px_nominal, axis=1)
    assert np.max(err_glued) < 0.2 and np.max(shift) > 1.0  # the detector: ~0.1 px
    np.testing.assert_allclose(err_nominal, shift, atol=0.2)
    assert res.fit.ok and res.fit.residual_rms_mm > 0.05


def test_the_session_record_states_the_whole_twin(rig):
    d = rig.twin_description()
    text = json.dumps(jsonable(d), allow_nan=False)
    assert json.loads(rig.metadata()["twin_json"]) == json.loads(text)
    assert d["coils"]["coil"] == "thermal" and d["coils"]["a_f_k"] == 370.0
    assert d["coils"]["gain_left"] != d["coils"]["gain_right"]
    assert d["motion"]["motion"] == "dynamic" and d["motion"]["friction_law"] == "viscous"
    assert d["motion"]["mass_g"] == pytest.approx(RobotParams().mass_g)
    assert len(d["motion"]["friction_drift"]["terms_low"]) == 3
    assert np.array(d["markers"]["offsets_mm"]).shape == (7, 2)
    np.testing.assert_array_equal(d["markers"]["offsets_mm"], rig.marker_offsets_mm)
    assert d["hidden_calibration"]["c_min_cm"] == DEFAULT_HIDDEN["c_min_mm"] / 10


def test_the_scene_url_sets_the_twin(paper, surrogate):
    opts = SceneOptions.parse("scene://?friction=coulomb&motion=quasi-static&mass_scale=2"
                              "&drift=0.1&marker_sigma_mm=0&coil=lag&tau_cool_s=2")
    assert (opts.friction, opts.motion, opts.mass_scale, opts.drift, opts.marker_sigma_mm) == (
        "coulomb", "quasi-static", 2.0, 0.1, 0.0)
    assert opts.coils == CoilSpec(coil="lag", tau_cool_s=2.0)
    # the scene's coils go to the board's URL; set on both they are refused
    assert "coil=lag" in _board_url("sim://", opts.coils) and "clock=virtual" in \
        _board_url("sim://", opts.coils)
    with pytest.raises(UsageError, match="both URLs"):
        _board_url("sim://?gain_left=0.5", opts.coils)
    assert _board_url("sim://?gain_left=0.5", CoilSpec()).count("gain_left") == 1
    r = SimulatedRig(paper, opts, "sim://urltest")
    try:
        assert r.twin.loc.law.name == "coulomb" and r.twin.motion == "quasi-static"
        assert r.port.coil_spec.coil == "lag" and r.port.sma[0].tau_cool_s == 2.0
        assert r.port.sma[0].tau_heat_s == paper.sma_tau_heat_s  # unset: the calibration's
    finally:
        r.close()


@pytest.mark.parametrize("query, match", [
    ("friction=sand", "friction must be one of"), ("motion=fast", "motion must be one of"),
    ("mass_scale=0", "mass_scale in"), ("drift=0.9", "drift in"),
    ("marker_sigma_mm=-1", "marker_sigma_mm in"), ("drift=x", "is not a number"),
    ("coil=spring", "coil must be one of"), ("a_s_k=400", "a_s_k < a_f_k"),
    ("gain_left=y", "is not a number"), ("frobnicate=1", "supply_v"),
])
def test_bad_twin_options_are_one_line_usage_errors(query, match):
    with pytest.raises(UsageError, match=match) as info:
        SceneOptions.parse(f"scene://?{query}")
    assert "\n" not in str(info.value)


def test_coil_gains_beyond_the_robots_range_are_refused(paper):
    with pytest.raises(UsageError, match="a_max_cm"):
        SimulatedRig(paper, SceneOptions.parse("scene://?gain_left=0.9"))


def test_the_run_command_refuses_a_bad_twin(capsys):
    assert main(["run", "--camera", "scene://?friction=sand"]) == 2
    assert "friction must be one of" in capsys.readouterr().err


def test_bench_twin_reports_each_twin_against_the_former(capsys):
    """Structure only: speed is the benchmark's to print, not a test's to bound."""
    assert main(["bench", "twin", "--quick", "--json", "--quiet"]) == 0
    rows = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))["rows"]
    assert [r["url"] for r in rows][1] == "scene://" and rows[0]["twin_cost_vs_former"] == 1.0
    assert all(r["twin_ms_per_frame"] > 0 and r["frames"] == 120 for r in rows)
    # the default twin walks otherwise than the former (coils and dynamics differ)
    assert abs(rows[1]["displacement_mm"] - rows[0]["displacement_mm"]) > 0.05
