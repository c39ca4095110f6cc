"""Chebyshev charts and the two-chart surrogates (surrogate.py) at one point inside compiled
loops, their feasibility test, and small batches (`SUR` names a shape surrogate's outputs)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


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


class ShapePoint(NamedTuple):
    """Where surrogate_point puts a shape surrogate's outputs (m = 2: Delta-lambda, CoM_x):
    the values, then d/dA_L, then d/dA_R."""

    delta_lambda: int
    com: int
    dl_dal: int
    com_dal: int
    dl_dar: int
    com_dar: int


SUR = ShapePoint(*range(len(ShapePoint._fields)))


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


class ChartWork(NamedTuple):
    """The rows of chart_point's work array."""

    tx: int     # T_j at x, and their derivatives
    dtx: int
    ty: int     # T_j at y, and their derivatives
    dty: int
    acc: int    # the x-contracted accumulators, and of the derivative
    dacc: int


CW = ChartWork(*range(len(ChartWork._fields)))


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
    _cheb((x - 0.5 * (x0 + x1)) / hx, n, w, CW.tx, CW.dtx)
    _cheb((y - 0.5 * (y0 + y1)) / hy, n, w, CW.ty, CW.dty)
    for o in range(n_out):
        # contract x first into n + 1 independent accumulators (no serial add chain)
        for j in range(n + 1):
            w[CW.acc, j] = 0.0
            w[CW.dacc, j] = 0.0
        for i in range(n + 1):
            ti = w[CW.tx, i]
            for j in range(n + 1):
                w[CW.acc, j] += ti * coef[p, o, i, j]
        v = 0.0
        for j in range(n + 1):
            v += w[CW.acc, j] * w[CW.ty, j]
        out[o] = v
        if not deriv:
            continue
        for i in range(n + 1):
            ti = w[CW.dtx, i]
            for j in range(n + 1):
                w[CW.dacc, j] += ti * coef[p, o, i, j]
        vx = 0.0
        vy = 0.0
        for j in range(n + 1):
            vx += w[CW.dacc, j] * w[CW.ty, j]
            vy += w[CW.acc, j] * w[CW.dty, j]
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
