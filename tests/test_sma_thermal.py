"""The thermal SMA model with hysteresis (model/sma.py ThermalSma, the kernel in
model/kernels/sma.py) and the robot's choice of model: exact stepping against an independent
integration, the steady states against their closed forms, the hysteresis loop, the state a
run continues from, and the calibration file that holds it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from inchworm_lab.model.command import GaitCommand, SideGait, commanded_actuation, duty_table
from inchworm_lab.model.kernels import lag_response, thermal_response
from inchworm_lab.model.params import ParameterError, RobotParams
from inchworm_lab.model.sma import (
    CoilState,
    SmaModel,
    ThermalSma,
    coil,
    respond,
    response,
)

THERMAL = RobotParams(sma_model="thermal", gain_left=0.7, gain_right=0.9,
                      sma_thermal_tau_s=(0.6, 1.1), sma_thermal_power=(1.0, 1.3),
                      sma_thermal_heat_start=(0.2, 0.1), sma_thermal_heat_finish=(0.6, 0.7),
                      sma_thermal_cool_start=(0.4, 0.5), sma_thermal_cool_finish=(0.05, 0.0))


@st.composite
def coils(draw):
    hs = draw(st.floats(0.0, 0.8))
    hf = hs + draw(st.floats(0.02, 0.8))
    cf = draw(st.floats(0.0, hs))
    cs = cf + draw(st.floats(0.01, 1.0)) * (hf - cf)
    return ThermalSma(draw(st.floats(0.1, 1.5)), draw(st.floats(0.05, 5.0)),
                      draw(st.floats(0.5, 2.0)), hs, hf, max(cs, cf + 1e-3), cf)


def _kernel(c: ThermalSma, duty, dt_s, theta0=0.0, frac0=0.0):
    out = np.empty(len(duty) + 1)
    duty = np.asarray(duty, float)
    th, f = thermal_response(duty, np.full(duty.size, dt_s), c.gain, c.tau_s, c.power,
                             c.heat_start, c.heat_finish, c.cool_start, c.cool_finish,
                             theta0, frac0, out)
    return out, th, f


@settings(max_examples=60, deadline=None)
@given(coils(), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40),
       st.integers(1, 7))
def test_held_duty_steps_compose_exactly(c, duties, k):
    """Exact stepping: k steps of dt under a held duty are one step of k dt (no stepping
    error; rounding only), and the kernel is the Python reference step for step."""
    dt = 0.013
    fine = np.repeat(duties, k)
    a_fine, th_f, f_f = _kernel(c, fine, dt / k)
    a_coarse, th_c, f_c = _kernel(c, duties, dt)
    np.testing.assert_allclose(a_fine[::k], a_coarse, atol=1e-12)
    assert abs(th_f - th_c) < 1e-12 and abs(f_f - f_c) < 1e-12
    ref = ThermalSma(c.gain, c.tau_s, c.power, c.heat_start, c.heat_finish, c.cool_start,
                     c.cool_finish)
    np.testing.assert_allclose([0.0] + [ref.step(u, dt) for u in duties], a_coarse,
                               atol=1e-13)


@settings(max_examples=40, deadline=None)
@given(coils(), st.lists(st.tuples(st.sampled_from([0.0, 0.3, 0.75, 1.0]), st.integers(1, 60)),
                         min_size=1, max_size=25))
def test_a_run_at_one_duty_is_one_step(c, runs):
    """Both kernels: a run of milliseconds at one duty as one long step gives the per-ms
    response at the run's end (what identification's compressed steps rely on)."""
    per_ms = np.concatenate([np.full(n, u) for u, n in runs])
    ends = np.cumsum([n for _, n in runs])
    one = np.array([u for u, _ in runs])
    lengths = np.array([n * 1e-3 for _, n in runs])
    a_ms, th_ms, f_ms = _kernel(c, per_ms, 1e-3)
    out = np.empty(one.size + 1)
    th, f = thermal_response(one, lengths, c.gain, c.tau_s, c.power, c.heat_start,
                             c.heat_finish, c.cool_start, c.cool_finish, 0.0, 0.0, out)
    np.testing.assert_allclose(out[1:], a_ms[ends], atol=1e-12)
    assert abs(th - th_ms) < 1e-12 and abs(f - f_ms) < 1e-12
    lag_ms, lag_one = np.empty(per_ms.size + 1), np.empty(one.size + 1)
    lag_response(per_ms, np.full(per_ms.size, 1e-3), c.gain, 0.5, 0.3, 1.2, 0.0, lag_ms)
    lag_response(one, lengths, c.gain, 0.5, 0.3, 1.2, 0.0, lag_one)
    np.testing.assert_allclose(lag_one[1:], lag_ms[ends], atol=1e-12)


def test_stepping_against_an_independent_integration():
    """The millisecond response equals theta integrated by an adaptive Runge-Kutta solver
    (rtol 1e-11, piece by piece of constant duty) with the play operator applied every
    10 µs: the stepping bound is rounding (the reference's own error, here < 1e-8, is what
    the comparison can resolve)."""
    c = ThermalSma(0.8, 0.3, 1.2, 0.15, 0.55, 0.4, 0.05)
    side = SideGait(0, 200, 500, 100, 900)
    duty = duty_table(GaitCommand(1200, side, side))[:, 0] / 1000.0
    a_ms, _, _ = _kernel(c, duty, 1e-3)
    sub = 100
    cuts = np.r_[0, np.flatnonzero(np.diff(duty)) + 1, duty.size]
    theta, dense = 0.0, [np.zeros(1)]
    for i, j in zip(cuts[:-1], cuts[1:], strict=True):  # the duty is constant on [i, j) ms
        def rhs(t, th, u=duty[i]):
            return [(u ** c.power - th[0]) / c.tau_s]
        sol = solve_ivp(rhs, (i * 1e-3, j * 1e-3), [theta], rtol=1e-11, atol=1e-14,
                        method="DOP853",
                        t_eval=np.linspace(i * 1e-3, j * 1e-3, (j - i) * sub + 1)[1:])
        dense.append(sol.y[0])
        theta = float(sol.y[0, -1])
    th = np.concatenate(dense)
    f, frac = 0.0, [0.0]
    for hb, cb in zip(c.heating_branch(th[1:]).tolist(), c.cooling_branch(th[1:]).tolist(),
                      strict=True):
        f = min(max(f, hb), cb)
        frac.append(f)
    ref = c.gain * np.array(frac)[::sub]
    assert ref.size == a_ms.size
    err = np.max(np.abs(ref - a_ms))
    print(f"thermal stepping vs RK + dense play operator: max |dA| = {err:.2e}")
    assert err < 1e-8
    assert a_ms.max() > 0.5 * c.gain and a_ms[-1] < 0.1 * c.gain  # through both windows


@settings(max_examples=40, deadline=None)
@given(coils(), st.floats(0.0, 1.0))
def test_steady_states_are_the_closed_form(c, u):
    """Held long: from cold A -> gain H(u^p) (zero in the dead zone u < heat_start^(1/p));
    from the state full duty settles at (fraction H(1)) brought down to u: gain min(H(1),
    C(u^p))."""
    n = int(40 * c.tau_s / 0.01)
    a, th, _ = _kernel(c, np.full(n, u), 0.01)
    assert abs(th - u ** c.power) < 1e-12
    assert a[-1] == pytest.approx(float(c.steady(u)), abs=1e-9)
    if u < c.dead_zone_duty:
        assert np.all(a == 0.0)
    hot, th1, f1 = _kernel(c, np.full(n, 1.0), 0.01)
    assert hot[-1] == pytest.approx(float(c.steady(1.0)), abs=1e-9)
    down, _, _ = _kernel(c, np.full(n, u), 0.01, th1, f1)
    expect = c.gain * min(f1, float(c.cooling_branch(u ** c.power)))
    assert down[-1] == pytest.approx(expect, abs=1e-9)


def test_hysteresis_loop():
    """A slow duty ramp up then down: A on the way down lies above A on the way up at the
    same duty (the loop has area); with the cooling window equal to the heating one the loop
    closes to the lag of theta behind the ramp (tau * rate each way: a gap of 2 tau rate / w
    in A)."""
    def loop(c):
        up = np.linspace(0.0, 1.0, 20000)
        duty = np.concatenate([up, up[::-1]])
        a, _, _ = _kernel(c, duty, 0.002)  # 40 s ramps: 100 tau
        return a[1:20001], a[20001:][::-1]
    wide = ThermalSma(1.0, 0.4, 1.0, 0.3, 0.6, 0.4, 0.1)
    rise, fall = loop(wide)
    assert np.all(fall >= rise - 1e-12)
    area = float(np.mean(fall - rise))
    print(f"hysteresis loop area (mean A gap over the duty range): {area:.4f}")
    assert area > 0.1
    closed = ThermalSma(1.0, 0.4, 1.0, 0.3, 0.6, 0.6, 0.3)
    rise, fall = loop(closed)
    gap = float(np.max(np.abs(fall - rise)))
    assert gap == pytest.approx(2 * 0.4 / 40.0 / 0.3, rel=0.02)


def test_lag_kernel_is_respond():
    """The compiled lag (what identification fits) is respond's lag, to rounding."""
    p = RobotParams(gain_left=0.6, gain_right=0.8, sma_tau_heat_s=0.3, sma_tau_cool_s=1.4)
    duty = np.clip(np.sin(np.linspace(0, 9, 5000)) * 0.9, 0, 1)
    ref = respond(p, np.stack([duty, duty[::-1]], axis=1), 1e-3, (0.1, 0.0))
    for side, gain, a0 in ((0, 0.6, 0.1), (1, 0.8, 0.0)):
        out = np.empty(duty.size + 1)
        lag_response(np.ascontiguousarray((duty, duty[::-1])[side]), np.full(duty.size, 1e-3),
                     gain, 0.5, 0.3, 1.4, a0, out)
        np.testing.assert_allclose(out, ref[:, side], atol=1e-14)


def test_respond_keeps_the_lag_and_follows_the_robots_model():
    """The default robot's response is the lag's step loop, unchanged; a thermal robot's is
    the thermal coils'; `coil` picks the model."""
    duty = np.concatenate([np.linspace(0, 0.75, 2000), np.full(3000, 0.75), np.zeros(4000)])
    both = np.stack([duty, np.roll(duty, 1500)], axis=1)
    p = RobotParams()
    ref = []
    for side in (0, 1):
        m = SmaModel.of(p, side)
        ref.append([0.0] + [m.step(u, 1e-3) for u in both[:, side]])
    np.testing.assert_allclose(respond(p, both, 1e-3), np.array(ref).T, atol=1e-15)
    assert isinstance(coil(p, 0), SmaModel) and isinstance(coil(THERMAL, 1), ThermalSma)
    th = respond(THERMAL, both, 1e-3)
    for side in (0, 1):
        c = ThermalSma.of(THERMAL, side)
        np.testing.assert_allclose(th[1:, side], [c.step(u, 1e-3) for u in both[:, side]],
                                   atol=1e-13)
    assert not np.allclose(th, respond(p, both, 1e-3), atol=1e-2)


def test_a_run_in_pieces_is_the_run_at_once():
    """Continued from the state a piece ended in, the thermal response (and the commanded
    actuation) in pieces is the response at once, heat carried across the cut."""
    rng = np.random.default_rng(3)
    duty = rng.uniform(0, 1, (3000, 2)) * (rng.uniform(0, 1, (3000, 1)) > 0.4)
    whole = response(THERMAL, duty, 1e-3)
    first = response(THERMAL, duty[:1234], 1e-3)
    second = response(THERMAL, duty[1234:], 1e-3, first.end)
    np.testing.assert_allclose(np.concatenate([first.a, second.a[1:]]), whole.a, atol=1e-15)
    assert whole.end == second.end
    g = GaitCommand()
    two = commanded_actuation(g, 2, THERMAL)
    one = commanded_actuation(g, 1, THERMAL)
    again = commanded_actuation(g, 1, THERMAL, start=one.end)
    t = np.linspace(0, 12, 601)
    np.testing.assert_allclose(np.interp(t + 12, two.gait.t_s, two.gait.a_right),
                               np.interp(t, again.gait.t_s, again.gait.a_right), atol=1e-9)
    assert two.end is not None and again.end is not None
    assert two.end[1].theta == pytest.approx(again.end[1].theta, abs=1e-12)
    assert two.knot_error < 3e-4 and two.peak[0] == pytest.approx(0.7)


def test_a_known_only_as_a_starts_at_rest():
    c = ThermalSma(0.8, 0.5, 1.0, 0.2, 0.6, 0.4, 0.1).at_rest(0.4)
    assert c.a == pytest.approx(0.4) and c.theta == pytest.approx(0.1 + 0.5 * 0.3)
    c.step(0.0, 0.2)  # cooling from rest: moves down the cooling branch at once
    assert c.a < 0.4
    a = respond(THERMAL, np.zeros((10, 2)), 1e-3, (0.35, 0.0))
    assert a[0, 0] == pytest.approx(0.35) and a[-1, 0] < 0.35 and np.all(a[:, 1] == 0)
    s = response(THERMAL, np.zeros((1, 2)), 1e-3, (CoilState(0.0), CoilState(0.0)))
    assert s.end[0].theta == 0.0


def test_thermal_calibration_round_trip_and_old_files(tmp_path):
    from inchworm_lab.store import read_robot, write_robot
    f = write_robot(THERMAL, tmp_path / "r.toml", comment="identified\nby a test")
    text = f.read_text()
    assert "sma_thermal_tau_s = [0.6, 1.1]" in text and 'sma_model = "thermal"' in text
    assert read_robot(f) == THERMAL
    old = "\n".join(line for line in RobotParams().to_toml_text().splitlines()
                    if not line.startswith(("sma_model", "sma_thermal")))
    (tmp_path / "old.toml").write_text(old)
    assert read_robot(tmp_path / "old.toml") == RobotParams()
    assert RobotParams().sma_model == "lag"


@pytest.mark.parametrize("changes, match", [
    ({"sma_model": "spring"}, "sma_model must be one of"),
    ({"sma_thermal_tau_s": (0.8,)}, "pair of numbers"),
    ({"sma_thermal_power": (1.0, math.nan)}, "pair of numbers"),
    ({"sma_thermal_tau_s": (0.8, -1.0)}, "right coil's thermal model: tau_s"),
    ({"sma_thermal_heat_start": (0.7, 0.15)}, "left coil.*heat_start < heat_finish"),
    ({"sma_thermal_cool_finish": (0.2, 0.05)}, "cooling window .* must lie at or below"),
    ({"sma_thermal_cool_start": (0.45, 0.7)}, "right coil.*cooling window"),
])
def test_bad_thermal_parameters_are_refused(changes, match):
    with pytest.raises(ParameterError, match=match):
        RobotParams(**changes)
