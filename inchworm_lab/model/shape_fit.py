"""Fit the shape parameters A = (A_L, A_R) and the body pose to measured marker positions
(paper Fig. 7b), frame by frame.

Model: the markers sit at fixed arclength fractions u_k of the body (calibrated; default seven
equally spaced from foot to foot). A marker at arclength s = u L lies at (sigma(s), f(sigma(s)))
in the left-foot frame, where sigma(s) inverts the cumulative arclength; the frame is placed in
the image plane (mm) by a rotation theta and a translation (x0, y0). Unknowns
p = (A_L, A_R, x0, y0, theta), solved by a compiled Levenberg-Marquardt loop
(kernels.marker_fit) from the previous frame's solution when there is one, else from a flat
body laid along the first and last markers; when that does not converge, by
scipy.optimize.least_squares (bounded A >= 0) from the same start. The covariance
(J^T J)^-1 s^2 is also the Cramér-Rao bound for isotropic Gaussian marker noise of variance
s^2, which the tests check the fit attains.

Reference marker positions (`body_points_many`, `marker_body_points_cm`): Simpson's rule of
sqrt(1 + f'^2) on GRID points graded towards the bump ends, inverted by cubic Hermite
interpolation; against the exact arclength (scipy quad) the arclength at each marker is within
1e-7 cm (tested at 1e-6). The fit evaluates them, and their derivatives in A, through a
MarkerSurrogate: Chebyshev patches over the feasible domain like the shape surrogate, validated
against the reference to MARKER_TOL_CM = 2e-5 cm (2e-4 mm), 500x below 0.1 mm of marker
noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.integrate import cumulative_simpson
from scipy.optimize import least_squares

from ..progress import SILENT, Progress
from . import kernels
from .params import RobotParams
from .shape import InfeasibleActuation, ShapeModel
from .surrogate import MEMORY, ShapeSurrogate, load_or_build

GRID = 401
MARKER_TOL_CM = 2e-5
MARKER_DEGREE = 10


class ShapeSource(Protocol):
    """A shape and its feet offset: a certified surrogate, or the exact model."""

    @property
    def shape(self) -> ShapeModel: ...

    @property
    def params(self) -> RobotParams: ...

    def delta_lambda(self, a_left, a_right) -> np.ndarray: ...


def marker_body_points_cm(sur: ShapeSource, fractions: np.ndarray, a_left, a_right
                          ) -> np.ndarray:
    """Reference marker positions (M, K, 2), cm, left-foot body frame, for M shapes.

    Cumulative arclength by Simpson's rule on GRID points, a fixed number in each of
    [0, Delta-lambda], [Delta-lambda, sigma_min] and [sigma_min, S] and graded towards their
    ends (the bump ends, where f' ~ x**(beta-2) is not smooth, so the result is smooth in A),
    inverted at the markers' arclengths by cubic Hermite interpolation (d sigma / ds =
    1 / sqrt(1 + f'^2) at the nodes)."""
    shape, params = sur.shape, sur.params
    al, ar = np.asarray(a_left, float).ravel(), np.asarray(a_right, float).ravel()
    d = sur.delta_lambda(al, ar)
    sm = params.sigma_min_cm
    s_end = sm + d
    lo, mid = np.minimum(d, sm), np.maximum(d, sm)
    # nodes graded towards each bump end, where f' ~ x**(beta-2) has an unbounded derivative:
    # on each of [0, lo], [lo, mid], [mid, S], sigma = a + (b - a) g(u), g = smoothstep, and
    # the cumulative Simpson rule in u of sqrt(1 + f'^2) g'(u) (g' = 0 at the part's ends)
    sigs, cums, slopes = [], [], []
    offset = np.zeros((len(al), 1))
    for i, (a, b, n) in enumerate(((0.0, lo, GRID // 4), (lo, mid, GRID // 2),
                                   (mid, s_end, GRID - GRID // 4 - GRID // 2 + 2))):
        u = np.linspace(0.0, 1.0, n)
        a = np.broadcast_to(np.asarray(a, float), al.shape)[:, None]
        width = b[:, None] - a
        sig_p = a + width * (u * u * (3.0 - 2.0 * u))
        slope = shape.slope(sig_p, al[:, None], ar[:, None], d[:, None])
        with np.errstate(invalid="ignore"):
            g = np.sqrt(1.0 + slope * slope) * width * (6.0 * u * (1.0 - u))
        # at a bump's end with an exponent below 2 the slope is infinite while g' = 0: the
        # integrand's limit there is 0 for exponents > 1.5 (f' ~ x**(e-2), x ~ u**2)
        g = np.where(np.isfinite(g), g, 0.0)
        cum_p = offset + cumulative_simpson(g, dx=1.0 / (n - 1), axis=1, initial=0.0)
        offset = cum_p[:, -1:]
        keep = slice(0 if i == 0 else 1, None)  # shared end nodes once
        sigs.append(sig_p[:, keep])
        cums.append(cum_p[:, keep])
        slopes.append(slope[:, keep])
    sig = np.concatenate(sigs, axis=1)
    cum = np.concatenate(cums, axis=1)
    slope = np.concatenate(slopes, axis=1)  # the nodes' slopes, as the rule used them
    ds = np.sqrt(1.0 + slope * slope)
    scale = params.length_cm / cum[:, -1:]  # the rule's small error, spread to end at L
    cum *= scale
    target = fractions[None, :] * params.length_cm
    j = np.clip((cum[:, None, :] <= target[:, :, None]).sum(axis=2) - 1, 0, sig.shape[1] - 2)
    rows = np.arange(len(al))[:, None]
    c0, c1 = cum[rows, j], cum[rows, j + 1]
    s0, s1 = sig[rows, j], sig[rows, j + 1]
    w = c1 - c0
    m0, m1 = 1.0 / (ds[rows, j] * scale), 1.0 / (ds[rows, j + 1] * scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(w > 0, (target - c0) / w, 0.0)
    t2, t3 = t * t, t * t * t
    sig_k = ((2 * t3 - 3 * t2 + 1) * s0 + (t3 - 2 * t2 + t) * w * m0
             + (-2 * t3 + 3 * t2) * s1 + (t3 - t2) * w * m1)
    f_k = shape.height(sig_k, al[:, None], ar[:, None], d[:, None])
    return np.stack([sig_k, f_k], axis=-1)


class MarkerSurrogate(ShapeSurrogate):
    """The markers' body-frame positions x_k(A), y_k(A) (cm) and their gradients, certified
    against marker_body_points_cm over the feasible domain (outputs x_0.., then y_0..)."""

    def __init__(self, params, tol_cm=MARKER_TOL_CM, degree=MARKER_DEGREE, *, base, fractions,
                 shape=None, progress: Progress = SILENT):
        self.base = base
        self.fractions = np.asarray(fractions, float)
        super().__init__(params, tol_cm, degree, shape=shape or base.shape, progress=progress)

    @property
    def outputs(self) -> tuple[str, ...]:
        k = len(self.fractions)
        return tuple(f"x{i}_cm" for i in range(k)) + tuple(f"y{i}_cm" for i in range(k))

    def _exact(self, al, ar):
        pts = marker_body_points_cm(self.base, self.fractions, al, ar)
        return np.concatenate([pts[..., 0], pts[..., 1]], axis=-1)


def load_marker_surrogate(base: ShapeSurrogate, fractions, progress: Progress = SILENT
                          ) -> MarkerSurrogate:
    fr = np.asarray(fractions, float)
    store = base.store if base.store is not None else MEMORY
    return load_or_build(MarkerSurrogate, base.params, MARKER_TOL_CM, MARKER_DEGREE, store,
                         progress=progress, tag=f"{GRID}|{fr.tolist()!r}", base=base,
                         fractions=fr, shape=base.shape)


@dataclass(frozen=True)
class FitResult:
    a_left: float
    a_right: float
    pose: tuple[float, float, float]  # x0_mm, y0_mm, theta_rad of the left foot
    covariance: np.ndarray            # 5x5 over (A_L, A_R, x0, y0, theta)
    residual_rms_mm: float
    n_markers: int
    predicted_mm: np.ndarray          # (K, 2) model marker positions, all K markers
    ok: bool
    reason: str = ""

    @property
    def sigma_a(self) -> tuple[float, float]:
        return float(np.sqrt(self.covariance[0, 0])), float(np.sqrt(self.covariance[1, 1]))


def marker_fractions(params: RobotParams, n: int) -> np.ndarray:
    """The markers' arclength fractions: the robot calibration's when it has n, else n
    equally spaced from foot to foot."""
    fr = params.marker_fractions
    return np.array(fr, float) if len(fr) == n else np.linspace(0.0, 1.0, n)


class ShapeFitter:
    """Fits frames for one robot; `fractions` are the markers' arclength positions in [0, 1]."""

    def __init__(self, surrogate: ShapeSurrogate, fractions=None, max_rms_mm: float = 1.0):
        self.sur = surrogate
        self.shape = surrogate.shape
        self.params = surrogate.params
        self.fractions = (marker_fractions(self.params, 7) if fractions is None
                          else np.asarray(fractions, float))
        self.max_rms_mm = max_rms_mm
        self._markers: MarkerSurrogate | None = None

    @property
    def markers(self) -> MarkerSurrogate:
        """The fit's marker model, loaded (or built and cached) on first use: a simulated
        scene only renders the reference positions and never needs it."""
        return self.prepare()

    def prepare(self, progress: Progress = SILENT) -> MarkerSurrogate:
        """Load (or build, reporting to `progress`, and cache) the marker model now."""
        if self._markers is None:
            self._markers = load_marker_surrogate(self.sur, self.fractions, progress)
        return self._markers

    def body_points_mm(self, a_left: float, a_right: float) -> np.ndarray:
        """Marker positions (K, 2) in the left-foot body frame, mm."""
        return self.body_points_many(np.array([a_left]), np.array([a_right]))[0]

    def body_points_many(self, a_left: np.ndarray, a_right: np.ndarray) -> np.ndarray:
        """Reference marker positions (M, K, 2) for M shapes (the truth a simulated scene
        renders; the fit uses their certified surrogate, `model_mm`)."""
        return marker_body_points_cm(self.sur, self.fractions, a_left, a_right) * 10.0

    def curve_mm(self, fit: FitResult, points: int = 32) -> np.ndarray:
        """The fitted body as a curve (points, 2) in the image plane, mm (the shape f over
        the feet line, placed by the fitted pose); empty when the fit failed."""
        if not fit.ok:
            return np.empty((0, 2))
        d = float(self.sur.delta_lambda(fit.a_left, fit.a_right))
        sig = np.linspace(0.0, self.params.sigma_min_cm + d, points)
        body = np.column_stack([sig, self.shape.height(sig, fit.a_left, fit.a_right, d)]) * 10
        x0, y0, th = fit.pose
        c, s = np.cos(th), np.sin(th)
        return body @ np.array([[c, s], [-s, c]]) + [x0, y0]

    def model_mm(self, p: np.ndarray) -> np.ndarray:
        """Model marker positions (K, 2) in the image plane, mm, at p = (A_L, A_R, x0, y0,
        theta), from the marker surrogate."""
        k = len(self.fractions)
        v = self.markers.evaluate(p[0], p[1]) * 10.0
        pts = np.stack([v[:k], v[k:]], axis=-1)
        c, s = np.cos(p[4]), np.sin(p[4])
        return pts @ np.array([[c, s], [-s, c]]) + p[2:4]

    def fit(self, measured_mm: np.ndarray, guess: FitResult | None = None) -> FitResult:
        """measured_mm (K, 2) with NaN rows for markers not seen."""
        meas = np.asarray(measured_mm, float).reshape(len(self.fractions), 2)
        seen = np.all(np.isfinite(meas), axis=1)
        n = int(seen.sum())
        if n < 3:
            return self._failed(f"only {n} markers seen (need 3)", guess)
        p0 = None
        if guess is not None and guess.ok:
            fast = self._fit_warm(meas, seen, np.array([guess.a_left, guess.a_right,
                                                        *guess.pose]))
            if fast is not None:
                return fast
            if kernels.surrogate_feasible(self.markers.kernel_data, guess.a_left,
                                          guess.a_right):
                p0 = np.array([guess.a_left, guess.a_right, *guess.pose])
        if p0 is None:  # no usable guess: the flat body along the first and last markers
            first = meas[seen][0] - self.body_points_mm(0, 0)[np.flatnonzero(seen)[0]]
            v = meas[seen][-1] - meas[seen][0]
            p0 = np.array([0.2 * self.params.a_max_cm, 0.2 * self.params.a_max_cm,
                           *first, np.arctan2(v[1], v[0])])
            # the compiled Levenberg-Marquardt usually gets there from this start too; the
            # bounded trust-region solver below is the fallback
            fast = self._fit_warm(meas, seen, p0, max_iter=60)
            if fast is not None and fast.ok:
                return fast
        t_max = float(self.shape.boundary_scale(1.0, 1.0)[0]) * 2.0

        def resid(p):
            try:
                return (self.model_mm(p)[seen] - meas[seen]).ravel()
            except InfeasibleActuation:
                return np.full(2 * n, 1e3)

        hi = [max(t_max, 2.0), max(t_max, 2.0), np.inf, np.inf, np.inf]
        sol = least_squares(resid, p0, bounds=([0, 0, -np.inf, -np.inf, -np.inf], hi),
                            x_scale=[0.1, 0.1, 1.0, 1.0, 0.01], xtol=1e-10, ftol=1e-12)
        r = sol.fun
        dof = max(2 * n - 5, 1)
        s2 = float(r @ r) / dof
        jtj = sol.jac.T @ sol.jac
        cov = np.linalg.pinv(jtj) * s2
        rms = float(np.sqrt(np.mean(r * r)))
        p = sol.x
        ok = bool(sol.success) and rms <= self.max_rms_mm and bool(np.all(np.abs(r) < 1e2))
        return FitResult(float(p[0]), float(p[1]), (float(p[2]), float(p[3]), float(p[4])),
                         cov, rms, n, self.model_mm(p), ok,
                         "" if ok else f"residual RMS {rms:.3g} mm above {self.max_rms_mm}")

    def _fit_warm(self, meas: np.ndarray, seen: np.ndarray, p: np.ndarray,
                  max_iter: int = 12) -> FitResult | None:
        """Levenberg-Marquardt from p (compiled, kernels.marker_fit); None to fall back to
        the bounded least_squares (no convergence, or A leaving the feasible region)."""
        n = int(seen.sum())
        p = np.array(p, dtype=float)
        model = np.empty((len(self.fractions), 2))
        jtj = np.empty((5, 5))
        ok, cost = kernels.marker_fit(self.markers.kernel_data,
                                      np.where(seen[:, None], meas, 0.0), seen, p, max_iter,
                                      model, jtj)
        if not ok:
            return None
        dof = max(2 * n - 5, 1)
        try:
            cov = np.linalg.inv(jtj) * (cost / dof)
        except np.linalg.LinAlgError:
            cov = np.linalg.pinv(jtj) * (cost / dof)
        rms = float(np.sqrt(cost / (2 * n)))
        good = rms <= self.max_rms_mm
        return FitResult(float(p[0]), float(p[1]), (float(p[2]), float(p[3]), float(p[4])),
                         cov, rms, n, model, good,
                         "" if good else f"residual RMS {rms:.3g} mm above {self.max_rms_mm}")

    def _failed(self, reason: str, guess: FitResult | None) -> FitResult:
        k = len(self.fractions)
        return FitResult(np.nan, np.nan, (np.nan, np.nan, np.nan), np.full((5, 5), np.nan),
                         np.nan, 0, np.full((k, 2), np.nan), False, reason)

    def cramer_rao(self, p: np.ndarray, noise_mm: float, seen=None) -> np.ndarray:
        """The Cramér-Rao covariance of (A_L, A_R, x0, y0, theta) at p for isotropic Gaussian
        marker noise: (J^T J)^-1 noise^2, J by central differences of the model."""
        seen = np.ones(len(self.fractions), bool) if seen is None else np.asarray(seen)
        h = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-8])
        cols = []
        for i in range(5):
            e = np.zeros(5)
            e[i] = h[i]
            cols.append(((self.model_mm(p + e) - self.model_mm(p - e))[seen] / (2 * h[i])).ravel())
        j = np.column_stack(cols)
        return np.linalg.inv(j.T @ j) * noise_mm ** 2
