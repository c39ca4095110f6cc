"""The shape of one body in the compiled kernels: f(s) and f'(s) (as shape.ShapeModel.height
and .slope), and the layout of the robot constants every kernel reads (`CONSTS`)."""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit


class Consts(NamedTuple):
    """Where each robot constant sits in the float64 `consts` array the kernels read
    (contact.kernel_consts builds it)."""

    sigma_min: int   # sigma_min (cm)
    alpha: int
    beta: int
    norm: int        # 1 / B(alpha, beta)
    f_gnd: int       # f_GND (cm)
    mu_high: int     # the high and low friction coefficients (viscous or Coulomb)
    mu_low: int
    c_min: int       # c_min (cm)
    rule: int        # 0 contact-length, 1 tangent-angle
    psi: int         # the critical tangent angle (rad)


CONSTS = Consts(*range(len(Consts._fields)))


@njit(cache=True, inline="always")
def _bump_hg(x, xc, k):
    """b(x) and db/dx with xc = 1 - x exact, from one exp of the shared power
    x**(alpha-2) xc**(beta-2) (an exponent of exactly 0 skips its log)."""
    ea, eb = k[CONSTS.alpha] - 2.0, k[CONSTS.beta] - 2.0
    e = 0.0
    if ea != 0.0:
        e += ea * (math.log(x) if x > 0.0 else -math.inf)
    if eb != 0.0:
        e += eb * (math.log(xc) if xc > 0.0 else -math.inf)
    w = k[CONSTS.norm] * math.exp(e)  # inf at an end whose exponent is negative
    g = w * ((k[CONSTS.alpha] - 1.0) * xc - (k[CONSTS.beta] - 1.0) * x)
    h = 0.0 if (x == 0.0 or xc == 0.0) else w * x * xc  # alpha, beta > 1: b = 0 at its ends
    return h, g


@njit(cache=True, inline="always")
def _clip01(v):
    return min(max(v, 0.0), 1.0)


@njit(cache=True)
def height_slope(s, al, ar, d, k):
    """f(s) and f'(s) of one shape (as ShapeModel.height and .slope; the slope is +-inf
    where it is unbounded)."""
    sm = k[CONSTS.sigma_min]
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
