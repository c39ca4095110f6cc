"""The contact crossings f = f_GND of one shape (contact.py describes the algorithm), tracking the
crossings of a neighbouring shape, and the Anderson-Bjorck bracket steps the root finders share."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .shape import CONSTS, height, height_slope, slope

GRID = 48  # grid cells over [0, S]: the sample spacing where the two bumps overlap
#: most crossings a shape can have: one per neighbouring pair of samples and critical points
MAX_CROSS = 2 * (GRID + 5) + 2
XTOL = 1e-13
#: critical points of f only split [0, S] into monotone pieces and give the highest point:
#: an error dx there changes a height by f'' dx^2 / 2 < 1e-15 cm
CRIT_XTOL = 1e-8
EPS = np.finfo(float).eps


@njit(cache=True, inline="always")
def ab_point(a, b, fa, fb, slow):
    """The next Anderson-Bjorck point on [a, b] (f(a) < 0 < f(b)): regula falsi, or the
    midpoint when that leaves the bracket or after three steps that did not halve it."""
    xn = b - fb * (b - a) / (fb - fa)
    if not (a < xn < b) or slow >= 3:
        xn = 0.5 * (a + b)
    return xn


@njit(cache=True, inline="always")
def ab_update(a, b, fa, fb, side, slow, xn, fn):
    """The bracket after f(xn) = fn: the end of fn's sign moves to xn; when the same end
    moves twice in a row the other end's value is scaled (Anderson-Bjorck)."""
    w = b - a
    if fn > 0:
        m = 1.0 - fn / fb
        if side == 1:
            fa *= m if (m > 0 and math.isfinite(m)) else 0.5
        b, fb, side = xn, fn, 1
    elif fn < 0:
        m = 1.0 - fn / fa
        if side == -1:
            fb *= m if (m > 0 and math.isfinite(m)) else 0.5
        a, fa, side = xn, fn, -1
    slow = slow + 1 if b - a > 0.5 * w else 0
    return a, b, fa, fb, side, slow


@njit(cache=True)
def _critical_point(a, b, fa, fb, al, ar, d, k, flip, xtol):
    """Root of f' (negated when flip) on [a, b] with fa <= 0 <= fb: Anderson-Bjorck regula
    falsi (scalar roots.bracketed_root: bisects after three steps that fail to halve the
    bracket)."""
    x = a if fa >= 0 else b
    if not (b - a > xtol and fa < 0 and fb > 0):
        return x
    side, slow = 0, 0
    for _ in range(200):
        xn = ab_point(a, b, fa, fb, slow)
        fn = slope(xn, al, ar, d, k)
        if flip:
            fn = -fn
        x = xn
        a, b, fa, fb, side, slow = ab_update(a, b, fa, fb, side, slow, xn, fn)
        if abs(fn) <= 0.25 * xtol or b - a <= xtol + 4.0 * EPS * abs(xn):
            return x
    raise RuntimeError("contact root bracketing did not converge")


@njit(cache=True)
def _finite_slope(v):
    if math.isfinite(v):
        return v
    return 1e300 if v > 0 else (-1e300 if v < 0 else v)


@njit(cache=True)
def _newton_cross(a, b, fa, fb, sgn, al, ar, d, k, x_start=math.nan):
    """Root of phi = sgn (f - f_GND) on [a, b] with phi(a) < 0 < phi(b), phi monotone there
    (no critical point inside): Newton from x_start (default: the regula-falsi point),
    bisecting any step that leaves the bracket or fails to halve it; stops at a Newton step
    below XTOL / 10 or a bracket of XTOL (cm)."""
    fg = k[CONSTS.f_gnd]
    x = x_start if a < x_start < b else b - fb * (b - a) / (fb - fa)
    if not (a < x < b):
        x = 0.5 * (a + b)
    slow = 0
    for _ in range(200):
        h, g = height_slope(x, al, ar, d, k)
        f, fp = sgn * (h - fg), sgn * g
        w = b - a
        if f > 0:
            b = x
        elif f < 0:
            a = x
        else:
            return x
        if b - a <= XTOL + 4.0 * EPS * abs(x):
            return x
        slow = slow + 1 if b - a > 0.5 * w else 0
        xn = x - f / fp if (math.isfinite(fp) and fp != 0.0) else 0.5 * (a + b)
        if abs(xn - x) <= 0.1 * XTOL:  # a converged Newton step
            return min(max(xn, a), b)
        if not (a < xn < b) or slow >= 3:
            xn = 0.5 * (a + b)
            slow = 0
        x = xn
    raise RuntimeError("contact root bracketing did not converge")


@njit(cache=True)
def contacts_one(al, ar, d, k, out, info):
    """Crossings of f = f_GND of one shape into `out` (ascending); returns their number.

    f is sampled so that it is monotone between samples (see below) except where f' changes
    sign between two samples of the overlap grid: that critical point is found and becomes a
    sample, so no excursion above or below f_GND between samples is missed (a grazing bump or
    dip is found as long as its crossings are not within one grid cell of a second critical
    point). Each sign change of f - f_GND is refined to 1e-13 cm. info[0] receives
    max(f) - f_GND over the samples and critical points: the body's highest point, which
    passes 0 where the body lifts off the ground. One streaming pass, no allocation.
    """
    fg = k[CONSTS.f_gnd]
    sm = k[CONSTS.sigma_min]
    s_end = sm + d
    # Samples, so that f is monotone between them up to critical points that show as sign
    # changes of f': where one bump alone shapes f (left of Delta-lambda, right of sigma_min,
    # or everywhere when the other amplitude is 0) f is that bump, monotone on either side
    # of its mode x* = (alpha-1)/(alpha+beta-2): the samples are the region's ends and the
    # mode. Where both bumps overlap, [Delta-lambda, sigma_min], a grid of spacing S / GRID.
    e1, e2 = min(d, sm), max(d, sm)
    both = al > 0.0 and ar > 0.0 and d < sm
    mode = (k[CONSTS.alpha] - 1.0) / (k[CONSTS.alpha] + k[CONSTS.beta] - 2.0) * sm
    m_l = mode if (al > 0.0 and (not both or mode < d)) else -1.0
    m_r = s_end - mode if (ar > 0.0 and (not both or s_end - mode > sm)) else -1.0
    h_grid = s_end / GRID
    j_grid = math.ceil(d / h_grid) if both else GRID + 1
    x_prev = 0.0
    h0, g0 = height_slope(0.0, al, ar, d, k)
    h_prev = h0 - fg
    sl_prev = _finite_slope(g0)
    hmax = h_prev
    m = 0
    while x_prev < s_end:
        x = s_end
        for e in (e1, e2):
            if x_prev < e < x:
                x = e
        is_mode = False
        for e in (m_l, m_r):
            if x_prev < e < x:
                x, is_mode = e, True
        while j_grid * h_grid <= x_prev:
            j_grid += 1
        xg = j_grid * h_grid
        if both and d < xg < sm and xg < x:
            x, is_mode = xg, False
        h1, g1 = height_slope(x, al, ar, d, k)
        h1 -= fg
        sl = 0.0 if is_mode else _finite_slope(g1)
        # a critical point between the samples becomes a sample of its own
        n_sub = 1
        xc = 0.0
        hc = 0.0
        if (sl_prev > 0 and sl < 0) or (sl_prev < 0 and sl > 0):
            flip = sl_prev > 0  # the root finder wants f(lo) <= 0 <= f(hi)
            fa, fb = (-sl_prev, -sl) if flip else (sl_prev, sl)
            xc = _critical_point(x_prev, x, fa, fb, al, ar, d, k, flip, CRIT_XTOL)
            hc = height(xc, al, ar, d, k) - fg
            hmax = max(hmax, hc)
            n_sub = 2
        for q in range(n_sub):
            if n_sub == 1:
                xs0, hs0, xs1, hs1 = x_prev, h_prev, x, h1
            elif q == 0:
                xs0, hs0, xs1, hs1 = x_prev, h_prev, xc, hc
            else:
                xs0, hs0, xs1, hs1 = xc, hc, x, h1
            if (hs0 > 0) != (hs1 > 0):
                rising = hs0 <= 0  # from contact (h <= 0) to lifted
                if rising and hs0 == 0.0:  # f = f_GND exactly at a sample: it is the end
                    out[m] = xs0
                elif not rising and hs1 == 0.0:
                    out[m] = xs1
                elif rising:
                    out[m] = _newton_cross(xs0, xs1, hs0, hs1, 1.0, al, ar, d, k)
                else:
                    out[m] = _newton_cross(xs0, xs1, -hs0, -hs1, -1.0, al, ar, d, k)
                m += 1
        hmax = max(hmax, h1)
        x_prev, h_prev, sl_prev = x, h1, sl
    info[0] = hmax
    return m


@njit(cache=True)
def contacts_many(al, ar, d, k):
    """Crossings of N shapes: (N, MAX_CROSS) array and the count per shape."""
    n = al.size
    roots = np.empty((n, MAX_CROSS))
    count = np.empty(n, dtype=np.int64)
    info = np.empty(1)
    for i in range(n):
        count[i] = contacts_one(al[i], ar[i], d[i], k, roots[i], info)
    return roots, count


@njit(cache=True)
def track_crossing(x0, rising, lo_lim, hi_lim, al, ar, d, k):
    """The crossing of f = f_GND near x0 (a crossing of a nearby shape) with f rising (or
    falling) through it, inside [lo_lim, hi_lim]: Newton steps from x0 until they converge or
    bracket the root, then _newton_cross inside the bracket. NaN when that fails (an
    unbounded slope, a step leaving the limits): the caller then does the full search."""
    sgn = 1.0 if rising else -1.0
    fg = k[CONSTS.f_gnd]
    x = min(max(x0, lo_lim), hi_lim)
    a = b = math.nan  # the last points with phi = sgn (f - f_GND) < 0 and > 0
    fa = fb = 0.0
    for _ in range(60):
        h, g = height_slope(x, al, ar, d, k)
        f, fp = sgn * (h - fg), sgn * g
        if f == 0.0:
            return x
        if f < 0.0:
            a, fa = x, f
        else:
            b, fb = x, f
        xn = x - f / fp if (math.isfinite(fp) and fp > 0.0) else math.nan
        if not math.isnan(a) and not math.isnan(b):  # bracketed: go on from the Newton step
            return _newton_cross(a, b, fa, fb, sgn, al, ar, d, k, xn) if a < b else math.nan
        if math.isnan(xn):
            return math.nan
        if abs(xn - x) <= 0.1 * XTOL:  # converged from one side
            return xn
        if not (lo_lim <= xn <= hi_lim):
            return math.nan
        x = xn
    return math.nan
