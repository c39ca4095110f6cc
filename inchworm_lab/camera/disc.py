"""Exact pixel coverage of a disc, and the maximum-likelihood disc fit built on it.

A marker seen by a camera is (to the resolution that matters here) a uniformly bright disc
composited over its surround: each pixel reads b (1 - c) + m c, where c is the fraction of the
pixel's unit square the disc covers. `coverage` computes c exactly (inclusion-exclusion of the
disc's area below and left of each pixel corner, from the closed-form antiderivative of the
half-chord), with its gradient in the centre and the radius (half-chord lengths and arc
lengths: the area's derivative along a moving boundary). It is exact to rounding (1e-13 of
the disc's area, grazing corners included; tested against the total area, independent
quadrature and finite differences), so the simulated scene renders markers with it and
`fit_disc` uses it as its model.

`fit_disc` is Gauss-Newton on (cx, cy, r, b, m) over the pixels within r + FIT_PAD_PX of the
start: the least-squares (maximum-likelihood for Gaussian noise) estimate of the centre, which
reaches the Cramér-Rao bound (`fisher_xy`) where the model holds: a round marker over a
uniform surround at least FIT_PAD_PX wide. Its first iteration takes the edge as a linear
ramp (cheap, ~0.01 px biased), the next ones are exact. Pixel convention: OpenCV's (the centre
of pixel (i, j) at x = j, y = i).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: the fit reads pixels whose centres lie within r + FIT_PAD_PX of the starting centre: every
#: pixel the edge can reach (0.71 px, half a diagonal) plus a ring of pure surround for b
FIT_PAD_PX = 1.5
FIT_ITERS = 4
#: on noise-free discs Gauss-Newton converges quadratically: after an exact step of d px the
#: centre is within ~1.4-2.6 d^2 of the optimum (STEP_RESIDUAL; radius 14 to 1.6 px, starts
#: 0.3 px off). It stops once that is under a tenth of the centre's standard error
#: (_converged), the step between these bounds; with noise, what stopping leaves is 2-7% of
#: the Cramér-Rao bound (RMS, tested), under 0.3% added in quadrature
STEP_RESIDUAL = 2.6
STEP_MIN_PX, STEP_MAX_PX = 0.003, 0.03


@njit(cache=True, inline="always")
def _arc(t, r):
    """(asin(t / r), sqrt(r^2 - t^2)) for t > -r, clamped at t >= r: what _corner needs of
    one coordinate of a corner (shared by a whole row or column of pixel corners). Computed
    as sqrt((r - t)(r + t)) and atan2, which stay exact where the corner grazes the circle
    (asin(t / r) near t = r would lose half the digits: 1e-10 of the disc's area)."""
    if t >= r:
        return 0.5 * math.pi, 0.0
    s = math.sqrt((r - t) * (r + t))
    return math.atan2(t, s), s


@njit(cache=True, inline="always")
def _corner(x, y, r, ux, sx, uy, sy):
    """Area, d/dx, d/dy and d/dr of the disc of radius r at the origin intersected with the
    quadrant {u <= x, v <= y}, given (ux, sx) = _arc(x, r) and (uy, sy) = _arc(y, r) (any
    values where x <= -r or y <= -r). S(t) = integral_0^t sqrt(r^2 - u^2) du =
    (t sqrt(r^2 - t^2) + r^2 asin(t / r)) / 2 is odd, asin(sqrt(r^2 - y^2) / r) =
    pi / 2 - asin(|y| / r), and the arc's angles are the same arcsines."""
    if x <= -r or y <= -r:
        return 0.0, 0.0, 0.0, 0.0
    r2 = r * r
    quarter = 0.25 * math.pi * r2
    xc = min(x, r)
    s_x = 0.5 * (xc * sx + r2 * ux)  # S(xc)
    # d/dx: the length of the vertical chord at u = x below y; d/dy likewise
    ax = min(max(min(y, r) + sx, 0.0), 2.0 * sx)
    ay = min(max(xc + sy, 0.0), 2.0 * sy)
    if y >= r:  # the half-plane u <= x
        area = 2.0 * (s_x + quarter)
    else:
        a = sy  # the chord v = y spans |u| < a
        s_a = 0.5 * (a * abs(y) + r2 * (0.5 * math.pi - abs(uy)))  # S(a)
        if y >= 0.0 and xc <= -a:  # full columns only
            area = 2.0 * (s_x + quarter)
        elif xc > -a:  # the part below y for |u| < a (plus full columns if y >= 0)
            s_hi = s_x if xc < a else s_a
            area = y * (min(xc, a) + a) + s_hi + s_a
            if y >= 0.0:
                area += 2.0 * (quarter - s_a)
                if xc > a:
                    area += 2.0 * (s_x - s_a)
        else:
            area = 0.0
    # d/dr: the arc length of the circle inside the quadrant, r times the measure of
    # {phi : cos phi <= x / r, sin phi <= y / r} = [al, 2 pi - al] & [pi - be, 2 pi + be]
    al = 0.5 * math.pi - ux
    be = uy
    hi_a = 2.0 * math.pi - al
    hi_b = 2.0 * math.pi + be
    meas = max(0.0, min(hi_a, hi_b) - max(al, math.pi - be))
    if be > 0.0:  # the wrapped part [0, be] of the second arc
        meas += max(0.0, min(hi_a, be) - al)
    return area, ax, ay, r * meas


@njit(cache=True, inline="always")
def _corner_at(x, y, r):
    """_corner of one isolated corner."""
    if x <= -r or y <= -r:
        return 0.0, 0.0, 0.0, 0.0
    ux, sx = _arc(x, r)
    uy, sy = _arc(y, r)
    return _corner(x, y, r, ux, sx, uy, sy)


@njit(cache=True)
def coverage(px, py, cx, cy, r):
    """(c, dc/dcx, dc/dcy, dc/dr): the fraction of the unit pixel centred at (px, py) covered by
    the disc of radius r centred at (cx, cy), and its gradient."""
    x0, x1 = px - 0.5 - cx, px + 0.5 - cx
    y0, y1 = py - 0.5 - cy, py + 0.5 - cy
    a11, x11, y11, r11 = _corner_at(x1, y1, r)
    a01, x01, y01, r01 = _corner_at(x0, y1, r)
    a10, x10, y10, r10 = _corner_at(x1, y0, r)
    a00, x00, y00, r00 = _corner_at(x0, y0, r)
    c = a11 - a01 - a10 + a00
    # moving the centre by +d moves the corners by -d
    gx = -(x11 - x01 - x10 + x00)
    gy = -(y11 - y01 - y10 + y00)
    gr = r11 - r01 - r10 + r00
    return min(max(c, 0.0), 1.0), gx, gy, gr


@njit(cache=True)
def paint(img, cx, cy, r, value):
    """Composite a disc of brightness `value` over float image `img` in place with exact
    coverage: img = img (1 - c) + value c."""
    h, w = img.shape
    for y in range(max(int(math.floor(cy - r - 1)), 0), min(int(math.ceil(cy + r + 1)) + 1, h)):
        for x in range(max(int(math.floor(cx - r - 1)), 0),
                       min(int(math.ceil(cx + r + 1)) + 1, w)):
            d = math.hypot(x - cx, y - cy)
            if d >= r + 0.7072:
                continue
            c = 1.0 if d <= r - 0.7072 else coverage(x, y, cx, cy, r)[0]
            if c > 0.0:
                img[y, x] = img[y, x] * (1.0 - c) + value * c


@njit(cache=True)
def fisher_xy(background, cx, cy, r, value):
    """The Fisher information matrix (x, y) of a disc's centre per unit noise variance, for the
    disc composited over `background`: the sum over pixels of k k^T, k = (value - b) grad c."""
    h, w = background.shape
    f = np.zeros((2, 2))
    for y in range(max(int(math.floor(cy - r - 1)), 0), min(int(math.ceil(cy + r + 1)) + 1, h)):
        for x in range(max(int(math.floor(cx - r - 1)), 0),
                       min(int(math.ceil(cx + r + 1)) + 1, w)):
            d = math.hypot(x - cx, y - cy)
            if d >= r + 0.7072 or d <= r - 0.7072:
                continue
            _, gx, gy, _ = coverage(x, y, cx, cy, r)
            k = value - background[y, x]
            f[0, 0] += k * k * gx * gx
            f[0, 1] += k * k * gx * gy
            f[1, 1] += k * k * gy * gy
    f[1, 0] = f[0, 1]
    return f


@njit(cache=True)
def _cholesky_solve(a, b):
    """Solve a x = b in place (b <- x) for symmetric positive definite `a`, of which only the
    upper triangle is read (and overwritten with the factor). False when not positive
    definite (a singular fit: too few edge pixels, a flat window)."""
    n = b.shape[0]
    for j in range(n):  # a = U^T U, U upper triangular
        d = a[j, j]
        for k in range(j):
            d -= a[k, j] * a[k, j]
        if not d > 1e-12 * (1.0 + abs(a[j, j])):
            return False
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, n):
            v = a[j, i]
            for k in range(j):
                v -= a[k, j] * a[k, i]
            a[j, i] = v / d
    for i in range(n):  # U^T z = b
        v = b[i]
        for k in range(i):
            v -= a[k, i] * b[k]
        b[i] = v / a[i, i]
    for i in range(n - 1, -1, -1):  # U x = z
        v = b[i]
        for k in range(i + 1, n):
            v -= a[i, k] * b[k]
        b[i] = v / a[i, i]
    return True


@njit(cache=True)
def _converged(u, var, d):
    """Whether Gauss-Newton may stop after an exact step of d px: what it leaves, at most
    STEP_RESIDUAL d^2, is under a tenth of the centre's own standard error
    sqrt(var tr[(J^T J)^-1]_xy) (u: the Cholesky factor of J^T J), so a noisy frame stops at
    a looser step than a clean one; the step is kept within [STEP_MIN_PX, STEP_MAX_PX]."""
    n = u.shape[0]
    tr = 0.0
    e = np.zeros(n)
    for k in range(2):  # the (k, k) entries of (U^T U)^-1: |U^-T e_k|^2
        e[:] = 0.0
        for i in range(n):  # U^T z = e_k
            v = 1.0 if i == k else 0.0
            for j in range(i):
                v -= u[j, i] * e[j]
            e[i] = v / u[i, i]
        for i in range(n):
            tr += e[i] * e[i]
    se = math.sqrt(var * tr)
    tol = min(max(math.sqrt(0.1 * se / STEP_RESIDUAL), STEP_MIN_PX), STEP_MAX_PX)
    return d < tol


@njit(cache=True, inline="always")
def _span(centre, q, lo, hi):
    """The integers x in [lo, hi] with (x - centre)^2 <= q, as (first, last) (empty: last <
    first)."""
    if q < 0.0:
        return lo, lo - 1
    t = math.sqrt(q)
    return max(int(math.ceil(centre - t)), lo), min(int(math.floor(centre + t)), hi)


@njit(cache=True)
def fit_disc(img, cx, cy, r, iters):
    """Least-squares fit of b (1 - c) + m c, c the disc coverage, to the pixels of `img`
    within r + FIT_PAD_PX of the starting centre: Gauss-Newton on all five, b and m starting
    at the means of the pixels surely outside and inside the starting disc. Pixels surely
    outside the disc (c = 0) inform b alone and those surely inside (c = 1) m alone, so they
    enter as row sums (prefix sums over the window); only edge pixels are visited, each
    coverage from the four corners it shares with its neighbours, each corner computed once
    per iteration. With iters > 1 the first iteration takes the edge as a linear ramp,
    c = clip(r - d + 1/2), which costs no arcsines and brings a centroid's 0.05-0.1 px to
    within one or two exact steps; it stops once an exact step is small against the centre's
    own standard error (_converged).
    Returns (cx, cy, r, b, m, ok); ok is False (and the start is returned) when the pixels
    leave the image, or a step is singular or leaves the window."""
    h, w = img.shape
    ro = r + FIT_PAD_PX
    x0, x1 = int(math.floor(cx - ro)), int(math.ceil(cx + ro))
    y0, y1 = int(math.floor(cy - ro)), int(math.ceil(cy + ro))
    if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h or r <= 0.5:
        return cx, cy, r, 0.0, 0.0, False
    sx, sy, sr = cx, cy, r
    ny, nx = y1 - y0 + 1, x1 - x0 + 1
    # one integer and one float allocation, carved into the per-row and per-corner arrays:
    # [rlo, rhi] of each row are the fitted pixels (fixed by the start), [elo, ehi] those not
    # surely outside the current disc, [ilo, ihi] those surely inside
    spans = np.empty((6, ny), np.int64)
    rlo, rhi, elo, ehi, ilo, ihi = spans[0], spans[1], spans[2], spans[3], spans[4], spans[5]
    cols, rows = nx + 1, ny + 1
    buf = np.empty(2 * ny * cols + 4 * rows * cols + 2 * cols + 2 * rows + 35)
    pre = buf[:ny * cols].reshape((ny, cols))  # the rows' prefix sums, of values and squares
    pre2 = buf[ny * cols:2 * ny * cols].reshape((ny, cols))
    at = 2 * ny * cols
    # corner (i, j) is the lower-left corner of pixel (y0 + i, x0 + j); per iteration the
    # corners the edge pixels need, and the _arc of each corner column and row
    corner = buf[at:at + 4 * rows * cols].reshape((4, rows, cols))
    at += 4 * rows * cols
    col_u, col_s = buf[at:at + cols], buf[at + cols:at + 2 * cols]
    at += 2 * cols
    row_u, row_s = buf[at:at + rows], buf[at + rows:at + 2 * rows]
    at += 2 * rows
    p, jtr = buf[at:at + 5], buf[at + 5:at + 10]
    jtj = buf[at + 10:at + 35].reshape((5, 5))
    p[0], p[1], p[2], p[3], p[4] = cx, cy, r, 0.0, 0.0
    for i in range(ny):
        rlo[i], rhi[i] = _span(sx, ro * ro - (y0 + i - sy) ** 2, x0, x1)
        pre[i, 0] = pre2[i, 0] = 0.0
        for j in range(nx):
            v = float(img[y0 + i, x0 + j])
            pre[i, j + 1] = pre[i, j] + v
            pre2[i, j + 1] = pre2[i, j] + v * v
    for it in range(iters):
        pcx, pcy, pr = p[0], p[1], p[2]
        e_in = (pr - 0.7072) ** 2 if pr > 0.7072 else -1.0  # pixels surely inside: c = 1
        e_out = (pr + 0.7072) ** 2  # beyond: c = 0
        n0 = n1 = 0
        s0 = s1 = q0 = q1 = 0.0  # sums of the values and squares surely outside / inside
        for i in range(ny):
            lo, hi = rlo[i], rhi[i]
            dy2 = (y0 + i - pcy) ** 2
            elo[i], ehi[i] = _span(pcx, e_out - dy2, lo, hi)  # not surely outside
            ilo[i], ihi[i] = _span(pcx, e_in - dy2, lo, hi)   # surely inside
            if hi < lo:
                continue
            n_ne = max(ehi[i] - elo[i] + 1, 0)
            s_ne = pre[i, ehi[i] - x0 + 1] - pre[i, elo[i] - x0] if n_ne else 0.0
            n0 += hi - lo + 1 - n_ne
            s0 += pre[i, hi - x0 + 1] - pre[i, lo - x0] - s_ne
            q0 += pre2[i, hi - x0 + 1] - pre2[i, lo - x0]
            if n_ne:
                q0 -= pre2[i, ehi[i] - x0 + 1] - pre2[i, elo[i] - x0]
            if ihi[i] >= ilo[i]:
                n1 += ihi[i] - ilo[i] + 1
                s1 += pre[i, ihi[i] - x0 + 1] - pre[i, ilo[i] - x0]
                q1 += pre2[i, ihi[i] - x0 + 1] - pre2[i, ilo[i] - x0]
            else:
                ilo[i], ihi[i] = ehi[i] + 1, ehi[i]  # no inside: the edge is all [elo, ehi]
        if it == 0:  # start b and m at the means of the pixels surely outside and inside
            if n0 == 0 or n1 == 0:
                return sx, sy, sr, 0.0, 0.0, False
            p[3], p[4] = s0 / n0, s1 / n1
        k = p[4] - p[3]
        ramp = it == 0 and iters > 1  # (biased by ~0.01 px; the exact steps remove it)
        if not ramp:
            for j in range(nx + 1):
                t = x0 + j - 0.5 - pcx
                if t > -pr:
                    col_u[j], col_s[j] = _arc(t, pr)
            for i in range(ny + 1):
                t = y0 + i - 0.5 - pcy
                if t > -pr:
                    row_u[i], row_s[i] = _arc(t, pr)
            for i in range(ny + 1):  # corner row i: the top of pixel row i, bottom of i - 1
                # the corners of the edge pixels of rows i - 1 and i: the union of their
                # spans, less the corners between pixels inside in both rows
                ia, ib = max(i - 1, 0), min(i, ny - 1)
                lo = min(elo[ia], elo[ib])
                hi = max(ehi[ia], ehi[ib]) + 1
                in_lo = max(ilo[ia], ilo[ib])
                in_hi = min(ihi[ia], ihi[ib])
                yc = y0 + i - 0.5 - pcy
                ui, si = row_u[i], row_s[i]
                if in_hi <= in_lo:  # two runs: [lo, in_lo] and [in_hi + 1, hi]
                    in_lo, in_hi = hi, hi
                for run in range(2):
                    first, last = (lo, in_lo) if run == 0 else (in_hi + 1, hi)
                    for x in range(first, last + 1):
                        jj = x - x0
                        a, gx, gy, gr = _corner(x - 0.5 - pcx, yc, pr, col_u[jj], col_s[jj],
                                                ui, si)
                        corner[0, i, jj], corner[1, i, jj] = a, gx
                        corner[2, i, jj], corner[3, i, jj] = gy, gr
        a00 = a01 = a02 = a03 = a04 = a11 = a12 = a13 = a14 = a22 = a23 = a24 = 0.0
        a33 = a34 = a44 = r0 = r1 = r2 = r3 = r4 = 0.0
        for i in range(ny):
            y = y0 + i
            # the edge pixels: [elo, ehi] less [ilo, ihi], two runs
            split = ilo[i] if ihi[i] >= ilo[i] else ehi[i] + 1
            for run in range(2):
                first, last = (elo[i], split - 1) if run == 0 else (ihi[i] + 1, ehi[i])
                if run == 1 and ihi[i] < ilo[i]:
                    break
                for x in range(first, last + 1):
                    if ramp:
                        ex, ey = x - pcx, y - pcy
                        d = math.sqrt(ex * ex + ey * ey)
                        c = pr - d + 0.5
                        if c <= 0.0 or c >= 1.0:
                            c = min(max(c, 0.0), 1.0)
                            gx = gy = gr = 0.0
                        else:
                            gx, gy, gr = ex / d, ey / d, 1.0
                    else:  # inclusion-exclusion over the pixel's corners (as coverage)
                        j = x - x0
                        c = min(max(corner[0, i + 1, j + 1] - corner[0, i + 1, j]
                                    - corner[0, i, j + 1] + corner[0, i, j], 0.0), 1.0)
                        gx = -(corner[1, i + 1, j + 1] - corner[1, i + 1, j]
                               - corner[1, i, j + 1] + corner[1, i, j])
                        gy = -(corner[2, i + 1, j + 1] - corner[2, i + 1, j]
                               - corner[2, i, j + 1] + corner[2, i, j])
                        gr = (corner[3, i + 1, j + 1] - corner[3, i + 1, j]
                              - corner[3, i, j + 1] + corner[3, i, j])
                    # the Jacobian row (k gx, k gy, k gr, 1 - c, c): its outer product and
                    # residual product accumulate in scalars (registers, not memory)
                    res = img[y, x] - (p[3] + k * c)
                    g0, g1, g2, g3 = k * gx, k * gy, k * gr, 1.0 - c
                    a00 += g0 * g0
                    a01 += g0 * g1
                    a02 += g0 * g2
                    a03 += g0 * g3
                    a04 += g0 * c
                    a11 += g1 * g1
                    a12 += g1 * g2
                    a13 += g1 * g3
                    a14 += g1 * c
                    a22 += g2 * g2
                    a23 += g2 * g3
                    a24 += g2 * c
                    a33 += g3 * g3
                    a34 += g3 * c
                    a44 += c * c
                    r0 += g0 * res
                    r1 += g1 * res
                    r2 += g2 * res
                    r3 += g3 * res
                    r4 += c * res
        jtj[0, 0], jtj[0, 1], jtj[0, 2], jtj[0, 3], jtj[0, 4] = a00, a01, a02, a03, a04
        jtj[1, 1], jtj[1, 2], jtj[1, 3], jtj[1, 4] = a11, a12, a13, a14
        jtj[2, 2], jtj[2, 3], jtj[2, 4] = a22, a23, a24
        jtj[3, 3], jtj[3, 4], jtj[4, 4] = a33, a34, a44
        jtr[0], jtr[1], jtr[2], jtr[3], jtr[4] = r0, r1, r2, r3, r4
        jtj[3, 3] += n0
        jtr[3] += s0 - n0 * p[3]
        jtj[4, 4] += n1
        jtr[4] += s1 - n1 * p[4]
        # the noise variance: the flat pixels' about their own means (the edge's residuals,
        # and b and m, also hold the error of a fit still converging), for _converged
        flat = q0 - s0 * s0 / max(n0, 1) + q1 - s1 * s1 / max(n1, 1)
        var = max(flat, 0.0) / max(n0 + n1 - 2, 1)
        if not _cholesky_solve(jtj, jtr):  # jtr <- the step
            return sx, sy, sr, 0.0, 0.0, False
        step = jtr
        p += step
        if (abs(p[0] - sx) > 1.0 or abs(p[1] - sy) > 1.0 or not (0.5 < p[2] < 2.0 * sr + 1.0)
                or not math.isfinite(p[0] + p[1] + p[2])):
            return sx, sy, sr, 0.0, 0.0, False
        if not ramp and _converged(jtj, var, math.hypot(step[0], step[1])):
            break
    return p[0], p[1], p[2], p[3], p[4], True


# -- a blurred disc: the point-spread function in the model (issue 11) --------------------------
#: the nodes blurred_profile integrates the radial profile with
GL_X, GL_W = np.polynomial.legendre.leggauss(40)
#: a pixel's unit box has the variance of a Gaussian of this sigma squared: a blurred disc
#: integrated over a pixel is modelled as blurred once more by it
BOX_VAR = 1.0 / 12.0


@njit(cache=True, inline="always")
def _i0e(x):
    """exp(-|x|) I0(x) (Abramowitz & Stegun 9.8.1-9.8.2, relative error < 2e-7)."""
    ax = abs(x)
    if ax < 3.75:
        t = (x / 3.75) ** 2
        return math.exp(-ax) * (1.0 + t * (3.5156229 + t * (3.0899424 + t * (
            1.2067492 + t * (0.2659732 + t * (0.0360768 + t * 0.0045813))))))
    t = 3.75 / ax
    return (0.39894228 + t * (0.01328592 + t * (0.00225319 + t * (-0.00157565 + t * (
        0.00916281 + t * (-0.02057706 + t * (0.02635537 + t * (-0.01647633
                                                                + t * 0.00392377)))))))
            ) / math.sqrt(ax)


@njit(cache=True)
def blurred_profile(d, r, s, gx, gw):
    """The fraction of a Gaussian of sigma s centred d from the centre of a disc of radius r
    that falls inside it: int_0^r (rho / s^2) exp(-(rho - d)^2 / 2 s^2) i0e(rho d / s^2)
    drho (Gauss-Legendre on gx, gw), and its derivatives in d and r."""
    s2 = s * s
    p = 0.0
    dp = 0.0
    h = 1e-5
    for k in range(gx.size):
        rho = 0.5 * r * (gx[k] + 1.0)
        w = 0.5 * r * gw[k] * rho / s2
        p += w * math.exp(-(rho - d) ** 2 / (2 * s2)) * _i0e(rho * d / s2)
        dp += w * (math.exp(-(rho - d - h) ** 2 / (2 * s2)) * _i0e(rho * (d + h) / s2)
                   - math.exp(-(rho - d + h) ** 2 / (2 * s2)) * _i0e(rho * (d - h) / s2)
                   ) / (2 * h)
    dr = (r / s2) * math.exp(-(r - d) ** 2 / (2 * s2)) * _i0e(r * d / s2)
    return p, dp, dr


@njit(cache=True)
def fit_blurred_disc(img, cx, cy, r, blur, iters, gx, gw):
    """fit_disc with the disc blurred by a Gaussian of sigma `blur` px (the lens' point-spread
    function, and the pixel's box as a Gaussian of variance 1/12): Gauss-Newton on
    (cx, cy, r, b, m) over the pixels within r + 3 blur + 1.5 px of the start, b and m
    starting at the means outside and inside. Returns (cx, cy, r, b, m, ok)."""
    h, w = img.shape
    s = math.sqrt(blur * blur + BOX_VAR)
    ro = r + 3.0 * s + 1.5
    x0, x1 = int(math.floor(cx - ro)), int(math.ceil(cx + ro))
    y0, y1 = int(math.floor(cy - ro)), int(math.ceil(cy + ro))
    if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h or r <= 0.5:
        return cx, cy, r, 0.0, 0.0, False
    sx, sy = cx, cy
    nin = nout = 0
    sin = sout = 0.0
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            d = math.hypot(x - sx, y - sy)
            if d > ro:
                continue
            if d < r - 2 * s:
                sin += img[y, x]
                nin += 1
            elif d > r + 2 * s:
                sout += img[y, x]
                nout += 1
    if nout == 0:
        return cx, cy, r, 0.0, 0.0, False
    b = sout / nout
    m = sin / nin if nin else float(img[int(round(cy)), int(round(cx))])
    p = np.array([cx, cy, r, b, m])
    jtj = np.empty((5, 5))
    jtr = np.empty(5)
    for _ in range(iters):
        jtj[:] = 0.0
        jtr[:] = 0.0
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                if (x - sx) ** 2 + (y - sy) ** 2 > ro * ro:
                    continue
                dx, dy = x - p[0], y - p[1]
                d = math.hypot(dx, dy)
                c, dc_dd, dc_dr = blurred_profile(d, p[2], s, gx, gw)
                k = p[4] - p[3]
                res = img[y, x] - (p[3] + k * c)
                g0 = -k * dc_dd * dx / d if d > 1e-12 else 0.0
                g1 = -k * dc_dd * dy / d if d > 1e-12 else 0.0
                g = (g0, g1, k * dc_dr, 1.0 - c, c)
                for i in range(5):
                    jtr[i] += g[i] * res
                    for j in range(5):
                        jtj[i, j] += g[i] * g[j]
        if abs(np.linalg.det(jtj)) < 1e-300:
            return cx, cy, r, 0.0, 0.0, False
        step = np.linalg.solve(jtj, jtr)
        p += step
        if not (abs(p[0] - sx) < ro and abs(p[1] - sy) < ro and 0.3 < p[2] < ro):
            return cx, cy, r, 0.0, 0.0, False
        if abs(step[0]) < 1e-5 and abs(step[1]) < 1e-5:
            break
    return p[0], p[1], p[2], p[3], p[4], True
