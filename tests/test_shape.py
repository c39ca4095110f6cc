"""The exact shape solver against an independent 30-digit mpmath computation."""

import mp_reference as ref
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.model.params import ParameterError, RobotParams
from inchworm_lab.model.shape import InfeasibleActuation, ShapeModel

TOL_CM = 1e-12
HARD = RobotParams(alpha=1.2, beta=1.1)  # unbounded slope at both ends of each bump


def _check_against_mpmath(params, al, ar):
    model = ShapeModel.of(params)
    d_ref, c_ref = ref.com_x(params.alpha, params.beta, params.sigma_min_cm, params.length_cm,
                             al, ar)
    d = float(model.delta_lambda(al, ar))
    c = float(model.com_x(al, ar))
    assert abs(d - float(d_ref)) <= TOL_CM
    assert abs(c - float(c_ref)) <= TOL_CM


@pytest.mark.parametrize("params,al,ar", [
    (RobotParams(), 0.5, 0.3),
    (RobotParams(), 0.75, 0.75),
    (RobotParams(), 1e-8, 1e-8),       # naive arclength - chord cancels completely here
    (RobotParams(), 0.0, 0.6),
    (HARD, 0.3, 0.2),
    (HARD, 0.05, 0.6),
    (HARD, 1e-8, 0.0),
])
def test_delta_lambda_and_com_match_mpmath(params, al, ar):
    _check_against_mpmath(params, al, ar)


@pytest.mark.parametrize("params", [RobotParams(), HARD])
def test_on_the_feasibility_boundary(params):
    model = ShapeModel.of(params)
    t = float(model.boundary_scale(1.0, 0.4)[0])
    al, ar = t * 1.0, t * 0.4
    assert float(model.delta_lambda(al, ar)) == pytest.approx(0.0, abs=1e-13)
    # mpmath agrees that the body just fits at Delta-lambda = 0
    arc = ref.arclength(params.alpha, params.beta, params.sigma_min_cm, al, ar, 0)
    assert abs(float(arc) - params.length_cm) <= 1e-12
    _check_against_mpmath(params, al * (1 - 1e-9), ar * (1 - 1e-9))


def test_zero_actuation_is_exact(model, paper):
    assert float(model.delta_lambda(0.0, 0.0)) == pytest.approx(paper.max_stretch_cm, abs=1e-15)
    assert float(model.com_x(0.0, 0.0)) == pytest.approx(paper.length_cm / 2, abs=1e-15)


def test_infeasible_names_the_boundary(model):
    with pytest.raises(InfeasibleActuation, match=r"feasible region ends at A=\(0\.88435"):
        model.delta_lambda(1.0, 1.0)


def test_negative_and_nonfinite_actuation_rejected(model):
    with pytest.raises(ValueError, match=">= 0"):
        model.delta_lambda(-0.1, 0.2)
    with pytest.raises(ValueError, match="finite"):
        model.delta_lambda(np.nan, 0.2)


def test_exponents_at_or_below_one_rejected():
    with pytest.raises(ParameterError, match="alpha and beta must both be > 1"):
        RobotParams(alpha=1.0)


amps = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(amps, amps)
def test_constraint_holds_and_mirror_symmetry(model, paper, u, v):
    t = float(model.boundary_scale(u + 1e-3, v + 1e-3)[0])
    al, ar = (u + 1e-3) * t * 0.999, (v + 1e-3) * t * 0.999
    d = float(model.delta_lambda(al, ar))
    assert 0.0 <= d <= paper.max_stretch_cm
    # total arclength is exactly L
    assert abs(float(model.residual(al, ar, d))) <= 1e-13
    # the robot is mirror symmetric: swapping the sides mirrors the shape
    assert float(model.delta_lambda(ar, al)) == pytest.approx(d, abs=1e-13)
    s_end = paper.sigma_min_cm + d
    assert float(model.com_x(ar, al)) == pytest.approx(s_end - float(model.com_x(al, ar)),
                                                       abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.05, 0.95), st.floats(0.0, np.pi / 2))
def test_more_actuation_pulls_the_feet_together(model, u, th):
    t = float(model.boundary_scale(np.cos(th), np.sin(th))[0])
    r = np.array([u, min(u + 0.04, 0.999)]) * t
    d = model.delta_lambda(r * np.cos(th), r * np.sin(th))
    assert d[1] < d[0]


def test_residual_is_increasing_in_delta(model, paper):
    """The root is unique: g(delta) = S + E - L increases on [0, L - sigma_min]."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        al, ar = rng.random(2) * 0.85
        d = np.linspace(0, paper.max_stretch_cm, 400)
        g = model.residual(np.full_like(d, al), np.full_like(d, ar), d)
        assert np.all(np.diff(g) > 0)


def test_height_and_slope_are_consistent(model):
    d = float(model.delta_lambda(0.5, 0.4))
    s = np.linspace(0.01, 6.636 + d - 0.01, 2001)
    f = model.height(s, 0.5, 0.4, d)
    fp = model.slope(s, 0.5, 0.4, d)
    mid = 0.5 * (s[1:] + s[:-1])
    fd = np.diff(f) / np.diff(s)
    # away from the bump ends, where f'' is singular for beta = 2.3 and the FD is poor
    smooth = (np.abs(mid - d) > 0.1) & (np.abs(mid - 6.636) > 0.1)
    assert np.max(np.abs(fd - model.slope(mid, 0.5, 0.4, d))[smooth]) < 1e-5
    assert f[0] > 0 and np.all(np.isfinite(fp))
