"""Independent high-precision reference for the shape model, written straight from the paper's
equations with mpmath (30 significant digits): arclength by the naive integrand sqrt(1 + f'^2)
in extended precision, the root by mpmath's bracketing solver. Shares no code with the package.
"""

from __future__ import annotations

import mpmath as mp

mp.mp.dps = 30


def _model(alpha, beta, sigma_min, a_l, a_r, delta):
    """The slope f'(p + t) of eq. 6, with every distance to a bump end formed as
    (p - end) + t so that a point t away from a breakpoint p keeps full relative precision."""
    alpha, beta, sm = mp.mpf(alpha), mp.mpf(beta), mp.mpf(sigma_min)
    a_l, a_r, d = mp.mpf(a_l), mp.mpf(a_r), mp.mpf(delta)
    s_end = sm + d
    norm = mp.gamma(alpha + beta) / (mp.gamma(alpha) * mp.gamma(beta))

    def db(x, xc):  # derivative of the beta density at x, with xc = 1 - x
        return norm * x ** (alpha - 2) * xc ** (beta - 2) * ((alpha - 1) * xc - (beta - 1) * x)

    def slope(p, t):
        v = mp.mpf(0)
        x, xc = (p + t) / sm, ((sm - p) - t) / sm
        if x > 0 and xc > 0:
            v += a_l * db(x, xc) / sm
        y, yc = ((s_end - p) - t) / sm, ((p - d) + t) / sm
        if y > 0 and yc > 0:
            v -= a_r * db(y, yc) / sm
        return v

    pts = sorted({mp.mpf(0), d, sm, s_end})
    return slope, pts, s_end


def arclength(alpha, beta, sigma_min, a_l, a_r, delta, weight=None):
    """Integral of weight(s) sqrt(1 + f'(s)^2) over [0, S], split at the bump ends.

    Each piece is halved and each half mapped by s = end +- h v^m, which turns an endpoint
    singularity (s - end)^(e-2) with e = min(alpha, beta) > 1 into a bounded integrand
    when m >= 1/(e - 1); mpmath's tanh-sinh then converges to full precision.
    """
    slope, pts, _ = _model(alpha, beta, sigma_min, a_l, a_r, delta)
    m = int(mp.ceil(1 / (min(mp.mpf(alpha), mp.mpf(beta)) - 1))) + 1
    w = weight or (lambda s: 1)
    total = mp.mpf(0)
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        h = (q - p) / 2
        if h == 0:
            continue
        for end, sign in ((p, 1), (q, -1)):
            def piece(v, end=end, sign=sign, h=h):
                t = sign * h * v**m
                return w(end + t) * mp.sqrt(1 + slope(end, t) ** 2) * h * m * v ** (m - 1)
            total += mp.quad(piece, [0, 1])
    return total


def delta_lambda(alpha, beta, sigma_min, length, a_l, a_r):
    L = mp.mpf(length)

    def g(d):
        return arclength(alpha, beta, sigma_min, a_l, a_r, d) - L

    lo, hi = mp.mpf(0), L - mp.mpf(sigma_min)
    if g(lo) >= 0:
        return lo
    return mp.findroot(g, (lo, hi), solver="anderson", tol=mp.mpf(10) ** -18)


def com_x(alpha, beta, sigma_min, length, a_l, a_r):
    d = delta_lambda(alpha, beta, sigma_min, length, a_l, a_r)
    num = arclength(alpha, beta, sigma_min, a_l, a_r, d, weight=lambda s: s)
    den = arclength(alpha, beta, sigma_min, a_l, a_r, d)
    return d, num / den
