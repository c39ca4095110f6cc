"""The friction row of one shape (contact.Friction): the viscous law's damping c and coupling k,
the feet's contact lengths and friction branches, and the continuous quantities whose sign
changes flip them (`FR` names its columns)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .contacts import MAX_CROSS, contacts_one, track_crossing
from .shape import CONSTS, slope


class FrictionRow(NamedTuple):
    """The columns of a friction row (friction_one)."""

    damping: int      # c (g/s)
    coupling: int     # k (g/s)
    len_left: int     # the feet's contact lengths after the c_min correction (cm)
    len_right: int
    low_left: int     # the foot slides on its low-friction element (0/1)
    low_right: int
    n_cross: int      # contact crossings
    clamp_left: int   # the foot's contact was lengthened to c_min (0/1)
    clamp_right: int
    below: int        # crossings below the bump ends (see contact.Friction)
    raw_left: int     # the raw foot contact lengths (cm)
    raw_right: int
    psi_left: int     # the foot tangent angles (rad; tangent-angle rule only)
    psi_right: int
    h_max: int        # the body's highest point above f_GND (cm)
    signature: int    # an integer that changes exactly where c(A), k(A) stop being smooth


FR = FrictionRow(*range(len(FrictionRow._fields)))
N_ROW = len(FR)


@njit(cache=True)
def friction_one(al, ar, d, k, buf, out):
    """Friction of one shape into out[0:N_ROW] (the columns of FR): damping c, coupling k,
    left and right contact lengths, left_low, right_low, crossings, left clamped, right clamped,
    crossings below the bump ends (see contact.Friction), then the continuous quantities whose
    sign changes flip those flags: the raw foot contact lengths, the foot tangent angles (rad;
    tangent-angle rule only), the body's highest point above f_GND, and the signature. The
    crossings are left in buf."""
    m = contacts_one(al, ar, d, k, buf, out[FR.h_max:])
    _friction_of_crossings(al, ar, d, k, buf, m, out)


@njit(cache=True)
def friction_tracked(al, ar, d, k, prev, m, buf, out):
    """friction_one for a shape whose m crossings lie near prev[:m] (a neighbouring shape of
    the same contact topology): each crossing is tracked by Newton instead of searched for.
    Falls back to the full search when tracking fails or the crossings come out of order.
    out[FR.h_max] is not computed (NaN)."""
    s_end = k[CONSTS.sigma_min] + d
    lo = 0.0
    for r in range(m):
        x = track_crossing(prev[r], r % 2 == 0, lo, s_end, al, ar, d, k)
        if math.isnan(x) or x < lo:
            friction_one(al, ar, d, k, buf, out)
            return
        buf[r] = x
        lo = x
    out[FR.h_max] = math.nan
    _friction_of_crossings(al, ar, d, k, buf, m, out)


@njit(cache=True)
def _friction_of_crossings(al, ar, d, k, buf, m, out):
    sm = k[CONSTS.sigma_min]
    s_end = sm + d
    mu_hi, mu_lo, cmin = k[CONSTS.mu_high], k[CONSTS.mu_low], k[CONSTS.c_min]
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
    if k[CONSTS.rule] == 0.0:
        low_l = raw_l < cmin and not spanning
        low_r = raw_r < cmin and not spanning
    else:  # tangent-angle: the foot's tangent angle against the DFM's critical angle
        psi_l = math.atan(abs(slope(0.0, al, ar, d, k)))
        psi_r = math.atan(abs(slope(s_end, al, ar, d, k)))
        low_l = psi_l > k[CONSTS.psi] and not spanning
        low_r = psi_r > k[CONSTS.psi] and not spanning
    len_l = s_end if spanning else max(raw_l, cmin)
    len_r = 0.0 if spanning else max(raw_r, cmin)
    mu_l = mu_lo if low_l else mu_hi
    mu_r = mu_lo if low_r else mu_hi
    out[FR.damping] = mu_l * len_l + mu_r * len_r + mu_hi * int_len
    out[FR.coupling] = mu_r * len_r + mu_hi * int_mom + (mu_hi * 0.5 * s_end if spanning else 0.0)
    out[FR.len_left] = len_l
    out[FR.len_right] = len_r
    out[FR.low_left] = low_l
    out[FR.low_right] = low_r
    out[FR.n_cross] = m
    out[FR.clamp_left] = raw_l < cmin and not spanning
    out[FR.clamp_right] = raw_r < cmin and not spanning
    out[FR.below] = below
    out[FR.raw_left] = raw_l
    out[FR.raw_right] = raw_r
    out[FR.psi_left] = psi_l
    out[FR.psi_right] = psi_r
    # an integer that changes exactly where c(A), k(A) stop being smooth: a foot's friction
    # branch, its c_min clamp, the number of crossings, or a crossing passing a bump end
    out[FR.signature] = (m * 16 + 8 * low_l + 4 * low_r + 2 * out[FR.clamp_left]
                         + out[FR.clamp_right] + 256 * below)


@njit(cache=True)
def friction_many(al, ar, d, k):
    n = al.size
    out = np.empty((n, N_ROW))
    buf = np.empty(MAX_CROSS)
    for i in range(n):
        friction_one(al[i], ar[i], d[i], k, buf, out[i])
    return out
