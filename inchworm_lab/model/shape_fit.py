"""Fit the shape parameters A = (A_L, A_R) and the body pose to measured marker positions
(paper Fig. 7b), frame by frame.

Model: the markers sit at fixed arclength fractions u_k of the body (calibrated; default seven
equally spaced from foot to foot). A marker at arclength s = u L lies at (sigma(s), f(sigma(s)))
in the left-foot frame, where sigma(s) inverts the cumulative arclength; the frame is placed in
the image plane (mm) by a rotation theta and a translation (x0, y0). Unknowns
p = (A_L, A_R, x0, y0, theta), solved by scipy.optimize.least_squares (bounded A >= 0) from a
cold start, and by Levenberg-Marquardt steps from the previous frame's solution when there is
one (analytic pose Jacobian, forward differences for A; it falls back to least_squares if it
does not converge). The covariance (J^T J)^-1 s^2 is also the Cramér-Rao bound
for isotropic Gaussian marker noise of variance s^2, which the tests check the fit attains.

Cumulative arclength: trapezoid rule of sqrt(1 + f'^2) on GRID points of [0, S] (the slope is
bounded for alpha, beta >= 2); its error for the paper robot is < 2e-5 mm at marker positions
(tests compare against the exact arclength), far below marker noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .shape import InfeasibleActuation
from .surrogate import ShapeSurrogate

GRID = 801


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


class ShapeFitter:
    """Fits frames for one robot; `fractions` are the markers' arclength positions in [0, 1]."""

    def __init__(self, surrogate: ShapeSurrogate, fractions=None, max_rms_mm: float = 1.0):
        self.sur = surrogate
        self.shape = surrogate.shape
        self.params = surrogate.params
        self.fractions = (np.linspace(0.0, 1.0, 7) if fractions is None
                          else np.asarray(fractions, float))
        self.max_rms_mm = max_rms_mm

    def body_points_mm(self, a_left: float, a_right: float) -> np.ndarray:
        """Marker positions (K, 2) in the left-foot body frame, mm."""
        return self.body_points_many(np.array([a_left]), np.array([a_right]))[0]

    def body_points_many(self, a_left: np.ndarray, a_right: np.ndarray) -> np.ndarray:
        """Marker positions (M, K, 2) for M shapes at once (one surrogate call)."""
        al, ar = np.asarray(a_left, float), np.asarray(a_right, float)
        d = self.sur.delta_lambda(al, ar)
        s_end = self.params.sigma_min_cm + d
        sig = s_end[:, None] * np.linspace(0.0, 1.0, GRID)[None, :]
        slope = self.shape.slope(sig, al[:, None], ar[:, None], d[:, None])
        ds = np.sqrt(1.0 + slope * slope)
        seg = 0.5 * (ds[:, 1:] + ds[:, :-1]) * np.diff(sig, axis=1)
        cum = np.concatenate([np.zeros((len(al), 1)), np.cumsum(seg, axis=1)], axis=1)
        cum *= self.params.length_cm / cum[:, -1:]  # the rule's small error, spread to end at L
        s = self.fractions * self.params.length_cm
        sig_k = np.stack([np.interp(s, cum[m], sig[m]) for m in range(len(al))])
        f_k = self.shape.height(sig_k, al[:, None], ar[:, None], d[:, None])
        return np.stack([sig_k, f_k], axis=-1) * 10.0

    def model_mm(self, p: np.ndarray) -> np.ndarray:
        pts = self.body_points_mm(p[0], p[1])
        c, s = np.cos(p[4]), np.sin(p[4])
        return pts @ np.array([[c, s], [-s, c]]) + p[2:4]

    def fit(self, measured_mm: np.ndarray, guess: FitResult | None = None) -> FitResult:
        """measured_mm (K, 2) with NaN rows for markers not seen."""
        meas = np.asarray(measured_mm, float).reshape(len(self.fractions), 2)
        seen = np.all(np.isfinite(meas), axis=1)
        n = int(seen.sum())
        if n < 3:
            return self._failed(f"only {n} markers seen (need 3)", guess)
        if guess is not None and guess.ok:
            fast = self._fit_warm(meas, seen, np.array([guess.a_left, guess.a_right,
                                                        *guess.pose]))
            if fast is not None:
                return fast
            p0 = np.array([guess.a_left, guess.a_right, *guess.pose])
        else:
            first = meas[seen][0] - self.body_points_mm(0, 0)[np.flatnonzero(seen)[0]]
            v = meas[seen][-1] - meas[seen][0]
            p0 = np.array([0.2 * self.params.a_max_cm, 0.2 * self.params.a_max_cm,
                           *first, np.arctan2(v[1], v[0])])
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
        ok = bool(sol.success) and rms <= self.max_rms_mm and np.all(np.abs(r) < 1e2)
        return FitResult(float(p[0]), float(p[1]), (float(p[2]), float(p[3]), float(p[4])),
                         cov, rms, n, self.model_mm(p), ok,
                         "" if ok else f"residual RMS {rms:.3g} mm above {self.max_rms_mm}")

    def _jacobian(self, p: np.ndarray, seen: np.ndarray):
        """Model markers at p and the Jacobian of the seen ones (2n x 5): forward differences
        for the two shape columns, analytic for the pose (translation, rotation)."""
        h = 1e-6 * np.maximum(1.0, np.abs(p[:2]))
        bodies = self.body_points_many(np.array([p[0], p[0] + h[0], p[0]]),
                                       np.array([p[1], p[1], p[1] + h[1]]))
        body = bodies[0]
        c, s = np.cos(p[4]), np.sin(p[4])
        rot = np.array([[c, s], [-s, c]])
        model = body @ rot + p[2:4]
        cols = [(((bodies[1 + i] - body) @ rot)[seen] / h[i]).ravel() for i in (0, 1)]
        n = int(seen.sum())
        tx = np.tile([1.0, 0.0], n)
        ty = np.tile([0.0, 1.0], n)
        drot = np.array([[-s, c], [-c, -s]])
        cols += [tx, ty, (body[seen] @ drot).ravel()]
        return model, np.column_stack(cols)

    def _fit_warm(self, meas: np.ndarray, seen: np.ndarray, p: np.ndarray,
                  max_iter: int = 12) -> FitResult | None:
        """Levenberg-Marquardt from the previous frame's solution; None to fall back to the
        global least_squares (no convergence, or A leaving the feasible region)."""
        n = int(seen.sum())
        lam = 1e-3
        try:
            model, jac = self._jacobian(p, seen)
            r = (model[seen] - meas[seen]).ravel()
            cost = float(r @ r)
            for _ in range(max_iter):
                jtj = jac.T @ jac
                g = jac.T @ r
                step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -g)
                # converged when the next step is negligible (judged before trying it, since
                # at the minimum round-off can make any step look like a loss)
                if np.all(np.abs(step) <= 1e-10 + 1e-8 * np.abs(p)):
                    break
                q = p + step
                q[:2] = np.maximum(q[:2], 0.0)
                m_q, jac_q = self._jacobian(q, seen)
                r_q = (m_q[seen] - meas[seen]).ravel()
                cost_q = float(r_q @ r_q)
                if cost_q <= cost:
                    done = cost - cost_q <= 1e-12 * cost
                    p, model, jac, r, cost = q, m_q, jac_q, r_q, cost_q
                    lam = max(lam / 10, 1e-9)
                    if done:
                        break
                else:
                    lam *= 10
            else:
                return None
        except (InfeasibleActuation, np.linalg.LinAlgError):
            return None
        dof = max(2 * n - 5, 1)
        cov = np.linalg.pinv(jac.T @ jac) * cost / dof
        rms = float(np.sqrt(cost / (2 * n)))
        ok = rms <= self.max_rms_mm
        return FitResult(float(p[0]), float(p[1]), (float(p[2]), float(p[3]), float(p[4])),
                         cov, rms, n, self.model_mm(p) if not np.all(seen) else model, ok,
                         "" if ok else f"residual RMS {rms:.3g} mm above {self.max_rms_mm}")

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
