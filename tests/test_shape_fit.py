"""The A(t) fit against synthetic markers with exact truth and against its Cramér-Rao bound."""

import numpy as np
import pytest

from inchworm_lab.model.shape_fit import ShapeFitter


@pytest.fixture(scope="module")
def fitter(surrogate):
    return ShapeFitter(surrogate)


def test_marker_geometry_matches_exact_arclength(fitter, model):
    """Markers at arclength fractions: consecutive chord lengths never exceed the arc, the
    end markers are the feet, and the exact arclength between markers is L/6."""
    al, ar = 0.6, 0.4
    pts = fitter.body_points_mm(al, ar)
    d = float(model.delta_lambda(al, ar))
    assert np.allclose(pts[0], [0, 0], atol=1e-12)
    assert pts[-1][0] == pytest.approx((6.636 + d) * 10, abs=1e-9) and abs(pts[-1][1]) < 1e-9
    # exact arclength up to each marker's sigma, by the package's excess integrals on a fine rule
    from scipy.integrate import quad
    for k in range(1, 6):
        sig = pts[k][0] / 10
        arc = quad(lambda s: np.sqrt(1 + model.slope(s, al, ar, d) ** 2), 0, sig,
                   points=[x for x in (d, 6.636) if x < sig], limit=200, epsabs=1e-12)[0]
        assert arc == pytest.approx(8.9 * k / 6, abs=1e-6)


def test_exact_markers_are_fitted_exactly(fitter):
    truth = np.array([0.5, 0.3, 120.0, 40.0, 0.05])
    meas = fitter.model_mm(truth)
    res = fitter.fit(meas)
    assert res.ok and res.residual_rms_mm < 1e-6
    assert res.a_left == pytest.approx(0.5, abs=1e-6)
    assert res.a_right == pytest.approx(0.3, abs=1e-6)


def test_noise_attains_the_cramer_rao_bound(fitter):
    rng = np.random.default_rng(5)
    truth = np.array([0.6, 0.45, 100.0, 30.0, -0.02])
    noise = 0.1  # mm
    clean = fitter.model_mm(truth)
    crb = fitter.cramer_rao(truth, noise)
    errs = []
    prev = None
    for _ in range(150):
        res = fitter.fit(clean + rng.normal(0, noise, clean.shape), guess=prev)
        assert res.ok
        errs.append([res.a_left - truth[0], res.a_right - truth[1]])
        prev = res
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    bound = np.sqrt(np.diag(crb)[:2])
    assert np.all(rms <= 1.5 * bound)
    assert np.all(rms >= 0.5 * bound)  # the bound is real, not a loose cushion


def test_missing_markers_are_predicted_and_flagged(fitter):
    truth = np.array([0.4, 0.6, 50.0, 10.0, 0.0])
    meas = fitter.model_mm(truth)
    meas[3] = np.nan  # hidden by the tether
    res = fitter.fit(meas)
    assert res.ok and res.n_markers == 6
    assert np.allclose(res.predicted_mm[3], fitter.model_mm(truth)[3], atol=1e-5)
    meas[:5] = np.nan
    bad = fitter.fit(meas)
    assert not bad.ok and "only 2 markers" in bad.reason


def test_marker_surrogate_meets_its_bound(fitter):
    """The fit's marker model (certified surrogate) against the reference marker positions at
    points of its own seed, boundary included."""
    from inchworm_lab.model.shape_fit import MARKER_TOL_CM
    sur = fitter.markers
    al, ar = sur.sample_domain(n_grid=23, n_random=400, seed=11)
    ref = fitter.body_points_many(al, ar) / 10.0
    k = len(fitter.fractions)
    v = sur.evaluate(al, ar)
    err = np.max(np.abs(np.stack([v[:, :k], v[:, k:]], axis=-1) - ref))
    assert err <= MARKER_TOL_CM


def test_compiled_fit_finds_the_least_squares_optimum(fitter):
    """The compiled Levenberg-Marquardt, from a cold start and from a nearby guess, and scipy's
    least_squares on the same residuals reach the same minimum."""
    from scipy.optimize import least_squares
    rng = np.random.default_rng(8)
    truth = np.array([0.55, 0.35, 80.0, 20.0, 0.03])
    meas = fitter.model_mm(truth) + rng.normal(0, 0.1, (7, 2))
    ref = least_squares(lambda p: (fitter.model_mm(p) - meas).ravel(), truth, xtol=1e-12,
                        ftol=1e-14, x_scale=[0.1, 0.1, 1.0, 1.0, 0.01])
    cold = fitter.fit(meas)
    guess = fitter.fit(fitter.model_mm(truth + [0.02, -0.02, 0.5, -0.5, 0.01]))
    warm = fitter.fit(meas, guess=guess)
    for res in (cold, warm):
        assert res.ok
        np.testing.assert_allclose([res.a_left, res.a_right, *res.pose], ref.x, atol=1e-6)
        assert res.residual_rms_mm == pytest.approx(np.sqrt(np.mean(ref.fun ** 2)), rel=1e-6)
    np.testing.assert_allclose(warm.covariance, cold.covariance, rtol=1e-3, atol=1e-12)


def test_warm_fit_from_an_infeasible_guess_falls_back(fitter):
    truth = np.array([0.4, 0.3, 60.0, 15.0, 0.0])
    meas = fitter.model_mm(truth)
    bad = fitter.fit(meas)
    bad = type(bad)(5.0, 5.0, bad.pose, bad.covariance, bad.residual_rms_mm, bad.n_markers,
                    bad.predicted_mm, True)
    assert fitter._fit_warm(meas, np.ones(7, bool), np.array([5.0, 5.0, *bad.pose])) is None
    res = fitter.fit(meas, guess=bad)
    assert res.ok and res.a_left == pytest.approx(0.4, abs=1e-6)
