"""Compiled (numba) per-shape kernels for the model's hot loops.

The contact search and the friction reduction are a few hundred scalar operations per shape
with data-dependent branches (grid scan, critical points, root refinement); in numpy they cost
a few ms of dispatch per call whatever the batch size, which put a quasi-static gait cycle at
50 ms. Here each shape is one compiled loop; the Python modules pack parameters and unpack
results. In order:

* the shape f, f' of one body (as shape.ShapeModel), the contact crossings and the friction
  row of one shape (contact.py describes the algorithm), and tracking the crossings of a
  neighbouring shape;
* the dynamic ODE right-hand side on one smooth piece (locomotion.Locomotion.dynamic);
* one point of a Chebyshev-patch surrogate (surrogate.py) and its feasibility test;
* the friction-switch search along gait legs and the shape-space fields at quadrature nodes
  (locomotion.py);
* the warm Levenberg-Marquardt A(t) fit on the marker surrogate (shape_fit.py).

`consts` (float64 array, see `contact.kernel_consts`):
    0 sigma_min, 1 alpha, 2 beta, 3 1/B(alpha, beta), 4 f_GND, 5 mu_high, 6 mu_low, 7 c_min,
    8 rule (0 contact-length, 1 tangent-angle), 9 critical tangent angle (rad)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

GRID = 48  # grid cells over [0, S]: the sample spacing where the two bumps overlap
#: most crossings a shape can have: one per neighbouring pair of samples and critical points
MAX_CROSS = 2 * (GRID + 5) + 2
XTOL = 1e-13
#: critical points of f only split [0, S] into monotone pieces and give the highest point:
#: an error dx there changes a height by f'' dx^2 / 2 < 1e-15 cm
CRIT_XTOL = 1e-8
EPS = np.finfo(float).eps

SM, ALPHA, BETA, NORM, FGND, MU_HI, MU_LO, CMIN, RULE, PSI = range(10)


class ChartData(NamedTuple):
    """A tensor-Chebyshev chart as the kernels read it (surrogate.Chart.kernel_data)."""

    xs: np.ndarray      # cell edges along x
    ys: np.ndarray      # cell edges along y
    cell: np.ndarray    # (nx, ny) patch index of each cell
    box: np.ndarray     # (P, 4) patch bounds x0, x1, y0, y1
    coef: np.ndarray    # (P, n_out, n+1, n+1) Chebyshev coefficients


class SurrogateData(NamedTuple):
    """A two-chart surrogate as the kernels read it (surrogate.ShapeSurrogate.kernel_data)."""

    c_square: float     # the Cartesian square [0, c]^2 around A = 0
    square: ChartData
    band: ChartData     # the polar band (u, theta)
    r_edges: np.ndarray  # the boundary radius R(theta): piece edges
    r_coef: np.ndarray   # and Chebyshev coefficients per piece


@njit(cache=True, inline="always")
def _bump_hg(x, xc, k):
    """b(x) and db/dx with xc = 1 - x exact, from one exp of the shared power
    x**(alpha-2) xc**(beta-2) (an exponent of exactly 0 skips its log)."""
    ea, eb = k[ALPHA] - 2.0, k[BETA] - 2.0
    e = 0.0
    if ea != 0.0:
        e += ea * (math.log(x) if x > 0.0 else -math.inf)
    if eb != 0.0:
        e += eb * (math.log(xc) if xc > 0.0 else -math.inf)
    w = k[NORM] * math.exp(e)  # inf at an end whose exponent is negative
    g = w * ((k[ALPHA] - 1.0) * xc - (k[BETA] - 1.0) * x)
    h = 0.0 if (x == 0.0 or xc == 0.0) else w * x * xc  # alpha, beta > 1: b = 0 at its ends
    return h, g


@njit(cache=True, inline="always")
def _clip01(v):
    return min(max(v, 0.0), 1.0)


@njit(cache=True)
def height_slope(s, al, ar, d, k):
    """f(s) and f'(s) of one shape (as ShapeModel.height and .slope; the slope is +-inf
    where it is unbounded)."""
    sm = k[SM]
    s_end = sm + d
    h = 0.0
    g = 0.0
    if 0.0 <= s <= sm and al > 0.0:
        hb, gb = _bump_hg(_clip01(s / sm), _clip01((sm - s) / sm), k)
        h += al * hb
        g += al * gb
    if d <= s <= s_end and ar > 0.0:
        hb, gb = _bump_hg(_clip01((s_end - s) / sm), _clip01((s - d) / sm), k)
        h += ar * hb
        g -= ar * gb
    return h, g / sm


@njit(cache=True)
def height(s, al, ar, d, k):
    return height_slope(s, al, ar, d, k)[0]


@njit(cache=True)
def slope(s, al, ar, d, k):
    return height_slope(s, al, ar, d, k)[1]


@njit(cache=True, inline="always")
def _ab_point(a, b, fa, fb, slow):
    """The next Anderson-Bjorck point on [a, b] (f(a) < 0 < f(b)): regula falsi, or the
    midpoint when that leaves the bracket or after three steps that did not halve it."""
    xn = b - fb * (b - a) / (fb - fa)
    if not (a < xn < b) or slow >= 3:
        xn = 0.5 * (a + b)
    return xn


@njit(cache=True, inline="always")
def _ab_update(a, b, fa, fb, side, slow, xn, fn):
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
        xn = _ab_point(a, b, fa, fb, slow)
        fn = slope(xn, al, ar, d, k)
        if flip:
            fn = -fn
        x = xn
        a, b, fa, fb, side, slow = _ab_update(a, b, fa, fb, side, slow, xn, fn)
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
    fg = k[FGND]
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
    fg = k[FGND]
    sm = k[SM]
    s_end = sm + d
    # Samples, so that f is monotone between them up to critical points that show as sign
    # changes of f': where one bump alone shapes f (left of Delta-lambda, right of sigma_min,
    # or everywhere when the other amplitude is 0) f is that bump, monotone on either side
    # of its mode x* = (alpha-1)/(alpha+beta-2): the samples are the region's ends and the
    # mode. Where both bumps overlap, [Delta-lambda, sigma_min], a grid of spacing S / GRID.
    e1, e2 = min(d, sm), max(d, sm)
    both = al > 0.0 and ar > 0.0 and d < sm
    mode = (k[ALPHA] - 1.0) / (k[ALPHA] + k[BETA] - 2.0) * sm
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


#: columns of a friction row (friction_one)
(FR_DAMP, FR_COUP, FR_LEN_L, FR_LEN_R, FR_LOW_L, FR_LOW_R, FR_NCROSS, FR_CLAMP_L, FR_CLAMP_R,
 FR_BELOW, FR_RAW_L, FR_RAW_R, FR_PSI_L, FR_PSI_R, FR_HMAX, FR_SIG) = range(16)
N_ROW = 16


@njit(cache=True)
def friction_one(al, ar, d, k, buf, out):
    """Friction of one shape into out[0:N_ROW] (see the FR_ columns): damping c, coupling k,
    left and right contact lengths, left_low, right_low, crossings, left clamped, right clamped,
    crossings below the bump ends (see contact.Friction), then the continuous quantities whose
    sign changes flip those flags: the raw foot contact lengths, the foot tangent angles (rad;
    tangent-angle rule only), the body's highest point above f_GND, and the signature. The
    crossings are left in buf."""
    m = contacts_one(al, ar, d, k, buf, out[FR_HMAX:])
    _friction_of_crossings(al, ar, d, k, buf, m, out)


@njit(cache=True)
def _track_root(x0, rising, lo_lim, hi_lim, al, ar, d, k):
    """The crossing of f = f_GND near x0 (a crossing of a nearby shape) with f rising (or
    falling) through it, inside [lo_lim, hi_lim]: Newton steps from x0 until they converge or
    bracket the root, then _newton_cross inside the bracket. NaN when that fails (an
    unbounded slope, a step leaving the limits): the caller then does the full search."""
    sgn = 1.0 if rising else -1.0
    fg = k[FGND]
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


@njit(cache=True)
def friction_tracked(al, ar, d, k, prev, m, buf, out):
    """friction_one for a shape whose m crossings lie near prev[:m] (a neighbouring shape of
    the same contact topology): each crossing is tracked by Newton instead of searched for.
    Falls back to the full search when tracking fails or the crossings come out of order.
    out[FR_HMAX] is not computed (NaN)."""
    s_end = k[SM] + d
    lo = 0.0
    for r in range(m):
        x = _track_root(prev[r], r % 2 == 0, lo, s_end, al, ar, d, k)
        if math.isnan(x) or x < lo:
            friction_one(al, ar, d, k, buf, out)
            return
        buf[r] = x
        lo = x
    out[FR_HMAX] = math.nan
    _friction_of_crossings(al, ar, d, k, buf, m, out)


@njit(cache=True)
def _friction_of_crossings(al, ar, d, k, buf, m, out):
    sm = k[SM]
    s_end = sm + d
    mu_hi, mu_lo, cmin = k[MU_HI], k[MU_LO], k[CMIN]
    spanning = m == 0
    int_len = 0.0
    int_mom = 0.0
    below = 0
    for r in range(m):
        x = buf[r]
        if r % 2 == 1 and r <= m - 3:  # opens an interior segment
            int_len -= x
            int_mom -= x * x
        elif r % 2 == 0 and 2 <= r <= m - 2:  # closes one
            int_len += x
            int_mom += x * x
        below += (x < d) + 64 * (x < sm)
    int_mom /= 2.0 * s_end
    raw_l = s_end if spanning else buf[0]
    raw_r = 0.0 if spanning else s_end - buf[m - 1]
    psi_l = psi_r = 0.0
    if k[RULE] == 0.0:
        low_l = raw_l < cmin and not spanning
        low_r = raw_r < cmin and not spanning
    else:  # tangent-angle: the foot's tangent angle against the DFM's critical angle
        psi_l = math.atan(abs(slope(0.0, al, ar, d, k)))
        psi_r = math.atan(abs(slope(s_end, al, ar, d, k)))
        low_l = psi_l > k[PSI] and not spanning
        low_r = psi_r > k[PSI] and not spanning
    len_l = s_end if spanning else max(raw_l, cmin)
    len_r = 0.0 if spanning else max(raw_r, cmin)
    mu_l = mu_lo if low_l else mu_hi
    mu_r = mu_lo if low_r else mu_hi
    out[FR_DAMP] = mu_l * len_l + mu_r * len_r + mu_hi * int_len
    out[FR_COUP] = mu_r * len_r + mu_hi * int_mom + (mu_hi * 0.5 * s_end if spanning else 0.0)
    out[FR_LEN_L] = len_l
    out[FR_LEN_R] = len_r
    out[FR_LOW_L] = low_l
    out[FR_LOW_R] = low_r
    out[FR_NCROSS] = m
    out[FR_CLAMP_L] = raw_l < cmin and not spanning
    out[FR_CLAMP_R] = raw_r < cmin and not spanning
    out[FR_BELOW] = below
    out[FR_RAW_L] = raw_l
    out[FR_RAW_R] = raw_r
    out[FR_PSI_L] = psi_l
    out[FR_PSI_R] = psi_r
    # an integer that changes exactly where c(A), k(A) stop being smooth: a foot's friction
    # branch, its c_min clamp, the number of crossings, or a crossing passing a bump end
    out[FR_SIG] = (m * 16 + 8 * low_l + 4 * low_r + 2 * out[FR_CLAMP_L] + out[FR_CLAMP_R]
                  + 256 * below)


@njit(cache=True)
def friction_many(al, ar, d, k):
    n = al.size
    out = np.empty((n, N_ROW))
    buf = np.empty(MAX_CROSS)
    for i in range(n):
        friction_one(al[i], ar[i], d[i], k, buf, out[i])
    return out


# -- Coulomb-type friction -----------------------------------------------------------------------
#: columns of coulomb_many: capacities (mu_c times the share of the weight) of the left foot,
#: the right foot and the interior contact, the total contact length (cm), the quasi-static
#: ratio K_C (the capacity-weighted median of the contact's velocity fractions), its class
#: (0: the left foot holds, 2: the right foot holds, 1: a point inside the body holds, or a
#: tie) and the number of segments
CO_WL, CO_WR, CO_WI, CO_LEN, CO_K, CO_CLASS, CO_NSEG = range(7)
N_CO = 7


@njit(cache=True)
def coulomb_loads(d, com, k, buf, fr, lo, hi, load):
    """The contact segments of a shape whose crossings are in buf and friction row in fr
    (the feet at their c_min-corrected lengths) into lo, hi, and each one's share of the
    weight into load: the rigid-body (linear) pressure profile over the contact whose
    resultant passes through the centre of mass `com`; a negative share (the CoM beyond
    the contact's kern) is cut to 0 and the rest renormalised. Returns the number of
    segments; the feet are the first (left) and the last (right) unless the body lies flat
    (one segment)."""
    m = int(fr[FR_NCROSS])
    s_end = k[SM] + d
    n = 0
    if m == 0:
        lo[0], hi[0] = 0.0, s_end
        load[0] = 1.0
        return 1
    lo[0], hi[0] = 0.0, fr[FR_LEN_L]
    n = 1
    for r in range(1, m - 2, 2):
        lo[n], hi[n] = buf[r], buf[r + 1]
        n += 1
    lo[n], hi[n] = s_end - fr[FR_LEN_R], s_end
    n += 1
    tot = 0.0
    mom = 0.0
    for j in range(n):
        tot += hi[j] - lo[j]
        mom += (hi[j] - lo[j]) * 0.5 * (hi[j] + lo[j])
    bar = mom / tot
    inertia = 0.0
    for j in range(n):
        w = hi[j] - lo[j]
        c = 0.5 * (hi[j] + lo[j]) - bar
        inertia += w * c * c + w * w * w / 12.0
    b = (com - bar) / inertia
    total = 0.0
    for j in range(n):
        w = hi[j] - lo[j]
        load[j] = max(w * (1.0 / tot + b * (0.5 * (hi[j] + lo[j]) - bar)), 0.0)
        total += load[j]
    for j in range(n):
        load[j] /= total
    return n


@njit(cache=True)
def coulomb_one(al, ar, d, com, k, buf, fr, seg, out):
    """Coulomb-type friction of one shape (k holds the Coulomb coefficients at MU_HI, MU_LO;
    seg: (3, MAX_CROSS) work for coulomb_loads).

    Each contact point resists sliding with mu_c times the normal load on it; a point at
    arclength fraction s moves at xi + s dDelta-lambda/dt (the left foot s = 0, the right
    foot s = 1, other segments the linear stretch profile, as the viscous law). With inertia
    neglected the forces balance when -xi / (dDelta-lambda/dt) is a median of s weighted by
    capacity: K_C. (The viscous law's K = k / c is the weighted *mean*.) Inside an interior
    segment the capacity is taken as uniform. Crossings are left in buf, friction_one's row
    in fr, the segments and loads in seg."""
    friction_one(al, ar, d, k, buf, fr)
    n = coulomb_loads(d, com, k, buf, fr, seg[0], seg[1], seg[2])
    s_end = k[SM] + d
    mu_hi = k[MU_HI]
    out[CO_LEN] = 0.0
    for j in range(n):
        out[CO_LEN] += seg[1, j] - seg[0, j]
    out[CO_NSEG] = n
    if n == 1:  # the body lies flat: uniform over s in [0, 1]
        out[CO_WL] = out[CO_WR] = 0.0
        out[CO_WI] = mu_hi
        out[CO_K] = 0.5
        out[CO_CLASS] = 1.0
        return
    w_l = (k[MU_LO] if fr[FR_LOW_L] != 0.0 else mu_hi) * seg[2, 0]
    w_r = (k[MU_LO] if fr[FR_LOW_R] != 0.0 else mu_hi) * seg[2, n - 1]
    w_i = 0.0
    for j in range(1, n - 1):
        w_i += mu_hi * seg[2, j]
    total = w_l + w_r + w_i
    half = 0.5 * total
    out[CO_WL] = w_l
    out[CO_WR] = w_r
    out[CO_WI] = w_i
    if w_i == 0.0 and abs(w_l - w_r) <= 1e-12 * total:
        # a tie (a symmetric shape): every xi in [-q, 0] balances; take the symmetric one
        out[CO_K] = 0.5
        out[CO_CLASS] = 1.0
        return
    if w_l >= half:
        out[CO_K] = 0.0
        out[CO_CLASS] = 0.0
        return
    cum = w_l
    for j in range(1, n - 1):
        w = mu_hi * seg[2, j]
        if cum + w >= half:
            frac = (half - cum) / w
            out[CO_K] = (seg[0, j] + frac * (seg[1, j] - seg[0, j])) / s_end
            out[CO_CLASS] = 1.0
            return
        cum += w
    out[CO_K] = 1.0
    out[CO_CLASS] = 2.0


@njit(cache=True)
def coulomb_many(al, ar, d, com, k):
    n = al.size
    out = np.empty((n, N_CO))
    buf = np.empty(MAX_CROSS)
    fr = np.empty(N_ROW)
    seg = np.empty((3, MAX_CROSS))
    for i in range(n):
        coulomb_one(al[i], ar[i], d[i], com[i], k, buf, fr, seg, out[i])
    return out


@njit(cache=True)
def _logcosh(x):
    ax = abs(x)
    return ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0)


@njit(cache=True)
def coulomb_force(al, ar, d, com, k, xi, q, eps, weight, buf, fr, seg, co):
    """The regularised Coulomb force (dyn) on a body of weight `weight` (dyn) whose left foot
    moves at xi and right foot at xi + q (cm/s): sign(v) smoothed to tanh(v / eps), the
    interior segments (uniform capacity, linear velocity) integrated in closed form. Also
    its derivative in xi."""
    coulomb_one(al, ar, d, com, k, buf, fr, seg, co)
    s_end = k[SM] + d
    n = int(co[CO_NSEG])
    f = co[CO_WL] * math.tanh(xi / eps) + co[CO_WR] * math.tanh((xi + q) / eps)
    df = (co[CO_WL] * (1.0 - math.tanh(xi / eps) ** 2)
          + co[CO_WR] * (1.0 - math.tanh((xi + q) / eps) ** 2)) / eps
    first, last = (0, 1) if n == 1 else (1, n - 1)
    for j in range(first, last):
        w = k[MU_HI] * seg[2, j]
        va, vb = xi + seg[0, j] * q / s_end, xi + seg[1, j] * q / s_end
        if abs(vb - va) > 1e-6 * eps:
            f += w * eps * (_logcosh(vb / eps) - _logcosh(va / eps)) / (vb - va)
            df += w * (math.tanh(vb / eps) - math.tanh(va / eps)) / (vb - va)
        else:
            th = math.tanh(0.5 * (va + vb) / eps)
            f += w * th
            df += w * (1.0 - th * th) / eps
    return -weight * f, -weight * df


# -- dynamic right-hand side ------------------------------------------------------------------
@njit(cache=True)
def _smoothstep_inverse(u):
    """tau in [0, 1] with tau^2 (3 - 2 tau) = u (the middle root of the cubic)."""
    return 0.5 - math.sin(math.asin(1.0 - 2.0 * u) / 3.0)


@njit(cache=True)
def _piece_coeffs(t, t0, dur, coef):
    """c, q, g at time t from their Chebyshev coefficients in tau, t = t0 + dur smoothstep(tau)
    (coef: (n, 3)), by Clenshaw's recurrence."""
    u = min(max((t - t0) / dur, 0.0), 1.0)
    z = 2.0 * _smoothstep_inverse(u) - 1.0
    z2 = 2.0 * z
    out = np.empty(3)
    n = coef.shape[0]
    for j in range(3):
        b1 = 0.0
        b2 = 0.0
        for i in range(n - 1, 0, -1):
            b1, b2 = z2 * b1 - b2 + coef[i, j], b1
        out[j] = z * b1 - b2 + coef[0, j]
    return out


@njit(cache=True)
def piece_rhs(y, t, t0, dur, coef, m):
    """(X_com, Omega)' = (Omega, (-c (Omega - g) - q) / m) on one smooth piece."""
    c, q, g = _piece_coeffs(t, t0, dur, coef)
    out = np.empty(2)
    out[0] = y[1]
    out[1] = (-c * (y[1] - g) - q) / m
    return out


@njit(cache=True)
def piece_jac(y, t, t0, dur, coef, m):
    c = _piece_coeffs(t, t0, dur, coef)[0]
    out = np.zeros((2, 2))
    out[0, 1] = 1.0
    out[1, 1] = -c / m
    return out


# -- Chebyshev surrogate (surrogate.py) -------------------------------------------------------
# Array views (w[0], out[2:4]) cost a reference count each in compiled code; the
# surrogate kernels below index the work and output arrays directly instead.
@njit(cache=True, inline="always")
def _cheb(t, n, w, rt, rd):
    """T_0..T_n at t into w[rt] and their derivatives T_j' = j U_{j-1} into w[rd]."""
    w[rt, 0] = 1.0
    w[rd, 0] = 0.0
    if n >= 1:
        w[rt, 1] = t
        w[rd, 1] = 1.0
    u_prev, u_cur = 1.0, 2.0 * t  # U_0, U_1
    for j in range(2, n + 1):
        w[rt, j] = 2.0 * t * w[rt, j - 1] - w[rt, j - 2]
        w[rd, j] = j * u_cur
        u_prev, u_cur = u_cur, 2.0 * t * u_cur - u_prev


@njit(cache=True, inline="always")
def _cell(edges, v):
    i = np.searchsorted(edges, v, side="right") - 1
    return min(max(i, 0), edges.size - 2)


#: work rows of chart_point
TX, DTX, TY, DTY, ACC, DACC = range(6)


@njit(cache=True)
def chart_point(xs, ys, cell, box, coef, x, y, deriv, n_out, out, w):
    """A tensor-Chebyshev chart (surrogate.Chart.kernel_data; coef (P, m, n+1, n+1)) at
    (x, y): values into out[0:m] and with `deriv` d/dx into out[m:2m] and d/dy into
    out[2m:3m], for the first n_out outputs; w is a work array (6, >= degree + 1)."""
    p = cell[_cell(xs, x), _cell(ys, y)]
    x0, x1, y0, y1 = box[p, 0], box[p, 1], box[p, 2], box[p, 3]
    hx, hy = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    n = coef.shape[2] - 1
    m = coef.shape[1]
    _cheb((x - 0.5 * (x0 + x1)) / hx, n, w, TX, DTX)
    _cheb((y - 0.5 * (y0 + y1)) / hy, n, w, TY, DTY)
    for o in range(n_out):
        # contract x first into n + 1 independent accumulators (no serial add chain)
        for j in range(n + 1):
            w[ACC, j] = 0.0
            w[DACC, j] = 0.0
        for i in range(n + 1):
            ti = w[TX, i]
            for j in range(n + 1):
                w[ACC, j] += ti * coef[p, o, i, j]
        v = 0.0
        for j in range(n + 1):
            v += w[ACC, j] * w[TY, j]
        out[o] = v
        if not deriv:
            continue
        for i in range(n + 1):
            ti = w[DTX, i]
            for j in range(n + 1):
                w[DACC, j] += ti * coef[p, o, i, j]
        vx = 0.0
        vy = 0.0
        for j in range(n + 1):
            vx += w[DACC, j] * w[TY, j]
            vy += w[ACC, j] * w[DTY, j]
        out[m + o] = vx / hx
        out[2 * m + o] = vy / hy


@njit(cache=True)
def radius_point(edges, rcoef, th, w):
    """R(theta) and R'(theta) of the piecewise-Chebyshev boundary radius (w: work rows 0, 1)."""
    i = _cell(edges, th)
    a, b = edges[i], edges[i + 1]
    n = rcoef.shape[1] - 1
    _cheb(2.0 * (th - a) / (b - a) - 1.0, n, w, 0, 1)
    r = 0.0
    dr = 0.0
    for j in range(n + 1):
        r += rcoef[i, j] * w[0, j]
        dr += rcoef[i, j] * w[1, j]
    return r, dr * 2.0 / (b - a)


@njit(cache=True, inline="always")
def surrogate_point(S, al, ar, deriv, n_out, out, w):
    """A surrogate (surrogate.ShapeSurrogate.kernel_data) at (A_L, A_R): its m outputs into
    out[0:m], with `deriv` their d/dA_L into out[m:2m] and d/dA_R into out[2m:3m], for the first
    n_out outputs (for the shape surrogate m = 2: Delta-lambda, CoM_x; n_out = 1 is
    Delta-lambda only); w: a work array of shape (6, n) with n > both the charts' and the
    radius's degree (`surrogate_work`)."""
    if al <= S.c_square and ar <= S.c_square:
        sq = S.square
        chart_point(sq.xs, sq.ys, sq.cell, sq.box, sq.coef, al, ar, deriv, n_out, out, w)
        return
    th = math.atan2(ar, al)
    r, rp = radius_point(S.r_edges, S.r_coef, th, w)
    u = min(math.hypot(al, ar) / r, 1.0)
    # d/du into out[m:2m] and d/dth into out[2m:3m], then the chain rule through
    # A = u R(th) (cos th, sin th)
    bd = S.band
    chart_point(bd.xs, bd.ys, bd.cell, bd.box, bd.coef, u, th, deriv, n_out, out, w)
    if not deriv:
        return
    c, s = math.cos(th), math.sin(th)
    j11, j12 = r * c, u * (rp * c - r * s)
    j21, j22 = r * s, u * (rp * s + r * c)
    det = j11 * j22 - j12 * j21
    m = bd.coef.shape[1]
    for o in range(n_out):  # grad_A = J^-T grad_(u, th)
        du, dth = out[m + o], out[2 * m + o]
        out[m + o] = (j22 * du - j21 * dth) / det
        out[2 * m + o] = (-j12 * du + j11 * dth) / det


@njit(cache=True)
def surrogate_work(S):
    return np.empty((6, max(S.square.coef.shape[2], S.band.coef.shape[2],
                           S.r_coef.shape[1])))


@njit(cache=True)
def surrogate_many(S, al, ar, deriv):
    out = np.empty((al.size, 6))
    w = surrogate_work(S)
    for k in range(al.size):
        surrogate_point(S, al[k], ar[k], deriv, 2, out[k], w)
    return out


@njit(cache=True)
def surrogate_batch(S, al, ar, deriv, m):
    """A few points of a surrogate with m outputs: (first infeasible index or -1, values
    (N, 3m): values, d/dA_L, d/dA_R). For small batches, where the vectorised evaluation's
    grouping by patch costs more than the arithmetic."""
    out = np.empty((al.size, 3 * m))
    w = surrogate_work(S)
    for k in range(al.size):
        if not surrogate_feasible(S, al[k], ar[k]):
            return k, out
        surrogate_point(S, al[k], ar[k], deriv, m, out[k], w)
    return -1, out


# -- shape-space fields along gait legs (locomotion.py) --------------------------------------
@njit(cache=True, inline="always")
def _shape_at(S, k, a0l, a0r, dal, dar, s, deriv, n_out, sur, w, buf, row, track_m):
    """Surrogate (its first n_out outputs, with `deriv` their gradients, into sur) and
    friction row (into row) at fraction s of the leg a0 + s da. With track_m >= 0, buf holds
    the track_m crossings of a neighbouring shape of the same contact topology, which are
    tracked (friction_tracked) instead of searched for."""
    al = max(a0l + s * dal, 0.0)
    ar = max(a0r + s * dar, 0.0)
    surrogate_point(S, al, ar, deriv, n_out, sur, w)
    if track_m >= 0:
        friction_tracked(al, ar, sur[0], k, buf, track_m, buf, row)
    else:
        friction_one(al, ar, sur[0], k, buf, row)


#: events whose sign change along a leg flips a signature bit, with the rows they come from
N_EVENTS = 9


@njit(cache=True)
def _events(row, d, k, ev):
    """Continuous functions along a leg whose zeros are the friction switches: 0, 1 the raw
    foot contact lengths against c_min; 2, 3 the foot tangent angles against the critical
    angle; 4 the body's highest point (lift-off: the crossings go from none to some); 5-8 the
    first and last crossings against the bump ends. 0-3 and 5-8 are continuous while the
    number of crossings is fixed; 4 is continuous everywhere (the maximum over all critical
    points and ends)."""
    ev[0] = row[FR_RAW_L] - k[CMIN]
    ev[1] = row[FR_RAW_R] - k[CMIN]
    ev[2] = row[FR_PSI_L] - k[PSI]
    ev[3] = row[FR_PSI_R] - k[PSI]
    ev[4] = row[FR_HMAX]
    sm = k[SM]
    s_end = sm + d
    first = s_end - row[FR_RAW_R] if row[FR_NCROSS] == 0 else row[FR_RAW_L]
    last = s_end - row[FR_RAW_R]
    ev[5] = first - d
    ev[6] = last - sm
    ev[7] = first - sm
    ev[8] = last - d


@njit(cache=True)
def _pick_event(ev_lo, ev_hi, m_lo, m_hi, rule):
    """The one event that changes sign over a bracket and is continuous on it, or -1."""
    pick = -1
    for e in range(N_EVENTS):
        if (ev_lo[e] > 0) == (ev_hi[e] > 0):
            continue
        if e == 4:
            ok = (m_lo == 0) != (m_hi == 0)
        elif (e == 2 or e == 3) and rule == 0.0:
            ok = False
        else:
            ok = m_lo == m_hi and m_lo > 0
        if ok:
            if pick >= 0:
                return -1  # two events: bisect until they separate
            pick = e
    return pick


@njit(cache=True)
def switch_points(S, k, a0, a1, n_scan, tol):
    """Leg fractions in (0, 1) where the friction law changes branch (the signature of
    friction_one changes), for each leg a0[i] -> a1[i]; returns (L, max) and counts.

    The leg is scanned at n_scan points; every bracket whose end signatures differ is
    narrowed to width `tol`: by Anderson-Bjorck on the one continuous event that changes sign
    over it (_events), checked at the root +- tol/2, or else by bisection, which keeps both
    halves when both still differ, so close or repeated switches are all found. Two switches
    closer than 1/(n_scan - 1) of a leg with equal signatures on both outer sides can hide
    each other: that is the stated resolution of the scan.
    """
    n_legs = a0.shape[0]
    max_sw = 64
    out = np.empty((n_legs, max_sw))
    count = np.zeros(n_legs, dtype=np.int64)
    w = surrogate_work(S)
    sur = np.empty(6)
    buf = np.empty(MAX_CROSS)
    row = np.empty(N_ROW)
    max_stack = 256
    st_s = np.empty((max_stack, 2))
    st_sig = np.empty((max_stack, 2), dtype=np.int64)
    st_m = np.empty((max_stack, 2), dtype=np.int64)
    st_ev = np.empty((max_stack, 2, N_EVENTS))
    st_ab = np.zeros(max_stack, dtype=np.bool_)  # came from a root-finding split
    scan_sig = np.empty(n_scan, dtype=np.int64)
    scan_m = np.empty(n_scan, dtype=np.int64)
    scan_ev = np.empty((n_scan, N_EVENTS))
    ev = np.empty(N_EVENTS)
    ev_a = np.empty(N_EVENTS)
    ev_b = np.empty(N_EVENTS)
    pts_s = np.empty(4)
    pts_sig = np.empty(4, dtype=np.int64)
    pts_m = np.empty(4, dtype=np.int64)
    pts_ev = np.empty((4, N_EVENTS))
    for li in range(n_legs):
        a0l, a0r = a0[li, 0], a0[li, 1]
        dal, dar = a1[li, 0] - a0l, a1[li, 1] - a0r
        if dal == 0.0 and dar == 0.0:
            continue
        for j in range(n_scan):
            _shape_at(S, k, a0l, a0r, dal, dar, j / (n_scan - 1), False, 1, sur, w, buf, row,
                      -1)
            scan_sig[j] = int(row[FR_SIG])
            scan_m[j] = int(row[FR_NCROSS])
            _events(row, sur[0], k, scan_ev[j])
        top = 0
        for j in range(n_scan - 1, 0, -1):  # pushed in reverse: popped in order
            if scan_sig[j - 1] != scan_sig[j]:
                st_s[top, 0], st_s[top, 1] = (j - 1) / (n_scan - 1), j / (n_scan - 1)
                st_sig[top, 0], st_sig[top, 1] = scan_sig[j - 1], scan_sig[j]
                st_m[top, 0], st_m[top, 1] = scan_m[j - 1], scan_m[j]
                st_ev[top, 0] = scan_ev[j - 1]
                st_ev[top, 1] = scan_ev[j]
                st_ab[top] = False
                top += 1
        while top > 0:
            top -= 1
            lo, hi = st_s[top, 0], st_s[top, 1]
            sig_lo, sig_hi = st_sig[top, 0], st_sig[top, 1]
            m_lo, m_hi = st_m[top, 0], st_m[top, 1]
            ev_a[:] = st_ev[top, 0]
            ev_b[:] = st_ev[top, 1]
            if hi - lo <= tol:
                if count[li] < max_sw:
                    out[li, count[li]] = 0.5 * (lo + hi)
                    count[li] += 1
                continue
            # root finding once per bracket; what it leaves unresolved is bisected
            e = -1 if st_ab[top] else _pick_event(ev_a, ev_b, m_lo, m_hi, k[RULE])
            probes = 1
            p0 = 0.5 * (lo + hi)
            if e >= 0:
                # Anderson-Bjorck on event e, oriented increasing; stop at a step < tol / 4
                sgn = 1.0 if ev_b[e] > 0 else -1.0
                a, b = lo, hi
                fa, fb = sgn * ev_a[e], sgn * ev_b[e]
                side, slow = 0, 0
                x = p0
                ok = True
                tracked = False  # buf holds the crossings of the last probe, of m_lo of them
                for _ in range(100):
                    xn = _ab_point(a, b, fa, fb, slow)
                    # with the last probe's topology, track its crossings
                    _shape_at(S, k, a0l, a0r, dal, dar, xn, False, 1, sur, w, buf, row,
                              m_lo if tracked else -1)
                    tracked = e != 4 and int(row[FR_NCROSS]) == m_lo
                    if e != 4 and int(row[FR_NCROSS]) != m_lo:
                        ok = False  # the event is not continuous here: bisect at xn
                        x = xn
                        break
                    _events(row, sur[0], k, ev)
                    fn = sgn * ev[e]
                    step = abs(xn - x)
                    x = xn
                    if fn == 0.0:
                        break
                    a, b, fa, fb, side, slow = _ab_update(a, b, fa, fb, side, slow, xn, fn)
                    if b - a <= tol or step < 0.25 * tol:
                        break
                if ok:
                    # the switch is near x: check both sides, keep what differs
                    probes = 2
                    p0 = max(lo, x - 0.4 * tol)
                    p1 = min(hi, x + 0.4 * tol)
                else:
                    p0 = x
            # split [lo, hi] at the probes; push the sub-brackets whose ends still differ
            pts_s[0], pts_sig[0], pts_m[0] = lo, sig_lo, m_lo
            pts_ev[0] = ev_a
            for q in range(probes):
                sq = p0 if q == 0 else p1
                _shape_at(S, k, a0l, a0r, dal, dar, sq, False, 1, sur, w, buf, row, -1)
                pts_s[q + 1], pts_sig[q + 1] = sq, int(row[FR_SIG])
                pts_m[q + 1] = int(row[FR_NCROSS])
                _events(row, sur[0], k, pts_ev[q + 1])
            last = probes + 1
            pts_s[last], pts_sig[last], pts_m[last] = hi, sig_hi, m_hi
            pts_ev[last] = ev_b
            for q in range(last - 1, -1, -1):  # pushed in reverse: popped left to right
                if pts_sig[q] != pts_sig[q + 1] and pts_s[q + 1] > pts_s[q]:
                    if top >= max_stack:
                        raise RuntimeError("switch search: too many friction switches")
                    st_s[top, 0], st_s[top, 1] = pts_s[q], pts_s[q + 1]
                    st_sig[top, 0], st_sig[top, 1] = pts_sig[q], pts_sig[q + 1]
                    st_m[top, 0], st_m[top, 1] = pts_m[q], pts_m[q + 1]
                    st_ev[top, 0] = pts_ev[q]
                    st_ev[top, 1] = pts_ev[q + 1]
                    st_ab[top] = e >= 0 and probes == 2
                    top += 1
    return out, count


#: columns of leg_fields
LEG_GRAD_DL, LEG_GRAD_COM, LEG_DAMPING, LEG_COUPLING, LEG_DELTA_LAMBDA, LEG_COM = range(6)


@njit(cache=True)
def leg_fields(S, k, a0, da, owner, s, piece, with_com):
    """At fraction s[i] of leg owner[i] (a0 + s da): (N, 6) rows of grad Delta-lambda . da,
    grad CoM_x . da, damping c, coupling k, Delta-lambda and CoM_x (the CoM columns NaN
    unless with_com). Consecutive points of the same `piece` (a stretch of leg without
    friction switches, points in order along it) track the contact crossings of the previous
    point instead of searching for them afresh."""
    n = s.size
    out = np.empty((n, 6))
    w = surrogate_work(S)
    sur = np.empty(6)
    buf = np.empty(MAX_CROSS)
    row = np.empty(N_ROW)
    n_out = 2 if with_com else 1
    sur[:] = math.nan
    m = 0
    for i in range(n):
        o = owner[i]
        dal, dar = da[o, 0], da[o, 1]
        same_piece = i > 0 and piece[i] == piece[i - 1]
        _shape_at(S, k, a0[o, 0], a0[o, 1], dal, dar, s[i], True, n_out, sur, w, buf, row,
                  m if same_piece else -1)
        m = int(row[FR_NCROSS])
        out[i, LEG_GRAD_DL] = sur[2] * dal + sur[4] * dar
        out[i, LEG_GRAD_COM] = sur[3] * dal + sur[5] * dar
        out[i, LEG_DAMPING] = row[FR_DAMP]
        out[i, LEG_COUPLING] = row[FR_COUP]
        out[i, LEG_DELTA_LAMBDA] = sur[0]
        out[i, LEG_COM] = sur[1]
    return out


@njit(cache=True)
def coulomb_leg_points(S, k, a0, da, owner, s):
    """At fraction s[i] of leg owner[i]: (N, 5) rows of the Coulomb quasi-static ratio K_C,
    its class (coulomb_one), Delta-lambda, grad Delta-lambda . da and the capacity imbalance
    right minus left foot (k: coulomb consts)."""
    n = s.size
    out = np.empty((n, 5))
    w = surrogate_work(S)
    sur = np.empty(6)
    buf = np.empty(MAX_CROSS)
    fr = np.empty(N_ROW)
    co = np.empty(N_CO)
    seg = np.empty((3, MAX_CROSS))
    for i in range(n):
        o = owner[i]
        al = max(a0[o, 0] + s[i] * da[o, 0], 0.0)
        ar = max(a0[o, 1] + s[i] * da[o, 1], 0.0)
        surrogate_point(S, al, ar, True, 2, sur, w)
        coulomb_one(al, ar, sur[0], sur[1], k, buf, fr, seg, co)
        out[i, 0] = co[CO_K]
        out[i, 1] = co[CO_CLASS]
        out[i, 2] = sur[0]
        out[i, 3] = sur[2] * da[o, 0] + sur[4] * da[o, 1]
        out[i, 4] = co[CO_WR] - co[CO_WL]
    return out


@njit(cache=True)
def _coulomb_leg_force(t, omega, a0l, a0r, vl, vr, S, k, eps, weight):
    w = surrogate_work(S)
    sur = np.empty(6)
    buf = np.empty(MAX_CROSS)
    fr = np.empty(N_ROW)
    co = np.empty(N_CO)
    seg = np.empty((3, MAX_CROSS))
    al = max(a0l + t * vl, 0.0)
    ar = max(a0r + t * vr, 0.0)
    surrogate_point(S, al, ar, True, 2, sur, w)
    q = sur[2] * vl + sur[4] * vr
    xi = omega - (sur[3] * vl + sur[5] * vr)
    return coulomb_force(al, ar, sur[0], sur[1], k, xi, q, eps, weight, buf, fr, seg, co)


@njit(cache=True)
def coulomb_leg_rhs(t, y, a0l, a0r, vl, vr, S, k, eps, m, weight):
    """(X_com, Omega)' under regularised Coulomb friction at time t of a piece of a leg that
    starts at A = (a0l, a0r) at t = 0 and moves at dA/dt = (vl, vr)."""
    f = _coulomb_leg_force(t, y[1], a0l, a0r, vl, vr, S, k, eps, weight)[0]
    out = np.empty(2)
    out[0] = y[1]
    out[1] = f / m
    return out


@njit(cache=True)
def coulomb_leg_jac(t, y, a0l, a0r, vl, vr, S, k, eps, m, weight):
    df = _coulomb_leg_force(t, y[1], a0l, a0r, vl, vr, S, k, eps, weight)[1]
    jac = np.zeros((2, 2))
    jac[0, 1] = 1.0
    jac[1, 1] = df / m
    return jac


# -- the A(t) fit (shape_fit.py) ----------------------------------------------------------
@njit(cache=True)
def surrogate_feasible(S, al, ar):
    """Whether (A_L, A_R) lies in the surrogate's domain (the feasible region)."""
    if al < 0.0 or ar < 0.0:
        return False
    if al <= S.c_square and ar <= S.c_square:
        return True
    w = np.empty((2, S.r_coef.shape[1]))
    r, _ = radius_point(S.r_edges, S.r_coef, math.atan2(ar, al), w)
    return math.hypot(al, ar) <= r * (1.0 + 1e-12)


@njit(cache=True)
def _marker_model(S, p, meas, seen, w, sur, model, jac, res):
    """Model markers (K, 2) in mm at p = (A_L, A_R, x0, y0, theta), the Jacobian rows of the
    seen markers (2n, 5) and their residuals (2n,); returns the cost sum(res^2), or -1 where
    p is outside the feasible region. S: a MarkerSurrogate's kernel_data (outputs x_0..x_K-1,
    y_0..y_K-1 in cm, body frame)."""
    if not surrogate_feasible(S, p[0], p[1]):
        return -1.0
    n_k = meas.shape[0]
    m = 2 * n_k
    surrogate_point(S, p[0], p[1], True, m, sur, w)
    c, s = math.cos(p[4]), math.sin(p[4])
    row = 0
    cost = 0.0
    for k in range(n_k):
        bx, by = 10.0 * sur[k], 10.0 * sur[n_k + k]
        model[k, 0] = bx * c - by * s + p[2]
        model[k, 1] = bx * s + by * c + p[3]
        if not seen[k]:
            continue
        for a in range(2):  # d/dA_L, d/dA_R
            dbx, dby = 10.0 * sur[(a + 1) * m + k], 10.0 * sur[(a + 1) * m + n_k + k]
            jac[row, a] = dbx * c - dby * s
            jac[row + 1, a] = dbx * s + dby * c
        jac[row, 2], jac[row, 3], jac[row, 4] = 1.0, 0.0, -bx * s - by * c
        jac[row + 1, 2], jac[row + 1, 3], jac[row + 1, 4] = 0.0, 1.0, bx * c - by * s
        res[row] = model[k, 0] - meas[k, 0]
        res[row + 1] = model[k, 1] - meas[k, 1]
        cost += res[row] ** 2 + res[row + 1] ** 2
        row += 2
    return cost


@njit(cache=True)
def marker_fit(S, meas, seen, p, max_iter, model, jtj):
    """Levenberg-Marquardt for p = (A_L, A_R, x0, y0, theta) from the given p (updated in
    place) to the seen markers meas (K, 2) mm; steps that leave the feasible region count as
    failed. Fills model (K, 2) and jtj (5, 5) at the solution; returns (converged, cost)."""
    n = 0
    for k in range(seen.size):
        n += seen[k]
    w = surrogate_work(S)
    sur = np.empty(3 * 2 * meas.shape[0])
    jac = np.empty((2 * n, 5))
    res = np.empty(2 * n)
    jac_q = np.empty((2 * n, 5))
    res_q = np.empty(2 * n)
    model_q = np.empty_like(model)
    cost = _marker_model(S, p, meas, seen, w, sur, model, jac, res)
    if cost < 0:
        return False, cost
    lam = 1e-3
    q = np.empty(5)
    converged = False
    for _ in range(max_iter):
        a = jac.T @ jac
        g = jac.T @ res
        for i in range(2):
            # A >= 0: an amplitude at its bound that the gradient pushes below it stays
            # there (projected step; without this, steps clamped at A = 0 are rejected until
            # max_iter and a relaxed body falls back to the slow bounded solver)
            if p[i] <= 0.0 and g[i] > 0.0:
                for j in range(5):
                    a[i, j] = 0.0
                    a[j, i] = 0.0
                a[i, i] = 1.0
                g[i] = 0.0
        for i in range(5):
            a[i, i] += lam * (a[i, i] + 1e-12)
        step = np.linalg.solve(a, -g)
        # converged when the next step is negligible (judged before trying it, since at the
        # minimum round-off can make any step look like a loss)
        small = True
        for i in range(5):
            if abs(step[i]) > 1e-10 + 1e-8 * abs(p[i]):
                small = False
        if small:
            converged = True
            break
        for i in range(5):
            q[i] = p[i] + step[i]
        q[0] = max(q[0], 0.0)
        q[1] = max(q[1], 0.0)
        cost_q = _marker_model(S, q, meas, seen, w, sur, model_q, jac_q, res_q)
        if 0.0 <= cost_q <= cost:
            done = cost - cost_q <= 1e-12 * cost
            p[:] = q
            model[:] = model_q
            jac[:] = jac_q
            res[:] = res_q
            cost = cost_q
            lam = max(lam / 10.0, 1e-9)
            if done:
                converged = True
                break
        else:
            lam *= 10.0
    jtj[:] = jac.T @ jac
    return converged, cost
