"""Exact disc coverage and the disc fit: against independent integration, the disc's area,
finite differences, and the Cramér-Rao bound."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from inchworm_lab.camera.disc import coverage, fisher_xy, fit_disc, paint


def _coverage_by_quad(px, py, cx, cy, r):
    """The same area by adaptive quadrature of the disc's chord clipped to the pixel's rows."""
    def chord(x):
        s = math.sqrt(max(r * r - (x - cx) ** 2, 0.0))
        return max(0.0, min(py + 0.5, cy + s) - max(py - 0.5, cy - s))
    lo, hi = max(px - 0.5, cx - r), min(px + 0.5, cx + r)
    if hi <= lo:
        return 0.0
    brk = [v for v in (cx - math.sqrt(max(r * r - (py - 0.5 - cy) ** 2, 0)),
                       cx + math.sqrt(max(r * r - (py - 0.5 - cy) ** 2, 0)),
                       cx - math.sqrt(max(r * r - (py + 0.5 - cy) ** 2, 0)),
                       cx + math.sqrt(max(r * r - (py + 0.5 - cy) ** 2, 0))) if lo < v < hi]
    return quad(chord, lo, hi, points=brk or None, epsabs=1e-14, epsrel=1e-13, limit=200)[0]


centres = st.floats(-0.5, 0.5)
radii = st.floats(0.3, 15.0)


@settings(max_examples=80, deadline=None)
@given(centres, centres, radii)
@example(0.0, 1e-12, 1.5)  # the circle grazes the pixels' top corners
def test_coverage_sums_to_the_disc_area(dx, dy, r):
    n = int(r) + 3
    total = sum(coverage(x, y, dx, dy, r)[0] for x in range(-n, n + 1) for y in range(-n, n + 1))
    # grazing corners included (hypothesis found one where asin lost 1e-10 of the area)
    assert abs(total - math.pi * r * r) < 1e-13 * max(r * r, 1.0)


@settings(max_examples=25, deadline=None)
@given(centres, centres, st.floats(0.3, 6.0), st.integers(-7, 7), st.integers(-7, 7))
def test_coverage_matches_independent_quadrature(dx, dy, r, px, py):
    assert abs(coverage(px, py, dx, dy, r)[0] - _coverage_by_quad(px, py, dx, dy, r)) < 1e-12


@settings(max_examples=40, deadline=None)
@given(centres, centres, st.floats(0.6, 12.0), st.integers(-13, 13), st.integers(-13, 13))
def test_coverage_gradient_matches_finite_differences(dx, dy, r, px, py):
    c, gx, gy, gr = coverage(px, py, dx, dy, r)
    h = 1e-6
    fd = [(coverage(px, py, dx + h, dy, r)[0] - coverage(px, py, dx - h, dy, r)[0]) / (2 * h),
          (coverage(px, py, dx, dy + h, r)[0] - coverage(px, py, dx, dy - h, r)[0]) / (2 * h),
          (coverage(px, py, dx, dy, r + h)[0] - coverage(px, py, dx, dy, r - h)[0]) / (2 * h)]
    # the gradient is continuous but kinks where the circle passes a pixel corner: there the
    # central difference is off by O(h); elsewhere it is exact to O(h^2)
    assert np.allclose([gx, gy, gr], fd, atol=2e-5)


def test_paint_composites_with_the_exact_coverage():
    img = np.full((30, 30), 40.0)
    paint(img, 14.3, 15.6, 4.2, 200.0)
    ref = np.array([[coverage(x, y, 14.3, 15.6, 4.2)[0] for x in range(30)] for y in range(30)])
    assert np.allclose(img, 40.0 + 160.0 * ref, atol=1e-12)


def _disc_image(cx, cy, r, b=90.0, m=235.0, shape=(48, 48)):
    img = np.full(shape, b)
    paint(img, cx, cy, r, m)
    return img


@pytest.mark.parametrize("r", [1.6, 3.0, 7.3, 14.0])
def test_fit_recovers_a_noise_free_disc(r):
    """To the stopping rule's accuracy: noise-free, the last step is under STEP_MIN_PX, which
    leaves < STEP_RESIDUAL STEP_MIN_PX^2 (2.3e-5 px) of the Gauss-Newton error."""
    rng = np.random.default_rng(int(r * 10))
    for _ in range(10):
        c = 24 + rng.uniform(-0.5, 0.5, 2)
        img = _disc_image(*c, r)
        start = c + rng.uniform(-0.3, 0.3, 2)
        fx, fy, fr, b, m, ok = fit_disc(img, start[0], start[1], r * 1.05, 8)
        assert ok
        assert np.hypot(fx - c[0], fy - c[1]) < 3e-4 and abs(fr - r) < 1e-3
        assert np.allclose([b, m], [90.0, 235.0], atol=0.05)


def test_fit_error_is_at_the_cramer_rao_bound():
    """300 noisy 8-bit discs: the RMS error of the centre is within 15% of the bound (the
    Fisher information of the disc over its known surround, which the fit does not know),
    and unbiased."""
    rng = np.random.default_rng(5)
    r, sigma = 3.0, 5.0
    errs, bound = [], []
    for _ in range(300):
        c = 24 + rng.uniform(-0.5, 0.5, 2)
        img = _disc_image(*c, r)
        noisy = np.clip(np.round(img + rng.normal(0, sigma, img.shape)), 0, 255).astype(np.uint8)
        start = c + rng.uniform(-0.08, 0.08, 2)  # a thresholded centroid errs by about that
        fx, fy, *_, ok = fit_disc(noisy, start[0], start[1], r, 4)
        assert ok
        errs.append((fx - c[0], fy - c[1]))
        f = fisher_xy(np.full(img.shape, 90.0), c[0], c[1], r, 235.0) / sigma ** 2
        bound.append(np.trace(np.linalg.inv(f)))
    errs = np.array(errs)
    ratio = np.sqrt(np.mean(np.sum(errs ** 2, axis=1)) / np.mean(bound))
    assert 0.85 < ratio < 1.15, ratio
    assert np.all(np.abs(errs.mean(axis=0)) < 3 * np.sqrt(np.mean(bound) / 2 / len(errs)))


def test_fisher_information_matches_finite_differences_of_the_rendering():
    back = np.full((30, 30), 60.0)
    back[:, 16:] = 100.0  # a stepped surround
    f = fisher_xy(back, 14.6, 15.2, 3.4, 220.0)
    h = 1e-5
    grads = []
    for d in ((h, 0), (0, h)):
        plus, minus = back.copy(), back.copy()
        paint(plus, 14.6 + d[0], 15.2 + d[1], 3.4, 220.0)
        paint(minus, 14.6 - d[0], 15.2 - d[1], 3.4, 220.0)
        grads.append(((plus - minus) / (2 * h)).ravel())
    g = np.array(grads)
    assert np.allclose(f, g @ g.T, rtol=1e-6)


def test_fit_declines_what_it_cannot_fit():
    img = _disc_image(24.2, 23.9, 3.0)
    # too close to the border
    assert not fit_disc(img, 2.0, 2.0, 3.0, 4)[-1]
    # a flat window: no edge, singular
    assert not fit_disc(np.full((48, 48), 90.0), 24.0, 24.0, 3.0, 4)[-1]
    # a start too far off for the window: the step leaves it, the start comes back
    out = fit_disc(img, 30.0, 30.0, 3.0, 4)
    assert not out[-1] and out[:2] == (30.0, 30.0)


def test_stopping_early_costs_a_negligible_fraction_of_the_bound(tmp_path):
    """The fit stops once an exact step is small against the centre's own standard error;
    against the same fit iterated to 1e-10 px, what that leaves is a few percent of the
    Cramér-Rao bound (RMS), so under 1% added in quadrature."""
    import importlib.util

    from inchworm_lab.camera import disc

    source = Path(disc.__file__).read_text()
    assert "STEP_MIN_PX, STEP_MAX_PX = 0.003, 0.03" in source
    path = tmp_path / "disc_to_convergence.py"
    path.write_text(source.replace("STEP_MIN_PX, STEP_MAX_PX = 0.003, 0.03",
                                   "STEP_MIN_PX, STEP_MAX_PX = 1e-10, 1e-10"))
    spec = importlib.util.spec_from_file_location("disc_to_convergence", path)
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    rng = np.random.default_rng(11)
    for r, sigma in ((3.0, 2.0), (9.0, 10.0)):
        gaps, bound = [], []
        for _ in range(60):
            c = 24 + rng.uniform(-0.5, 0.5, 2)
            img = _disc_image(*c, r)
            noisy = np.clip(np.round(img + rng.normal(0, sigma, img.shape)), 0, 255)
            noisy = noisy.astype(np.uint8)
            start = c + rng.uniform(-0.08, 0.08, 2)
            a = fit_disc(noisy, start[0], start[1], r, 4)
            b = ref.fit_disc(noisy, start[0], start[1], r, 60)
            assert a[-1] and b[-1]
            gaps.append(math.hypot(a[0] - b[0], a[1] - b[1]))
            f = fisher_xy(np.full(img.shape, 90.0), c[0], c[1], r, 235.0) / sigma ** 2
            bound.append(np.trace(np.linalg.inv(f)))
        assert np.sqrt(np.mean(np.square(gaps)) / np.mean(bound)) < 0.1


@pytest.mark.parametrize("blur", [0.5, 1.0, 1.5])
def test_a_blurred_disc_is_fitted_at_its_bound(blur):
    """Issue 11: under a Gaussian lens blur the blurred-disc fit's centre error is within 1.3x
    the Cramér-Rao bound of the blurred disc (uniform surround), where the sharp disc fit is
    biased (2-5x at sigma 1-1.5 px)."""
    import cv2

    from inchworm_lab.camera import disc as D

    rng = np.random.default_rng(3)
    r, noise = 3.0, 2.0
    blurred, sharp, bound = [], [], []
    for _ in range(150):
        cx, cy = 20 + rng.uniform(0, 1), 20 + rng.uniform(0, 1)
        base = np.full((41, 41), 90.0)
        img = base.copy()
        D.paint(img, cx, cy, r, 235.0)
        img = cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0, noise, base.shape)
        fx, fy, _, _, _, ok = D.fit_blurred_disc(img, cx + 0.3, cy - 0.2, r, blur, 10, D.GL_X,
                                                 D.GL_W)
        sx, sy, _, _, _, sok = D.fit_disc(img, cx + 0.3, cy - 0.2, r, 4)
        assert ok and sok
        blurred.append(np.hypot(fx - cx, fy - cy))
        sharp.append(np.hypot(sx - cx, sy - cy))
        grads = []
        for dx, dy in ((1e-3, 0.0), (0.0, 1e-3)):
            p, q = base.copy(), base.copy()
            D.paint(p, cx + dx, cy + dy, r, 235.0)
            D.paint(q, cx - dx, cy - dy, r, 235.0)
            grads.append(cv2.GaussianBlur((p - q) / 2e-3, (0, 0), blur).ravel())
        g = np.array(grads)
        bound.append(np.trace(np.linalg.inv(g @ g.T)) * noise ** 2)
    crb = np.sqrt(np.mean(bound))
    ours = np.sqrt(np.mean(np.square(blurred)))
    print(f"blur {blur}: blurred fit {ours / crb:.2f}x, sharp fit "
          f"{np.sqrt(np.mean(np.square(sharp))) / crb:.2f}x the bound")
    assert ours < 1.3 * crb
    if blur >= 1.0:
        assert np.sqrt(np.mean(np.square(sharp))) > 2 * crb


def test_bench_track_blur_rows_put_the_blurred_fit_near_its_bound():
    from inchworm_lab.bench.track import blur_rows
    from inchworm_lab.model.params import RobotParams
    from inchworm_lab.model.shape_fit import ShapeFitter
    from inchworm_lab.store import load_surrogate

    rows = blur_rows(ShapeFitter(load_surrogate(RobotParams())), np.random.default_rng(0),
                     quick=True)
    by = {(r["size"], r["method"].endswith("blur known")): r for r in rows}
    for blur in ("0.5", "1", "1.5"):
        known, sharp = by[(f"640x480 blur {blur}", True)], by[(f"640x480 blur {blur}", False)]
        assert known["misses"] == known["false_positives"] == 0
        assert known["rms_px"] < 1.5 * known["crb_px"] and known["rms_px"] < sharp["rms_px"]
