"""The command -> SMA -> A(t) chain, the Coulomb-type friction law, the auto solver's inertia
estimate and the whole-body contact convention."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from inchworm_lab.bench.solver import solver_rows
from inchworm_lab.model import kernels
from inchworm_lab.model.command import GaitCommand, SideGait, commanded_actuation, gait_duty
from inchworm_lab.model.contact import find_contacts, friction
from inchworm_lab.model.friction.coulomb import COULOMB_RTOL_MIN, coulomb, coulomb_consts
from inchworm_lab.model.gait import Leg, Trapezoid
from inchworm_lab.model.locomotion import Locomotion, choose_solver
from inchworm_lab.model.sma import respond


# -- the SMA response ---------------------------------------------------------------------------
def test_the_lag_is_exact_for_a_held_duty(paper):
    p = paper.replace(gain_left=0.6, gain_right=0.9, sma_tau_heat_s=0.3, sma_tau_cool_s=1.5)
    n_on, n_off, dt = 2000, 3000, 1e-3
    duty = np.zeros((n_on + n_off, 2))
    duty[:n_on] = (1.0, 0.4)
    a = respond(p, duty, dt)
    t_on = np.arange(n_on + 1) * dt
    sat = (1 - math.exp(-0.4 / 0.5)) / (1 - math.exp(-1 / 0.5))
    np.testing.assert_allclose(a[:n_on + 1, 0], 0.6 * (1 - np.exp(-t_on / 0.3)), atol=1e-13)
    np.testing.assert_allclose(a[:n_on + 1, 1], 0.9 * sat * (1 - np.exp(-t_on / 0.3)),
                               atol=1e-13)
    t_off = np.arange(n_off + 1) * dt
    np.testing.assert_allclose(a[n_on:, 0], a[n_on, 0] * np.exp(-t_off / 1.5), atol=1e-13)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 1000), min_size=1, max_size=50), st.floats(1e-3, 10),
       st.floats(1e-3, 10))
def test_the_response_stays_within_what_the_duties_settle_at(paper, permille, heat, cool):
    p = paper.replace(sma_tau_heat_s=heat, sma_tau_cool_s=cool)
    duty = np.repeat(np.array(permille, float) / 1000, 37)[:, None].repeat(2, axis=1)
    a = respond(p, duty, 1e-3)
    steady = 0.75 * (1 - np.exp(-duty[:, 0] / 0.5)) / (1 - math.exp(-2))
    assert np.all(a >= 0) and np.all(a[1:, 0] <= max(steady.max(), 0) + 1e-15)


def test_the_commanded_a_follows_the_board_to_its_stated_knot_error(paper):
    cmd = GaitCommand(12000, SideGait(0, 2000, 4000, 0, 750), SideGait(2000, 1500, 5000, 500,
                                                                      600))
    ca = commanded_actuation(cmd, 2, paper, 800)
    # the board's duty, every millisecond, through the exact lag
    duty = np.array([[min(gait_duty(cmd, ms % 12000, s), 800) / 1000 for s in (0, 1)]
                     for ms in range(24000)])
    exact = respond(paper, duty, 1e-3)
    t = np.arange(exact.shape[0]) * 1e-3
    back = np.stack(ca.gait.at(t), axis=1)
    err = np.max(np.abs(back - exact))
    assert err == pytest.approx(ca.knot_error, rel=1e-12) and err < 2e-4
    assert 0.0 in ca.gait.t_s and 12.0 in ca.gait.t_s and 24.0 in ca.gait.t_s
    # the right side's lower duty settles lower; A trails the step-off by the cooling
    assert ca.peak[1] < ca.peak[0] < 0.75
    assert np.interp(4.5, t, exact[:, 0]) > 0.6 * ca.peak[0]  # 0.5 s after the step-off


# -- the Coulomb-type law -------------------------------------------------------------------------
def _median_by_hand(p, shape, al, ar, d, com):
    """K_C recomputed from the contact segments in plain Python: the rigid-body pressure
    profile, then the capacity-weighted median of the velocity fraction, by bisection."""
    c = find_contacts(shape, al, ar, d, p.f_gnd_cm)
    fr = friction(p, shape, al, ar, d)
    s_end = p.sigma_min_cm + d
    segs = c.segments(0)
    if len(segs) == 1 and segs[0] == (0.0, s_end):
        return 0.5
    segs[0] = (0.0, float(fr.left_len_cm[0]))
    segs[-1] = (s_end - float(fr.right_len_cm[0]), s_end)
    w = np.array([b - a for a, b in segs])
    mid = np.array([(a + b) / 2 for a, b in segs])
    bar = np.sum(w * mid) / w.sum()
    inertia = np.sum(w * (mid - bar) ** 2 + w ** 3 / 12)
    load = np.maximum(w * (1 / w.sum() + (com - bar) * (mid - bar) / inertia), 0)
    load /= load.sum()
    mu = [p.coulomb_mu_low if fr.left_low[0] else p.coulomb_mu_high]
    mu += [p.coulomb_mu_high] * (len(segs) - 2)
    mu += [p.coulomb_mu_low if fr.right_low[0] else p.coulomb_mu_high]
    cap = np.array(mu) * load

    def below(x):  # capacity moving slower than fraction x
        tot = cap[0] * (x >= 0)
        for (a, b), cj in zip(segs[1:-1], cap[1:-1], strict=True):
            tot += cj * np.clip((x * s_end - a) / (b - a), 0, 1)
        return tot + cap[-1] * (x >= 1)

    if abs(cap[0] - cap[-1]) <= 1e-12 * cap.sum() and len(segs) == 2:
        return 0.5
    lo, hi = 0.0, 1.0
    if below(0.0) >= cap.sum() / 2:
        return 0.0
    for _ in range(60):
        m = 0.5 * (lo + hi)
        lo, hi = (lo, m) if below(m) >= cap.sum() / 2 else (m, hi)
    return hi


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 0.8), st.floats(0, 0.8))
def test_the_coulomb_ratio_is_the_weighted_median(paper, model, al, ar):
    p = paper.replace(friction_law="coulomb")
    assume(model.residual(al, ar, 0.0)[()] <= 0)  # feasible
    d = float(model.delta_lambda(al, ar))
    com = float(model.com_x(al, ar, d))
    got = coulomb(p, model, al, ar, d, com).ratio[0]
    assert got == pytest.approx(_median_by_hand(p, model, al, ar, d, com), abs=1e-9)


def test_the_coulomb_loads_carry_the_weight_through_the_centre_of_mass(paper, model):
    p = paper.replace(friction_law="coulomb")
    k = coulomb_consts(p, model)
    buf, fr = np.empty(kernels.MAX_CROSS), np.empty(kernels.N_ROW)
    seg = np.empty((3, kernels.MAX_CROSS))
    checked = 0
    for al, ar in [(0.3, 0.0), (0.75, 0.2), (0.1, 0.5), (0.5, 0.5), (0.4, 0.45), (0.7, 0.6)]:
        d = float(model.delta_lambda(al, ar))
        com = float(model.com_x(al, ar, d))
        kernels.friction_one(al, ar, d, k, buf, fr)
        n = kernels.coulomb_loads(d, com, k, buf, fr, seg[0], seg[1], seg[2])
        load, mid = seg[2, :n], 0.5 * (seg[0, :n] + seg[1, :n])
        w = seg[1, :n] - seg[0, :n]
        assert load.sum() == pytest.approx(1.0) and np.all(load >= 0)
        # the linear pressure profile's resultant passes through the CoM: the moment of a
        # segment is load * centroid + b w^3 / 12 (b the profile's slope)
        bar = np.sum(w * mid) / w.sum()
        b = (com - bar) / np.sum(w * (mid - bar) ** 2 + w ** 3 / 12)
        if np.all(w * (1 / w.sum() + b * (mid - bar)) > 0):  # no share cut to zero
            assert np.sum(load * mid + b * w ** 3 / 12) == pytest.approx(com, abs=1e-12)
            checked += 1
        else:  # the CoM beyond the contact's kern: the far foot carries nothing
            assert np.min(load) == 0.0
    assert checked >= 2


@pytest.fixture(scope="module")
def coulomb_loc(surrogate):
    from inchworm_lab.model.params import RobotParams
    return Locomotion(RobotParams(friction_law="coulomb"), surrogate)


def test_the_coulomb_line_integral_against_a_dense_sum(coulomb_loc, model):
    """-int K_C dDelta-lambda along legs that cross switches, against 10001 samples."""
    p = coulomb_loc.params
    for a0, a1 in [((0.75, 0.0), (0.75, 0.75)), ((0.7, 0.7), (0.0, 0.7)),
                   ((0.2, 0.0), (0.0, 0.6))]:
        leg = Leg(0.0, 1.0, a0, a1)
        got, err = coulomb_loc.qs_legs([leg])[0]
        s = np.linspace(0, 1, 10001)
        al, ar = leg.at(s)
        d = model.delta_lambda(al, ar)
        co = coulomb(p, model, al, ar, d, model.com_x(al, ar, d))
        k = co.ratio
        want = -np.sum(0.5 * (k[1:] + k[:-1]) * np.diff(d))
        # the dense sum's own error: half a step of Delta-lambda at each jump of K_C
        jumps = int(np.count_nonzero(np.diff(co.holds)))
        slack = (jumps + 1) * np.max(np.abs(np.diff(d)))
        assert jumps >= 1 and got == pytest.approx(want, abs=slack), (a0, a1)
        assert err < 1e-6


def test_the_coulomb_dynamics_tend_to_the_line_integral_on_slow_gaits(coulomb_loc):
    """Two independent computations: the regularised ODE (force balance through inertia)
    and the weighted median's line integral; slower gaits leave inertia less time to act.
    (At 30x the 60 s fall ends a rounding below A = 0 in a + v t, which once stopped the
    run with "actuation amplitudes must be finite and >= 0".)"""
    diffs = []
    for scale in (1, 10, 30):
        g = Trapezoid(4 * scale, 2 * scale, 2 * scale, 12 * scale, 0.75, 2 * scale).gait()
        qs = coulomb_loc.quasi_static(g, 1).displacement_per_cycle_cm[0]
        dyn = coulomb_loc.dynamic(g, 1).displacement_per_cycle_cm[0]
        diffs.append(abs(dyn - qs))
        assert coulomb_loc.inertia_estimate(g) >= diffs[-1]
    assert diffs[1] < diffs[0] / 50 and diffs[1] < 1e-4 and diffs[2] < diffs[1] / 2


def test_a_coulomb_rtol_below_the_floor_is_raised_and_said(coulomb_loc):
    """rtol 1e-12 thinned the tanh layer until one leg ran for minutes (a property test's
    draw); below COULOMB_RTOL_MIN the run is the floor's, and the warnings say so."""
    g = Trapezoid(fall_time_s=2.0).gait()
    tight = coulomb_loc.dynamic(g, 1, rtol=1e-12)
    floor = coulomb_loc.dynamic(g, 1, rtol=COULOMB_RTOL_MIN)
    assert tight.displacement_per_cycle_cm == floor.displacement_per_cycle_cm
    assert any("raised to" in n for n in tight.warnings)
    assert not any("raised to" in n for n in floor.warnings)


def test_a_coulomb_step_has_no_friction_impulse(coulomb_loc):
    """A shape jump moves the feet around a CoM that does not move (bounded friction
    forces give no impulse)."""
    g = Trapezoid(fall_time_s=0.0).gait()
    res = coulomb_loc.dynamic(g, 1, samples_per_piece=2)
    step = next(leg for leg in g.legs() if leg.is_step and leg.moves)
    i = int(np.searchsorted(res.t_s, step.t1_s))  # the leg before ends here, the step next
    assert res.t_s[i] == res.t_s[i + 1] == step.t1_s
    com = coulomb_loc.surrogate.com_x
    before = res.foot_x_cm[i] + float(com(*step.a0))
    after = res.foot_x_cm[i + 1] + float(com(*step.a1))
    assert after == pytest.approx(before, abs=1e-9)


# -- the auto solver ------------------------------------------------------------------------------
def test_the_estimate_bounds_the_measured_inertia_effect_and_picks_quasi_static_when_light(
        paper):
    rows = solver_rows(paper, masses=(1e-3, 1.0, 42.72), speeds=(1.0, 2.0))
    assert all(r.sound for r in rows)
    light = [r for r in rows if r.mass_g == 1e-3]
    assert all(r.choice == "quasi-static" for r in light)
    # the first-order estimate is accurate where it applies: bound = 2 x estimate
    assert all(1.6 < r.bound_mm / r.measured_mm < 2.5 for r in light)
    assert all(r.choice == "dynamic" for r in rows if r.mass_g >= 1.0)
    assert all(r.choice_right for r in rows)


def test_under_coulomb_the_estimate_bounds_the_paper_robots_error(paper, surrogate):
    rows = solver_rows(paper, masses=(42.72,), speeds=(1.0,), laws=("coulomb",))
    assert rows[0].sound and rows[0].measured_mm > 0.01  # near-ties: inertia matters
    loc = Locomotion(paper.replace(friction_law="coulomb"), surrogate)
    g = commanded_actuation(GaitCommand(), 1, loc.params, 1000).gait
    qs = loc.quasi_static(g, 1)
    loose = choose_solver(loc, g, rows[0].bound_mm / 10 * 1.01, qs)
    assert loose.solver == "quasi-static"  # at a tolerance above its bound


# -- whole-body contact ---------------------------------------------------------------------------
def test_a_body_lying_flat_is_one_segment_and_lift_off_keeps_c_but_not_k(paper, model):
    """docs/model.md: a body entirely within f_GND is one segment with the linear stretch
    profile (c = mu_high S, k = mu_high S / 2). At lift-off it splits into two feet: the
    damping c is continuous, the coupling k jumps by mu_high |S/2 - sigma_peak| (splitting
    the flat body at its highest point instead would keep k continuous)."""
    p = paper
    t = np.linspace(0.0, 0.1, 2001)
    al, ar = 0.03 * t / 0.1, 0.01 * t / 0.1
    d = model.delta_lambda(al, ar)
    f = friction(p, model, al, ar, d)
    s_end = p.sigma_min_cm + d
    flat = f.n_segments == 0
    np.testing.assert_allclose(f.damping_g_per_s[flat], p.mu_high_g_per_cm_s * s_end[flat])
    np.testing.assert_allclose(f.coupling_g_per_s[flat],
                               p.mu_high_g_per_cm_s * s_end[flat] / 2)
    i = int(np.argmin(flat)) if not flat.all() else None
    assert i is not None and flat[i - 1] and not flat[i]
    jump_c = abs(f.damping_g_per_s[i] - f.damping_g_per_s[i - 1])
    jump_k = abs(f.coupling_g_per_s[i] - f.coupling_g_per_s[i - 1])
    assert jump_c < 1e-2 * f.damping_g_per_s[i]
    peak = 0.5 * (f.left_len_cm[i] + s_end[i] - f.right_len_cm[i])
    assert jump_k == pytest.approx(p.mu_high_g_per_cm_s * abs(s_end[i] / 2 - peak), rel=0.05,
                                   abs=1e-3)


# -- the laws as objects ---------------------------------------------------------------------------
def test_every_law_is_registered_under_the_name_the_params_accept(paper):
    from inchworm_lab.model.friction import LAWS, law_for, law_named
    from inchworm_lab.model.params import FRICTION_LAWS, ParameterError

    assert tuple(LAWS) == FRICTION_LAWS
    for name in FRICTION_LAWS:
        law = law_for(paper.replace(friction_law=name))
        assert law is LAWS[name] and law.name == name and law.units
    assert law_named("viscous").units == "g/(cm s)"
    assert law_named("coulomb").units == "dimensionless"
    with pytest.raises(ParameterError, match="friction_law must be one of"):
        law_named("stribeck")


class _Recording:
    """A law that is the viscous one and records what the solvers ask it."""

    def __init__(self):
        from inchworm_lab.model.friction import law_named
        self.inner, self.asked = law_named("viscous"), []

    def __getattr__(self, name):
        value = getattr(self.inner, name)
        if callable(value):
            def call(*args, **kwargs):
                self.asked.append(name)
                return value(*args, **kwargs)
            return call
        return value


def test_the_solvers_take_everything_law_specific_from_the_law_object(paper, surrogate):
    """A law given to Locomotion is the only source of the law's physics: a stand-in that
    delegates to the viscous law reproduces the viscous results bit for bit, and each solver
    asked it (no solver decides by the params' friction_law name behind its back)."""
    coulomb_params = paper.replace(friction_law="coulomb")  # the name the stand-in overrides
    law = _Recording()
    loc = Locomotion(coulomb_params, surrogate, law=law)
    ref = Locomotion(paper, surrogate)
    g = Trapezoid(fall_time_s=2.0).gait()
    qs, qs_ref = loc.quasi_static(g, 2), ref.quasi_static(g, 2)
    assert qs.displacement_per_cycle_cm == qs_ref.displacement_per_cycle_cm
    assert qs.estimated_error_cm == qs_ref.estimated_error_cm
    dyn, dyn_ref = loc.dynamic(g, 2, samples_per_piece=2), ref.dynamic(g, 2, samples_per_piece=2)
    assert dyn.displacement_per_cycle_cm == dyn_ref.displacement_per_cycle_cm
    assert dyn.notes == dyn_ref.notes and np.array_equal(dyn.foot_x_cm, dyn_ref.foot_x_cm)
    assert choose_solver(loc, g, 1e-4, qs) == choose_solver(ref, g, 1e-4, qs_ref)
    assert {"quasi_static_legs", "dynamics", "inertia_estimate", "time_constant"} <= set(
        law.asked)


# -- the dynamic pieces' Chebyshev interpolation ----------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.integers(2, 48), st.integers(0, 2**32 - 1),
       st.floats(1e-6, 1e6, allow_nan=False, allow_infinity=False))
def test_the_node_interpolation_is_chebfits_exact_interpolant(n, seed, scale):
    """The matrix the dynamic pieces use gives chebfit's coefficients to rounding, and a
    polynomial of degree n - 1 sampled at the nodes comes back as its own coefficients."""
    from numpy.polynomial import chebyshev as C

    from inchworm_lab.model.friction.viscous import cheb_gauss_interpolation
    rng = np.random.default_rng(seed)
    nodes = np.cos(np.pi * (np.arange(n) + 0.5) / n)
    y = rng.standard_normal((n, 3)) * scale
    m = cheb_gauss_interpolation(n)
    fit = C.chebfit(nodes, y, n - 1)
    np.testing.assert_allclose(m @ y, fit, rtol=0, atol=1e-13 * n * np.abs(y).max())
    coef = rng.standard_normal(n)
    np.testing.assert_allclose(m @ C.chebval(nodes, coef), coef, rtol=0,
                               atol=1e-13 * n * np.abs(coef).max())
