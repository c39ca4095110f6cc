"""Along gait legs (locomotion.py): the friction-switch search and the shape-space fields at
quadrature nodes (`LEG` names leg_fields' columns)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .chebyshev import SUR, surrogate_point, surrogate_work
from .contacts import MAX_CROSS, ab_point, ab_update
from .friction import FR, N_ROW, friction_one, friction_tracked
from .shape import CONSTS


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
        friction_tracked(al, ar, sur[SUR.delta_lambda], k, buf, track_m, buf, row)
    else:
        friction_one(al, ar, sur[SUR.delta_lambda], k, buf, row)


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
    ev[0] = row[FR.raw_left] - k[CONSTS.c_min]
    ev[1] = row[FR.raw_right] - k[CONSTS.c_min]
    ev[2] = row[FR.psi_left] - k[CONSTS.psi]
    ev[3] = row[FR.psi_right] - k[CONSTS.psi]
    ev[4] = row[FR.h_max]
    sm = k[CONSTS.sigma_min]
    s_end = sm + d
    first = s_end - row[FR.raw_right] if row[FR.n_cross] == 0 else row[FR.raw_left]
    last = s_end - row[FR.raw_right]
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
            scan_sig[j] = int(row[FR.signature])
            scan_m[j] = int(row[FR.n_cross])
            _events(row, sur[SUR.delta_lambda], k, scan_ev[j])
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
            e = -1 if st_ab[top] else _pick_event(ev_a, ev_b, m_lo, m_hi, k[CONSTS.rule])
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
                    xn = ab_point(a, b, fa, fb, slow)
                    # with the last probe's topology, track its crossings
                    _shape_at(S, k, a0l, a0r, dal, dar, xn, False, 1, sur, w, buf, row,
                              m_lo if tracked else -1)
                    tracked = e != 4 and int(row[FR.n_cross]) == m_lo
                    if e != 4 and int(row[FR.n_cross]) != m_lo:
                        ok = False  # the event is not continuous here: bisect at xn
                        x = xn
                        break
                    _events(row, sur[SUR.delta_lambda], k, ev)
                    fn = sgn * ev[e]
                    step = abs(xn - x)
                    x = xn
                    if fn == 0.0:
                        break
                    a, b, fa, fb, side, slow = ab_update(a, b, fa, fb, side, slow, xn, fn)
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
                pts_s[q + 1], pts_sig[q + 1] = sq, int(row[FR.signature])
                pts_m[q + 1] = int(row[FR.n_cross])
                _events(row, sur[SUR.delta_lambda], k, pts_ev[q + 1])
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


class LegField(NamedTuple):
    """The columns of leg_fields."""

    grad_dl: int       # grad Delta-lambda . da
    grad_com: int      # grad CoM_x . da
    damping: int       # c (g/s)
    coupling: int      # k (g/s)
    delta_lambda: int  # Delta-lambda (cm)
    com: int           # CoM_x (cm; NaN unless with_com)


LEG = LegField(*range(len(LegField._fields)))


@njit(cache=True)
def leg_fields(S, k, a0, da, owner, s, piece, with_com):
    """At fraction s[i] of leg owner[i] (a0 + s da): (N, 6) rows of grad Delta-lambda . da,
    grad CoM_x . da, damping c, coupling k, Delta-lambda and CoM_x (the CoM columns NaN
    unless with_com). Consecutive points of the same `piece` (a stretch of leg without
    friction switches, points in order along it) track the contact crossings of the previous
    point instead of searching for them afresh."""
    n = s.size
    out = np.empty((n, len(LEG)))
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
        m = int(row[FR.n_cross])
        out[i, LEG.grad_dl] = sur[SUR.dl_dal] * dal + sur[SUR.dl_dar] * dar
        out[i, LEG.grad_com] = sur[SUR.com_dal] * dal + sur[SUR.com_dar] * dar
        out[i, LEG.damping] = row[FR.damping]
        out[i, LEG.coupling] = row[FR.coupling]
        out[i, LEG.delta_lambda] = sur[SUR.delta_lambda]
        out[i, LEG.com] = sur[SUR.com]
    return out
