"""The warm Levenberg-Marquardt A(t) fit on the marker surrogate (shape_fit.py)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .chebyshev import surrogate_feasible, surrogate_point, surrogate_work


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
