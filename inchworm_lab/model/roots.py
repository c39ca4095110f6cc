"""A vectorised bracketing root finder shared by the shape and contact computations."""

from __future__ import annotations

import numpy as np


def bracketed_root(fun, lo, hi, f_lo, f_hi, xtol: float, max_iter: int = 200) -> np.ndarray:
    """Vectorised Anderson-Bjorck regula falsi on brackets with f(lo) <= 0 <= f(hi).

    `fun(x, idx)` evaluates the elements `idx` at `x` (same length). Converges superlinearly
    for smooth f and never leaves the bracket; stops per element when the bracket is narrower
    than xtol (or 4 ulps of x) or |f| < xtol / 4. After three steps in a row that fail to
    halve the bracket (a stalled end, or a residual at round-off noise) the next step bisects,
    so the bracket halves at least every four steps and the loop always terminates.
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    f_lo = np.broadcast_to(np.asarray(f_lo, dtype=float), lo.shape).copy()
    f_hi = np.broadcast_to(np.asarray(f_hi, dtype=float), lo.shape).copy()
    x = np.where(f_lo >= 0, lo, hi)
    side = np.zeros(lo.shape, dtype=int)
    slow = np.zeros(lo.shape, dtype=int)  # consecutive steps that did not halve the bracket
    idx = np.flatnonzero((hi - lo > xtol) & (f_lo < 0) & (f_hi > 0))
    for _ in range(max_iter):
        if idx.size == 0:
            return x
        a, b, fa, fb = lo[idx], hi[idx], f_lo[idx], f_hi[idx]
        xn = b - fb * (b - a) / (fb - fa)
        bad = ~((xn > a) & (xn < b)) | (slow[idx] >= 3)  # outside, or stalled: bisect
        xn[bad] = 0.5 * (a + b)[bad]
        fn = np.asarray(fun(xn, idx), dtype=float)
        x[idx] = xn
        pos, neg = fn > 0, fn < 0
        sd = side[idx]
        # Anderson-Bjorck: when the same end is replaced twice, scale the other end's value
        with np.errstate(divide="ignore", invalid="ignore"):
            m = np.where(pos, 1.0 - fn / fb, 1.0 - fn / fa)
        m = np.where((m > 0) & np.isfinite(m), m, 0.5)
        fa = np.where(pos & (sd == 1), fa * m, fa)
        fb = np.where(neg & (sd == -1), fb * m, fb)
        lo[idx] = np.where(neg, xn, a)
        f_lo[idx] = np.where(neg, fn, fa)
        hi[idx] = np.where(pos, xn, b)
        f_hi[idx] = np.where(pos, fn, fb)
        side[idx] = np.where(pos, 1, np.where(neg, -1, sd))
        slow[idx] = np.where((hi[idx] - lo[idx]) > 0.5 * (b - a), slow[idx] + 1, 0)
        width_tol = xtol + 4.0 * np.finfo(float).eps * np.abs(xn)  # never below a few ulps
        keep = (np.abs(fn) > 0.25 * xtol) & (hi[idx] - lo[idx] > width_tol)
        idx = idx[keep]
    raise RuntimeError("root bracketing did not converge; please report this input")
