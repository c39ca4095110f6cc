"""The Coulomb-type law's kernels (model/friction/coulomb.py): the normal loads of the contact
segments, the quasi-static ratio K_C and its class, the regularised force, and its points and
right-hand side along gait legs (`CO`, `COULOMB_LEG` name the columns)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .chebyshev import SUR, surrogate_point, surrogate_work
from .contacts import MAX_CROSS
from .friction import FR, N_ROW, friction_one
from .ode import clenshaw, second_order
from .rosenbrock import rodas4
from .shape import CONSTS


class CoulombRow(NamedTuple):
    """The columns of coulomb_many: capacities (mu_c times the share of the weight) of the
    left foot, the right foot and the interior contact, the total contact length (cm), the
    quasi-static ratio K_C (the capacity-weighted median of the contact's velocity fractions),
    its class (0: the left foot holds, 2: the right foot holds, 1: a point inside the body
    holds, or a tie) and the number of segments."""

    w_left: int
    w_right: int
    w_inside: int
    length: int
    ratio: int
    holds: int
    n_seg: int


CO = CoulombRow(*range(len(CoulombRow._fields)))
N_CO = len(CO)


@njit(cache=True)
def coulomb_loads(d, com, k, buf, fr, lo, hi, load):
    """The contact segments of a shape whose crossings are in buf and friction row in fr
    (the feet at their c_min-corrected lengths) into lo, hi, and each one's share of the
    weight into load: the rigid-body (linear) pressure profile over the contact whose
    resultant passes through the centre of mass `com`; a negative share (the CoM beyond
    the contact's kern) is cut to 0 and the rest renormalised. Returns the number of
    segments; the feet are the first (left) and the last (right) unless the body lies flat
    (one segment)."""
    m = int(fr[FR.n_cross])
    s_end = k[CONSTS.sigma_min] + d
    n = 0
    if m == 0:
        lo[0], hi[0] = 0.0, s_end
        load[0] = 1.0
        return 1
    lo[0], hi[0] = 0.0, fr[FR.len_left]
    n = 1
    for r in range(1, m - 2, 2):
        lo[n], hi[n] = buf[r], buf[r + 1]
        n += 1
    lo[n], hi[n] = s_end - fr[FR.len_right], s_end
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
    s_end = k[CONSTS.sigma_min] + d
    mu_hi = k[CONSTS.mu_high]
    out[CO.length] = 0.0
    for j in range(n):
        out[CO.length] += seg[1, j] - seg[0, j]
    out[CO.n_seg] = n
    if n == 1:  # the body lies flat: uniform over s in [0, 1]
        out[CO.w_left] = out[CO.w_right] = 0.0
        out[CO.w_inside] = mu_hi
        out[CO.ratio] = 0.5
        out[CO.holds] = 1.0
        return
    w_l = (k[CONSTS.mu_low] if fr[FR.low_left] != 0.0 else mu_hi) * seg[2, 0]
    w_r = (k[CONSTS.mu_low] if fr[FR.low_right] != 0.0 else mu_hi) * seg[2, n - 1]
    w_i = 0.0
    for j in range(1, n - 1):
        w_i += mu_hi * seg[2, j]
    total = w_l + w_r + w_i
    half = 0.5 * total
    out[CO.w_left] = w_l
    out[CO.w_right] = w_r
    out[CO.w_inside] = w_i
    if w_i == 0.0 and abs(w_l - w_r) <= 1e-12 * total:
        # a tie (a symmetric shape): every xi in [-q, 0] balances; take the symmetric one
        out[CO.ratio] = 0.5
        out[CO.holds] = 1.0
        return
    if w_l >= half:
        out[CO.ratio] = 0.0
        out[CO.holds] = 0.0
        return
    cum = w_l
    for j in range(1, n - 1):
        w = mu_hi * seg[2, j]
        if cum + w >= half:
            frac = (half - cum) / w
            out[CO.ratio] = (seg[0, j] + frac * (seg[1, j] - seg[0, j])) / s_end
            out[CO.holds] = 1.0
            return
        cum += w
    out[CO.ratio] = 1.0
    out[CO.holds] = 2.0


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


class CoulombState(NamedTuple):
    """The columns of a shape's Coulomb state (coulomb_leg_state): all the regularised force
    depends on besides Omega, at one time of a leg: the number of contact segments, the feet's
    capacities, q = dDelta-lambda/dt and the CoM's body-frame rate (cm/s), then per inner
    segment (uniform capacity; the whole body where it lies flat) its capacity and its start
    and end as fractions of the arclength, from column `inner` on."""

    n_seg: int
    w_left: int
    w_right: int
    q: int
    com_rate: int
    inner: int


CS = CoulombState(*range(len(CoulombState._fields)))
#: inner segments a piece's interpolated state holds (more: the piece is solved exactly)
INNER_CAP = 4
#: the columns of an interpolated state (coulomb_states)
N_CS = CS.inner + 3 * INNER_CAP


@njit(cache=True)
def _fill_state(co, seg, s_end, k, q, com_rate, st):
    """A shape's state (CS) from coulomb_one's row and segments; returns its inner
    segments' count (all of them: st must hold CS.inner + 3 MAX_CROSS columns, or the count
    is the caller's to check against its size)."""
    n = int(co[CO.n_seg])
    st[CS.n_seg] = n
    st[CS.w_left] = co[CO.w_left]
    st[CS.w_right] = co[CO.w_right]
    st[CS.q] = q
    st[CS.com_rate] = com_rate
    first, last = (0, 1) if n == 1 else (1, n - 1)
    room = (st.size - CS.inner) // 3
    for j in range(first, last):
        i = j - first
        if i < room:
            st[CS.inner + 3 * i] = k[CONSTS.mu_high] * seg[2, j]
            st[CS.inner + 3 * i + 1] = seg[0, j] / s_end
            st[CS.inner + 3 * i + 2] = seg[1, j] / s_end
    return last - first


@njit(cache=True)
def state_force(st, n_inner, omega, eps, weight):
    """The regularised Coulomb force (dyn) on a body of weight `weight` (dyn) in state st
    (CS) moving at Omega: sign(v) smoothed to tanh(v / eps), the left foot moving at
    xi = Omega - the CoM's rate, the right foot at xi + q, the inner segments (uniform
    capacity, linear velocity) integrated in closed form. Also its derivative in Omega."""
    xi = omega - st[CS.com_rate]
    q = st[CS.q]
    tl = math.tanh(xi / eps)
    tr = math.tanh((xi + q) / eps)
    f = st[CS.w_left] * tl + st[CS.w_right] * tr
    df = (st[CS.w_left] * (1.0 - tl * tl) + st[CS.w_right] * (1.0 - tr * tr)) / eps
    for j in range(n_inner):
        w = st[CS.inner + 3 * j]
        va = xi + st[CS.inner + 3 * j + 1] * q
        vb = xi + st[CS.inner + 3 * j + 2] * q
        if abs(vb - va) > 1e-6 * eps:
            f += w * eps * (_logcosh(vb / eps) - _logcosh(va / eps)) / (vb - va)
            df += w * (math.tanh(vb / eps) - math.tanh(va / eps)) / (vb - va)
        else:
            th = math.tanh(0.5 * (va + vb) / eps)
            f += w * th
            df += w * (1.0 - th * th) / eps
    return -weight * f, -weight * df


class CoulombLegPoint(NamedTuple):
    """The columns of coulomb_leg_points."""

    ratio: int         # K_C
    holds: int         # its class (CoulombRow.holds)
    delta_lambda: int  # Delta-lambda (cm)
    grad_dl: int       # grad Delta-lambda . dA
    imbalance: int     # the capacity imbalance, right minus left foot


COULOMB_LEG = CoulombLegPoint(*range(len(CoulombLegPoint._fields)))


@njit(cache=True)
def coulomb_leg_points(S, k, a0, da, owner, s):
    """At fraction s[i] of leg owner[i]: (N, 5) rows of the Coulomb quasi-static ratio K_C,
    its class (coulomb_one), Delta-lambda, grad Delta-lambda . da and the capacity imbalance
    right minus left foot (k: coulomb consts)."""
    n = s.size
    out = np.empty((n, len(COULOMB_LEG)))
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
        coulomb_one(al, ar, sur[SUR.delta_lambda], sur[SUR.com], k, buf, fr, seg, co)
        out[i, COULOMB_LEG.ratio] = co[CO.ratio]
        out[i, COULOMB_LEG.holds] = co[CO.holds]
        out[i, COULOMB_LEG.delta_lambda] = sur[SUR.delta_lambda]
        out[i, COULOMB_LEG.grad_dl] = sur[SUR.dl_dal] * da[o, 0] + sur[SUR.dl_dar] * da[o, 1]
        out[i, COULOMB_LEG.imbalance] = co[CO.w_right] - co[CO.w_left]
    return out


@njit(cache=True)
def coulomb_leg_state(t, a0l, a0r, vl, vr, S, k, st):
    """The state (CS, into st) at time t of a piece of a leg that starts at A = (a0l, a0r) at
    t = 0 and moves at dA/dt = (vl, vr); returns its inner segments' count."""
    w = surrogate_work(S)
    sur = np.empty(6)
    buf = np.empty(MAX_CROSS)
    fr = np.empty(N_ROW)
    co = np.empty(N_CO)
    seg = np.empty((3, MAX_CROSS))
    al = max(a0l + t * vl, 0.0)
    ar = max(a0r + t * vr, 0.0)
    surrogate_point(S, al, ar, True, 2, sur, w)
    coulomb_one(al, ar, sur[SUR.delta_lambda], sur[SUR.com], k, buf, fr, seg, co)
    return _fill_state(co, seg, k[CONSTS.sigma_min] + sur[SUR.delta_lambda], k,
                       sur[SUR.dl_dal] * vl + sur[SUR.dl_dar] * vr,
                       sur[SUR.com_dal] * vl + sur[SUR.com_dar] * vr, st)


@njit(cache=True)
def _coulomb_leg_force(t, omega, a0l, a0r, vl, vr, S, k, eps, weight):
    st = np.empty(CS.inner + 3 * MAX_CROSS)
    n_inner = coulomb_leg_state(t, a0l, a0r, vl, vr, S, k, st)
    return state_force(st, n_inner, omega, eps, weight)


@njit(cache=True)
def coulomb_leg_fj(t, y, with_jac, a0l, a0r, vl, vr, S, k, eps, m, weight):
    """(X_com, Omega)' under regularised Coulomb friction at time t of a piece of a leg that
    starts at A = (a0l, a0r) at t = 0 and moves at dA/dt = (vl, vr), and with_jac its
    Jacobian (rosenbrock.rodas4's form)."""
    f, df = _coulomb_leg_force(t, y[1], a0l, a0r, vl, vr, S, k, eps, weight)
    return second_order(y, f / m, df / m, with_jac)


@njit(cache=True)
def coulomb_leg_rhs(t, y, a0l, a0r, vl, vr, S, k, eps, m, weight):
    return coulomb_leg_fj(t, y, False, a0l, a0r, vl, vr, S, k, eps, m, weight)[0]


@njit(cache=True)
def coulomb_leg_jac(t, y, a0l, a0r, vl, vr, S, k, eps, m, weight):
    return coulomb_leg_fj(t, y, True, a0l, a0r, vl, vr, S, k, eps, m, weight)[1]


@njit(cache=True)
def coulomb_states(S, k, a0, v, owner, t):
    """The states (N_CS columns; INNER_CAP inner segments at most, n_seg -1 where a shape
    has more) at times t[i] of pieces owner[i], each from A = a0[o] at t = 0 moving at
    v[o]: what a piece's interpolated force (coulomb_piece_rhs) is fitted to."""
    out = np.zeros((t.size, N_CS))
    full = np.empty(CS.inner + 3 * MAX_CROSS)
    for i in range(t.size):
        o = owner[i]
        n_inner = coulomb_leg_state(t[i], a0[o, 0], a0[o, 1], v[o, 0], v[o, 1], S, k, full)
        if n_inner > INNER_CAP:
            out[i, CS.n_seg] = -1.0
            continue
        out[i, :CS.inner + 3 * n_inner] = full[:CS.inner + 3 * n_inner]
    return out


@njit(cache=True)
def coulomb_piece_fj(t, y, with_jac, dur, coef, n_inner, eps, m, weight):
    """(X_com, Omega)' (and with_jac its Jacobian) on one piece whose state is a Chebyshev
    series in its time (the columns of coef: CS; t = dur (z + 1) / 2; coulomb_states at the
    nodes)."""
    z = 2.0 * min(max(t / dur, 0.0), 1.0) - 1.0
    f, df = state_force(clenshaw(z, coef), n_inner, y[1], eps, weight)
    return second_order(y, f / m, df / m, with_jac)


@njit(cache=True)
def coulomb_piece_rhs(t, y, dur, coef, n_inner, eps, m, weight):
    return coulomb_piece_fj(t, y, False, dur, coef, n_inner, eps, m, weight)[0]


@njit(cache=True)
def coulomb_piece_jac(t, y, dur, coef, n_inner, eps, m, weight):
    return coulomb_piece_fj(t, y, True, dur, coef, n_inner, eps, m, weight)[1]


@njit(cache=True)
def coulomb_leg_solve(y0, t_eval, args, rtol, atol, max_steps):
    """rodas4 on coulomb_leg_fj (args: its own after with_jac)."""
    return rodas4(coulomb_leg_fj, y0, t_eval, args, rtol, atol, max_steps)


@njit(cache=True)
def coulomb_piece_solve(y0, t_eval, args, rtol, atol, max_steps):
    """rodas4 on coulomb_piece_fj (args: its own after with_jac)."""
    return rodas4(coulomb_piece_fj, y0, t_eval, args, rtol, atol, max_steps)
