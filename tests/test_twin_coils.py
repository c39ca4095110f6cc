"""The simulated board's coils (board/coils.py): a thermal SMA wire with hysteresis, a dead zone
and thermal memory, which the model's first-order lag is not; and the lag option, which is it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board.coils import CoilOptionError, CoilSpec, ThermalCoil
from inchworm_lab.board.driver import Board, BoardError
from inchworm_lab.model.command import GaitCommand, duty_table
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.sma import SmaModel, respond


def _drive(coil, duty, dt_s=1e-3):
    """(T, A) after each step of `duty` (one value per step)."""
    out = np.empty((len(duty), 2))
    for i, u in enumerate(duty):
        coil.step(float(u), dt_s)
        out[i] = coil.t_k, coil.a
    return out


def test_a_held_duty_follows_the_closed_form_and_balances_energy():
    """C dT/dt = P - h (T - T_amb) at a held duty: T(t) = T_ss + (T_0 - T_ss) exp(-t h / C),
    and the electrical energy in equals the heat stored plus the heat lost, each computed
    independently of the coil's update (the loss integrated in closed form per step)."""
    c = ThermalCoil()
    u, n, dt = 0.6, 6000, 1e-3
    p = u * c.supply_v ** 2 / c.resistance_ohm
    t_ss = c.ambient_k + p / c.cooling_w_per_k
    tau = c.heat_capacity_j_per_k / c.cooling_w_per_k
    t0 = c.t_k
    lost = 0.0
    for _ in range(n):
        before = c.t_k
        c.step(u, dt)
        lost += c.cooling_w_per_k * ((t_ss - c.ambient_k) * dt
                                     + (before - t_ss) * tau * (1 - math.exp(-dt / tau)))
    exact = t_ss + (t0 - t_ss) * math.exp(-n * dt / tau)
    assert c.t_k == pytest.approx(exact, abs=1e-9)
    assert c.steady_k(u) == pytest.approx(t_ss, rel=1e-15)
    stored = c.heat_capacity_j_per_k * (c.t_k - t0)
    assert p * n * dt == pytest.approx(stored + lost, rel=1e-10)
    # the step is exact for a held duty: one 6 s step lands where 6000 of 1 ms do
    one = ThermalCoil()
    one.step(u, n * dt)
    assert one.t_k == pytest.approx(c.t_k, abs=1e-9) and one.lam == pytest.approx(c.lam,
                                                                                  abs=1e-9)


def test_the_actuation_against_temperature_is_a_hysteresis_loop():
    """Heated slowly through both windows and cooled back: at one temperature A is lower on
    the way up than on the way down, and the loop encloses a positive area (A dT)."""
    c = ThermalCoil()
    u_hi = 0.9
    heat = _drive(c, np.full(15000, u_hi))       # 15 s on: well past A_f
    cool = _drive(c, np.zeros(20000))            # 20 s off: well below M_f
    assert heat[-1, 1] == pytest.approx(c.gain) and cool[-1, 1] == 0.0
    grid = np.linspace(c.m_f_k, c.a_f_k, 200)
    up = np.interp(grid, heat[:, 0], heat[:, 1])
    down = np.interp(grid, cool[::-1, 0], cool[::-1, 1])   # T falls: reversed for interp
    mid = 0.5 * (c.a_s_k + c.m_s_k)
    assert np.interp(mid, grid, down) - np.interp(mid, grid, up) > 0.3 * c.gain
    area = float(np.sum((down - up)[1:] * np.diff(grid)))
    assert area > 0.2 * c.gain * (c.a_f_k - c.a_s_k)
    assert np.all(down >= up - 1e-12)
    # each branch is the cosine law of its window
    on_heat = (grid > c.a_s_k) & (grid < c.a_f_k)
    f = 0.5 * (1 - np.cos(np.pi * (grid[on_heat] - c.a_s_k) / (c.a_f_k - c.a_s_k)))
    np.testing.assert_allclose(up[on_heat], c.gain * f, atol=2e-3)


def test_a_reversal_inside_a_window_is_a_minor_loop_through_the_reversal_point():
    """Heating stopped half way through the transformation and cooling resumed: A falls
    from where it was (no jump), stays put until M_s, and reheating picks up from the new
    reversal point, again without a jump."""
    c = ThermalCoil()
    while c.lam < 0.5:
        c.step(0.9, 1e-3)
    a_rev, t_rev = c.a, c.t_k
    c.step(0.0, 1e-3)
    assert abs(c.a - a_rev) < 1e-3 and c.t_k < t_rev
    trace = _drive(c, np.zeros(400))
    above = trace[:, 0] > c.m_s_k
    assert np.all(trace[above, 1] == pytest.approx(a_rev))   # no back-transformation yet
    while c.t_k > 0.5 * (c.m_f_k + c.m_s_k):
        c.step(0.0, 1e-3)
    a_low = c.a
    assert 0 < a_low < a_rev
    c.step(0.9, 1e-3)
    assert abs(c.a - a_low) < 1e-3
    # the reheating branch is the heating curve rescaled through the reversal point (below
    # A_s): half way through the heating window it is half way from there to full, not the
    # major curve's 0.5 (which a branch without memory would follow)
    lam_r = a_low / c.gain
    while c.t_k < 0.5 * (c.a_s_k + c.a_f_k):
        c.step(0.9, 1e-4)
    assert c.lam == pytest.approx(lam_r + 0.5 * (1 - lam_r), abs=2e-3)
    assert abs(c.lam - 0.5) > 0.05


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.999), st.floats(0.5, 60.0))
def test_below_the_dead_zone_the_coil_never_moves(frac, seconds):
    c = ThermalCoil()
    u = frac * c.dead_zone_duty
    c.step(u, seconds)        # exact: one step of any length
    for _ in range(50):
        c.step(u, seconds / 50)
    assert c.a == 0.0 and c.t_k < c.a_s_k
    assert ThermalCoil().steady_k(c.dead_zone_duty) == pytest.approx(c.a_s_k)


def test_just_above_the_dead_zone_the_coil_moves():
    c = ThermalCoil()
    c.step(1.02 * c.dead_zone_duty, 60.0)
    assert 0 < c.a < 0.05 * c.gain


def _cycles(coils, gait, n):
    table = duty_table(gait, 800) / 1000.0
    peaks, starts = [], []
    for _ in range(n):
        starts.append(coils[0].t_k)
        a = np.array([[coils[s].step(table[i, s], 1e-3) for s in (0, 1)]
                      for i in range(table.shape[0])])
        peaks.append(a.max(axis=0))
    return np.array(peaks), starts


def test_heat_is_carried_from_cycle_to_cycle():
    """Nothing resets at a cycle's start: the second cycle of the default gait starts warmer
    than the first (from cold) and peaks higher; later cycles settle."""
    coils = CoilSpec().coils()
    peaks, starts = _cycles(coils, GaitCommand(), 3)
    assert starts[0] == coils[0].ambient_k and starts[1] > starts[0] + 1.0
    assert np.all(peaks[1] > peaks[0] + 1e-3)
    np.testing.assert_allclose(peaks[2], peaks[1], atol=1e-4)   # periodic once warm


def test_the_default_coils_differ_from_the_calibration_as_stated():
    """The defaults the docstring and docs/twin.md state: peak A of the default gait near,
    not at, the lag's 0.674; the sides' gains a few percent apart."""
    spec = CoilSpec()
    peaks, _ = _cycles(spec.coils(), GaitCommand(), 2)
    lag = respond(RobotParams(), duty_table(GaitCommand(), 800) / 1000.0, 1e-3).max(axis=0)
    np.testing.assert_allclose(peaks[0], [0.653, 0.629], atol=1e-3)
    np.testing.assert_allclose(peaks[1], [0.658, 0.634], atol=1e-3)
    assert np.all(np.abs(peaks - lag) > 0.01) and np.all(np.abs(peaks - lag) < 0.05)
    g = spec.gains()
    assert 0.02 < abs(g[0] - g[1]) / max(g) < 0.06
    d = spec.describe()
    assert d["dead_zone_duty"] == pytest.approx(0.300, abs=1e-4)
    assert d["time_constant_s"] == pytest.approx(2.4)
    assert d["time_constant_s"] not in (RobotParams().sma_tau_heat_s, RobotParams().sma_tau_cool_s)


def test_the_lag_option_is_the_models_lag_exactly():
    """coil=lag: the model's SmaModel, with the robot calibration's values where the URL
    leaves them unset, and its response to a gait the model's `respond` to rounding."""
    robot = RobotParams(gain_left=0.7, gain_right=0.65, sma_tau_heat_s=0.4)
    coils = CoilSpec(coil="lag").coils(robot)
    assert coils == [SmaModel.of(robot, 0), SmaModel.of(robot, 1)]
    table = duty_table(GaitCommand(), 800)[:6000] / 1000.0
    a = np.array([[coils[s].step(table[i, s], 1e-3) for s in (0, 1)]
                  for i in range(table.shape[0])])
    np.testing.assert_allclose(a, respond(robot, table, 1e-3)[1:], rtol=0, atol=1e-14)
    set_ = CoilSpec.from_options({"coil": "lag", "tau_cool_s": "2", "gain_left": "0.6"})
    c = set_.coils(robot)
    assert (c[0].a_sat, c[0].tau_cool_s, c[0].tau_heat_s, c[1].a_sat) == (0.6, 2.0, 0.4, 0.65)
    assert set_.describe(robot)["tau_cool_s"] == 2.0


def _history(url, ms):
    b = Board.open(url, heartbeat_s=None)
    try:
        b.set_gait(GaitCommand())
        b.start(1)
        port = b.port
        for t in range(50_000, ms * 1000 + 1, 50_000):
            b.heartbeat()
            port.advance_to_us(t)
        return np.array(port.actuation_history)
    finally:
        b.close()


def test_the_simulated_board_runs_the_coils_its_url_names():
    """sim:// defaults to the thermal coils (its A is not the lag's), coil=lag to the lag;
    the same gait through both on the virtual clock."""
    thermal = _history("sim://?clock=virtual", 6000)
    lag = _history("sim://?clock=virtual&coil=lag", 6000)
    hot = _history("sim://?clock=virtual&supply_v=9&gain_left=0.5", 6000)
    assert thermal[:, 1].max() > 0.5 and lag[:, 1].max() > 0.5
    assert np.max(np.abs(thermal[:, 1] - lag[:, 1])) > 0.1
    # lag: A rises from the first millisecond of the ramp; thermal: not before A_s
    first = lambda h: h[np.argmax(h[:, 1] > 1e-6), 0] - h[np.argmax(h[:, 1] >= 0), 0]  # noqa
    assert first(thermal) > first(lag) + 500_000
    assert hot[:, 1].max() <= 0.5 + 1e-12 and first(hot) < first(thermal)


@pytest.mark.parametrize("query, match", [
    ("coil=spring", "coil must be one of"), ("gain_left=2", "at most 1"),
    ("gain_right=0", "must be > 0"), ("supply_v=x", "is not a number"),
    ("a_s_k=380", "a_s_k < a_f_k"), ("m_f_k=340", "hysteresis needs"),
    ("ambient_k=320", "ambient_k"), ("supply_v=0.5", "never reaches a_s_k"),
    ("tau_heat_s=-1", "must be > 0"), ("resistance_ohm=inf", "finite"),
])
def test_bad_coil_options_on_sim_urls_are_one_line_errors(query, match):
    with pytest.raises(BoardError, match=match) as info:
        Board.open(f"sim://badcoil?{query}")
    assert "\n" not in str(info.value)


def test_coil_options_are_named_in_the_unknown_option_error():
    with pytest.raises(BoardError, match="supply_v"):
        Board.open("sim://?coils=thermal")


def test_a_powered_board_keeps_its_coils_across_connections():
    """A host-clock sim:// board stays powered (and its coils warm) between connections:
    opening it again with other coil options is refused, with the same ones accepted."""
    Board.open("sim://keepcoils?coil=lag").close()
    with pytest.raises(BoardError, match="coils are"):
        Board.open("sim://keepcoils?coil=thermal")
    Board.open("sim://keepcoils?coil=lag").close()


def test_coil_spec_options_round_trip():
    spec = CoilSpec.from_options({"coil": "thermal", "a_f_k": "372", "gain_right": "0.6"})
    assert CoilSpec.from_options(spec.options()) == spec
    assert CoilSpec().options() == {}
    with pytest.raises(CoilOptionError):
        CoilSpec(m_s_k=380.0)


def _window(t, lo, hi):
    return 0.5 * (1 - np.cos(np.pi * np.clip((t - lo) / (hi - lo), 0.0, 1.0)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 3000)), min_size=1, max_size=12),
       st.floats(0.3, 1.0), st.floats(5.0, 40.0), st.floats(0.01, 0.2))
def test_any_duty_sequence_stays_inside_the_major_loop(segments, gain, hysteresis_k,
                                                        heat_capacity):
    """Whatever the duty does, every state lies inside the major loop, F_h(T) <= lam <=
    F_c(T) (the heating curve below, the cooling curve above), lam never falls while T rises
    nor rises while T falls, and A is continuous: each branch, rescaled through its reversal
    point, is at most as steep as the major curves, pi / (2 window) per K."""
    c = ThermalCoil(gain=gain, heat_capacity_j_per_k=heat_capacity,
                    m_s_k=370.0 - hysteresis_k, m_f_k=335.0 - hysteresis_k)
    slope = np.pi / 2 / min(c.a_f_k - c.a_s_k, c.m_s_k - c.m_f_k)
    for u, ms in segments:
        for _ in range(ms):
            t0, lam0 = c.t_k, c.lam
            c.step(u, 1e-3)
            assert _window(c.t_k, c.a_s_k, c.a_f_k) - 1e-12 <= c.lam <= \
                _window(c.t_k, c.m_f_k, c.m_s_k) + 1e-12
            if c.t_k > t0:
                assert c.lam >= lam0
            elif c.t_k < t0:
                assert c.lam <= lam0
            assert abs(c.lam - lam0) <= slope * abs(c.t_k - t0) * (1 + 1e-9) + 1e-12
            assert c.a == gain * c.lam
