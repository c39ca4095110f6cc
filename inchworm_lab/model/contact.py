"""Body-ground contact segments (paper eq. 12) and the differential viscous friction
(eqs. 13-16) they produce, vectorised over many shapes.

Contact C = {sigma in [0, S] : f(sigma) <= f_GND}. Its ends are roots of f - f_GND: the curve
is sampled on a grid, its critical points (roots of f') are located and inserted so that no
excursion above or below f_GND between samples is missed (a grazing bump or dip is found as long
as its two crossings are not within one grid cell of a *second* critical point), and each sign
change is refined to 1e-13 cm.

Friction per segment (force = -mu * velocity * projected length):
* the segment at the left foot moves with the body frame (v^b = 0),
* the segment at the right foot moves with the right foot (v^b = d Delta-lambda / dt),
* a segment touching neither foot, or one spanning the whole body, is given the linear
  stretch profile v^b(sigma) = (sigma / S) d Delta-lambda / dt (the paper is silent;
  docs/model.md),
* the foot segments pick mu_low or mu_high by the robot's friction rule and the c_min
  correction; other segments use mu_high (body silicone).

The result reduces to two numbers per shape: the damping c = sum mu_i l_i (g/s) and the coupling
k = sum mu_i integral(v^b / dDelta-lambda/dt) (g/s), so F_x = -c xi - k dDelta-lambda/dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import RobotParams
from .roots import bracketed_root
from .shape import ShapeModel

GRID = 48  # samples of f per shape before critical points are inserted


@dataclass(frozen=True)
class Contacts:
    """Contact crossings of N shapes, flat: `roots` sorted by (owner, abscissa, cm), with
    `start[n]:start[n+1]` the crossings of shape n."""

    s_end: np.ndarray  # (N,) S = sigma_min + Delta-lambda
    roots: np.ndarray
    owner: np.ndarray
    start: np.ndarray  # (N + 1,)

    @property
    def cross(self) -> list[np.ndarray]:
        return [self.roots[a:b] for a, b in zip(self.start[:-1], self.start[1:], strict=True)]

    def segments(self, n: int) -> list[tuple[float, float]]:
        c = self.cross[n]
        pts = np.concatenate([[0.0], c, [self.s_end[n]]])
        return [(float(pts[i]), float(pts[i + 1])) for i in range(0, pts.size, 2)]


def find_contacts(shape: ShapeModel, a_left, a_right, delta, f_gnd_cm: float) -> Contacts:
    al, ar, d = (np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in
                 np.broadcast_arrays(a_left, a_right, delta))
    n = al.size
    sm = shape.params.sigma_min_cm
    s_end = sm + d
    frac = np.linspace(0.0, 1.0, GRID + 1)
    sig = s_end[:, None] * frac[None, :]
    # bump ends are natural sample points (slope kinks there)
    sig = np.concatenate([sig, np.minimum(d, s_end)[:, None], np.minimum(sm, s_end)[:, None]],
                         axis=1)
    sig.sort(axis=1)
    cols = sig.shape[1]
    owner = np.repeat(np.arange(n), cols)
    flat = sig.ravel()

    def slope_at(x, idx):
        o = owner_c[idx]
        return shape.slope(x, al[o], ar[o], d[o])

    # critical points: sign changes of f' between neighbouring samples (interior of [0, S])
    inner = np.clip(flat, 0.0, np.repeat(s_end, cols))
    sl = shape.slope(inner, al[owner], ar[owner], d[owner]).reshape(n, cols)
    sl = np.where(np.isfinite(sl), sl, np.sign(sl) * 1e300)
    lo_i, lo_j = np.nonzero((np.sign(sl[:, :-1]) * np.sign(sl[:, 1:]) < 0)
                            & (sig[:, 1:] > sig[:, :-1]))
    extra_owner = lo_i
    if lo_i.size:
        a, b = sig[lo_i, lo_j], sig[lo_i, lo_j + 1]
        fa, fb = sl[lo_i, lo_j], sl[lo_i, lo_j + 1]
        flip = fa > 0  # the root finder wants f(lo) <= 0 <= f(hi)
        owner_c = lo_i

        def g(x, idx):
            v = slope_at(x, idx)
            return np.where(flip[idx], -v, v)

        crit = bracketed_root(g, a, b, np.where(flip, -fa, fa), np.where(flip, -fb, fb),
                              xtol=1e-13)
        pts = np.concatenate([flat, crit])
        own = np.concatenate([owner, extra_owner])
    else:
        pts, own = flat, owner
    order = np.lexsort((pts, own))
    pts, own = pts[order], own[order]
    h = shape.height(pts, al[own], ar[own], d[own]) - f_gnd_cm
    above = h > 0
    same = own[1:] == own[:-1]
    change = same & (above[1:] != above[:-1])
    k = np.flatnonzero(change)
    cross_own = own[k]
    if k.size:
        a, b, ha, hb = pts[k], pts[k + 1], h[k], h[k + 1]
        rising = ha <= 0  # from contact (h <= 0) to lifted

        def hfun(x, idx):
            o = cross_own[idx]
            v = shape.height(x, al[o], ar[o], d[o]) - f_gnd_cm
            return np.where(rising[idx], v, -v)

        # crossing where h changes sign; for a falling edge solve -h
        fa = np.where(rising, ha, -ha)
        fb = np.where(rising, hb, -hb)
        # h(a) may be exactly 0 at a contact end (f_GND = 0 at a foot): then a is the root
        roots = bracketed_root(hfun, a, b, np.minimum(fa, 0.0), np.maximum(fb, 0.0),
                               xtol=1e-13)
        roots = np.where(fa == 0, a, roots)
    else:
        roots = np.empty(0)
    # crossings come sorted by owner (lexsort above), and by abscissa within an owner
    start = np.searchsorted(cross_own, np.arange(n + 1))
    return Contacts(s_end, roots, cross_own, start)


@dataclass(frozen=True)
class Friction:
    """Friction of N shapes. Lengths in cm, mu in g/(cm s), c and k in g/s."""

    damping_g_per_s: np.ndarray
    coupling_g_per_s: np.ndarray
    left_len_cm: np.ndarray
    right_len_cm: np.ndarray
    left_low: np.ndarray  # bool: the left foot slides on its low-friction element
    right_low: np.ndarray
    n_segments: np.ndarray
    left_clamped: np.ndarray  # bool: the left contact was lengthened to c_min
    right_clamped: np.ndarray
    #: crossings left of the right bump's start (Delta-lambda) and of the left bump's end
    #: (sigma_min): a crossing passing a bump end moves non-smoothly with A
    n_below_ends: np.ndarray

    @property
    def signature(self) -> np.ndarray:
        """An integer that changes exactly where c(A), k(A) stop being smooth: a foot's
        friction branch, its c_min clamp, the number of contact segments, or a contact end
        passing a bump end."""
        return (self.n_segments * 16 + 8 * self.left_low + 4 * self.right_low
                + 2 * self.left_clamped + self.right_clamped + 256 * self.n_below_ends)

    @property
    def quasi_static_ratio(self) -> np.ndarray:
        """K = k / c: with inertia neglected, xi = -K dDelta-lambda/dt."""
        return self.coupling_g_per_s / self.damping_g_per_s


def friction(params: RobotParams, shape: ShapeModel, a_left, a_right, delta) -> Friction:
    al, ar, d = (np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in
                 np.broadcast_arrays(a_left, a_right, delta))
    con = find_contacts(shape, al, ar, d, params.f_gnd_cm)
    n = al.size
    s_end = con.s_end
    mu_hi, mu_lo, cmin = params.mu_high_g_per_cm_s, params.mu_low_g_per_cm_s, params.c_min_cm
    x, own, start = con.roots, con.owner, con.start
    m = np.diff(start)
    has = m > 0
    first = np.where(has, x[np.minimum(start[:-1], max(x.size - 1, 0))] if x.size else 0, np.nan)
    last = np.where(has, x[np.maximum(start[1:] - 1, 0)] if x.size else 0, np.nan)
    # interior segments (c1, c2), (c3, c4), ... between the foot segments: by crossing rank
    rank = np.arange(x.size) - start[own]
    m_own = m[own]
    opens = (rank % 2 == 1) & (rank <= m_own - 3)
    closes = (rank % 2 == 0) & (rank >= 2) & (rank <= m_own - 2)
    sign = closes.astype(float) - opens.astype(float)
    int_len = np.bincount(own, sign * x, minlength=n)
    int_mom = np.bincount(own, sign * x * x, minlength=n) / (2.0 * s_end)
    spanning = m == 0
    raw_l = np.where(spanning, s_end, first)
    raw_r = np.where(spanning, 0.0, s_end - last)
    if params.friction_rule == "contact-length":
        low_l = (raw_l < cmin) & ~spanning
        low_r = (raw_r < cmin) & ~spanning
    else:  # tangent-angle: the foot's tangent angle against the DFM's critical angle
        psi_star = np.deg2rad(params.dfm_critical_angle_deg)
        zero = np.zeros(n)
        psi_l = np.arctan(np.abs(shape.slope(zero, al, ar, d)))
        psi_r = np.arctan(np.abs(shape.slope(s_end, al, ar, d)))
        low_l = (psi_l > psi_star) & ~spanning
        low_r = (psi_r > psi_star) & ~spanning
    len_l = np.where(spanning, s_end, np.maximum(raw_l, cmin))
    len_r = np.where(spanning, 0.0, np.maximum(raw_r, cmin))
    mu_l = np.where(low_l, mu_lo, mu_hi)
    mu_r = np.where(low_r, mu_lo, mu_hi)
    c = mu_l * len_l + mu_r * len_r + mu_hi * int_len
    k = mu_r * len_r + mu_hi * int_mom + np.where(spanning, mu_hi * 0.5 * s_end, 0.0)
    below = np.bincount(own, (x < d[own]) + 64.0 * (x < params.sigma_min_cm),
                        minlength=n).astype(np.int64)
    return Friction(c, k, len_l, len_r, low_l, low_r, m,
                    (raw_l < cmin) & ~spanning, (raw_r < cmin) & ~spanning, below)
