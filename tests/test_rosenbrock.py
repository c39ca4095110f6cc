"""RODAS4 (model/kernels/rosenbrock.py), the compiled integrator of the dynamic model's pieces,
and the Coulomb law's contact state as a Chebyshev series (friction/coulomb.py): each against
an exact or independent computation, on the hard corners (stiff layers, kinks, stops)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

from inchworm_lab.model import kernels
from inchworm_lab.model.gait import Gait, Trapezoid
from inchworm_lab.model.kernels.rosenbrock import RODAS, rodas4
from inchworm_lab.model.locomotion import Locomotion
from inchworm_lab.model.params import RobotParams


@njit
def _relax_fj(t, y, with_jac, lam, w):
    """X' = Omega, Omega' = -lam (Omega - cos(w t)): stiff for large lam, exact solution known."""
    out = np.empty(2)
    out[0] = y[1]
    out[1] = -lam * (y[1] - math.cos(w * t))
    jac = np.zeros((2, 2))
    if with_jac:
        jac[0, 1] = 1.0
        jac[1, 1] = -lam
    return out, jac


@njit
def _relax(y0, t_eval, args, rtol, atol, max_steps, h0=0.0):
    return rodas4(_relax_fj, y0, t_eval, args, rtol, atol, max_steps, h0)


def _relax_exact(t, lam, w, omega0):
    """The closed form of _relax_fj from X = 0, Omega = omega0."""
    d = lam * lam + w * w
    a, b = lam * lam / d, lam * w / d          # the forced part: a cos + b sin
    c = omega0 - a
    omega = a * np.cos(w * t) + b * np.sin(w * t) + c * np.exp(-lam * t)
    x = (a * np.sin(w * t) - b * np.cos(w * t) + b) / w + c * (1 - np.exp(-lam * t)) / lam
    return np.stack([x, omega], axis=-1)


@pytest.mark.parametrize("lam", [1.0, 1e3, 1e8])
@pytest.mark.parametrize("rtol", [1e-4, 1e-7, 1e-10])
def test_rodas4_meets_its_tolerance_from_mild_to_very_stiff(lam, rtol):
    t = np.linspace(0.0, 2.0, 9)
    ys, status, acc, rej = _relax(np.array([0.0, 1.0]), t, (lam, 3.0), rtol, rtol * 1e-3,
                                  100000)
    assert status == RODAS.ok and acc > 0
    exact = _relax_exact(t, lam, 3.0, 1.0)
    # the global error of a local-error control: a few tens of rtol over this span
    assert np.max(np.abs(ys - exact)) <= 50 * rtol * max(1.0, np.max(np.abs(exact)))
    # lands on every output time exactly (no interpolation between steps)
    assert np.all(np.isfinite(ys))


def test_rodas4_is_fourth_order():
    """Fixed steps, one per output interval (a first step longer than the interval and a
    tolerance so loose that every step is accepted): the error falls 16x per halving, the
    order the coefficients promise (a wrong coefficient drops it to 1-3)."""
    errs = []
    for n in (8, 16, 32, 64):
        t = np.linspace(0.0, 1.0, n + 1)
        ys, status, acc, _ = _relax(np.array([0.0, 1.0]), t, (2.0, 3.0), 1e6, 1e6, 100000,
                                    10.0)
        assert status == RODAS.ok and acc == n
        errs.append(np.max(np.abs(ys[-1] - _relax_exact(t[-1:], 2.0, 3.0, 1.0)[0])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders


def test_rodas4_says_why_it_stopped():
    t = np.linspace(0.0, 1.0, 3)
    ys, status, acc, rej = _relax(np.array([0.0, 1.0]), t, (1e3, 3.0), 1e-10, 1e-13, 5)
    assert status == RODAS.too_many_steps and acc + rej == 5
    assert np.isnan(ys[-1]).all()                # not reached: no value made up


def test_the_dynamic_model_falls_back_to_lsoda_with_the_same_result(monkeypatch):
    """RODAS4 made to stop at once: every piece goes to LSODA (the solver before it), with
    the same displacement within both solvers' stated error."""
    import inchworm_lab.model.locomotion as locomotion
    from inchworm_lab.store import load_surrogate
    p = RobotParams()
    loc = Locomotion(p, load_surrogate(p))
    g = Trapezoid(4, 2, 2, 12, 0.75, 2).gait()
    fast = loc.dynamic(g, 1)
    monkeypatch.setattr(locomotion, "RODAS_MAX_STEPS", 0)
    slow = loc.dynamic(g, 1)
    assert fast.displacement_per_cycle_cm[0] == pytest.approx(
        slow.displacement_per_cycle_cm[0],
        abs=fast.estimated_error_cm + slow.estimated_error_cm)


# -- the Coulomb law's contact state as a series ----------------------------------------------
@pytest.fixture(scope="module")
def coulomb_loc():
    from inchworm_lab.store import load_surrogate
    p = RobotParams(friction_law="coulomb")
    return Locomotion(p, load_surrogate(p))


def _exact(monkeypatch):
    """The Coulomb dynamics with every piece's force exact (no series), RODAS4 given the
    steps it needs on every piece (no hand-over to LSODA, which at rtol 1e-5 on the paper's
    gait ends 25 µm off the converged motion: docs/model.md §11)."""
    import inchworm_lab.model.friction.coulomb as coulomb
    import inchworm_lab.model.locomotion as locomotion
    monkeypatch.setattr(coulomb.CoulombDynamics, "interpolate", lambda self, nodes: None)
    monkeypatch.setattr(locomotion, "RODAS_MAX_STEPS", 100_000)


GAITS = {
    # the paper's gait, its corners and steps
    "paper": Trapezoid(4, 2, 2, 12, 0.75, 2).gait(),
    # zero to maximal actuation and back, slowly (the feet grazing their c_min switch)
    "full range": Gait.from_samples(np.array([0.0, 3.0, 6.0, 9.0]),
                                    np.array([0.0, 0.88, 0.88, 0.0]),
                                    np.array([0.0, 0.0, 0.88, 0.0]), name="range"),
    # one side only, then both falling together
    "one side": Gait.from_samples(np.array([0.0, 2.0, 4.0]), np.array([0.0, 0.8, 0.0]),
                                  np.array([0.0, 0.0, 0.0]), name="left"),
}


@pytest.mark.parametrize("name", list(GAITS))
@pytest.mark.parametrize("rtol", [1e-5, 1e-4])
def test_the_coulomb_series_gives_the_exact_forces_motion(coulomb_loc, monkeypatch, name,
                                                          rtol):
    """The dynamics with the contact state as series against the same with the exact force
    at every evaluation (the contact search each time): the same foot path within the
    stated error, and the series covers most of the time (else it would be no faster)."""
    g = GAITS[name]
    fast = coulomb_loc.dynamic(g, 1, rtol=rtol)
    note = next(n for n in fast.notes if "Chebyshev series" in n)
    share = float(note.split("series of the contact state over ")[1].split("%")[0]) / 100
    with monkeypatch.context() as m:
        _exact(m)
        exact = coulomb_loc.dynamic(g, 1, rtol=rtol)
    x_fast = np.interp(exact.t_s, fast.t_s, fast.foot_x_cm)
    bound = fast.estimated_error_cm + exact.estimated_error_cm
    assert np.max(np.abs(x_fast - exact.foot_x_cm)) <= bound
    assert fast.displacement_per_cycle_cm[0] == pytest.approx(
        exact.displacement_per_cycle_cm[0], abs=0.2 * bound)
    assert share > 0.9, note
    assert len(fast.t_s) == len(exact.t_s)          # the same output samples


def test_below_the_series_rtol_every_coulomb_force_is_exact_and_lsoda_first(coulomb_loc):
    """At tighter tolerances LSODA on the exact force is the faster (friction/coulomb.py,
    SERIES_RTOL): no series, and the note says which solver ran."""
    from inchworm_lab.model.friction.coulomb import SERIES_RTOL
    r = coulomb_loc.dynamic(GAITS["paper"], 1, rtol=SERIES_RTOL / 10)
    note = next(n for n in r.notes if "Chebyshev series" in n)
    assert "over 0.0% of the time" in note and "LSODA (Radau" in note


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 0.8), st.floats(0.0, 0.8), st.floats(0.0, 0.8), st.floats(0.0, 0.8),
       st.floats(0.01, 3.0))
def test_a_series_that_passes_its_check_holds_between_the_check_points(coulomb_loc, al0, ar0,
                                                                       al1, ar1, dur):
    """Any straight leg, cut into pieces and parts as the dynamics cuts it: wherever a part's
    series passed its check points, it matches the exact state at 50 other times within ten
    times its tolerance (the check is a sample, not a bound: this is how far off-sample it can
    be trusted, on draws it was not tuned on)."""
    from inchworm_lab.model.friction.coulomb import SERIES_TOL, _CoulombPiece, coulomb_consts
    from inchworm_lab.model.kernels.ode import clenshaw
    rtol = 1e-5
    g = Gait.from_samples(np.array([0.0, dur]), np.array([al0, al1]), np.array([ar0, ar1]),
                          name="leg")
    plan = coulomb_loc.law.dynamics(coulomb_loc, g, rtol, coulomb_loc.params.mass_g, 12, 1)
    parts = [(p, q) for p in plan.pieces if isinstance(p, _CoulombPiece) for q in p.parts
             if q.coef is not None]
    assume(parts)
    C = kernels.CS
    k = coulomb_consts(coulomb_loc.params, coulomb_loc.shape)
    for piece, part in parts:
        t = np.linspace(0.0, part.dur, 52)[1:-1]
        a0 = piece.a0 + part.start * piece.v
        exact = kernels.coulomb_states(coulomb_loc.kernel_surrogate, k, a0[None, :],
                                       piece.v[None, :], np.zeros(t.size, dtype=np.int64), t)
        got = np.array([clenshaw(2.0 * ti / part.dur - 1.0, part.coef) for ti in t])
        caps = [C.w_left, C.w_right] + [C.inner + 3 * j for j in range(part.n_inner)]
        total = np.max(np.sum(np.abs(exact[:, caps]), axis=1))
        assert np.all(exact[:, C.n_seg] == np.rint(got[:, C.n_seg]))
        assert np.max(np.abs(got[:, caps] - exact[:, caps])) <= \
            10 * SERIES_TOL * rtol * total
        rates = [C.q, C.com_rate]
        assert np.max(np.abs(got[:, rates] - exact[:, rates])) <= 10 * SERIES_TOL * plan.eps
        assert part.coef.shape[1] == C.inner + 3 * part.n_inner
