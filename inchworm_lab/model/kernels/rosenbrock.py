"""A compiled stiff integrator for the dynamic model's smooth pieces: RODAS4, the stiffly
accurate L-stable Rosenbrock method of order 4 with an embedded order-3 error estimate
(Hairer & Wanner, Solving ODEs II, 2nd ed. 1996, §IV.7: the coefficients of their RODAS code).

Why compiled: scipy's LSODA (odeint) calls a compiled right-hand side through Python, ~5 µs a
call; where the right-hand side itself costs well under a microsecond (a piece's forces as
Chebyshev series, friction/coulomb.py), the steps, the stages and the small solves run in one
compiled loop here instead.

The method, for y' = f(t, y) with J = df/dy and f_t = df/dt (a forward difference over
√ε·max(|t|, span), as RODAS does): per step h, with G = I/(hγ) − J (γ = 1/4),

    G k_i = f(t + α_i h, y + Σ_j a_ij k_j) + Σ_j (c_ij / h) k_j + γ_i h f_t,   i = 1..6,
    y_new = y + Σ m_i k_i,  the local error estimate k_6 (order 3 against 4),

accepted when the RMS over the components of k_6 / (atol + rtol max(|y|, |y_new|)) is at most
1; the next step h · min(6, max(0.2, 0.9 err^(-1/4))), no growth right after a rejection and a
tenth after two. The output is at the requested times exactly (steps are cut to land on
them). The status says why it stopped (RODAS); the caller falls back to scipy on any but ok.

rodas4 takes the right-hand side as one compiled function fj(t, y, with_jac, *args) returning
(f, J) (J only where with_jac). It is not cached itself (numba's cache cannot key a signature
that holds a function across processes): each kernel file wraps it for its own right-hand side
in a cached function (coulomb.py, ode.py) into which it is inlined (numba 0.6x will not cache
a caller that calls a function argument at more than one place unless it is inlined).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class RodasStatus(NamedTuple):
    ok: int
    too_many_steps: int
    step_too_small: int


RODAS = RodasStatus(0, 1, 2)

_GAMMA = 0.25
#: the stage times α_i and the γ_i = Σ_j γ_ij of the f_t term
_ALPHA = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
_GAMMAS = np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0])
#: a_ij and c_ij, strictly lower triangular (row i: stage i)
_A = np.zeros((6, 6))
_C = np.zeros((6, 6))
_A[1, 0] = 1.544
_A[2, :2] = (0.9466785280815826, 0.2557011698983284)
_A[3, :3] = (3.314825187068521, 2.896124015972201, 0.9986419139977817)
_A[4, :4] = (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895)
_A[5, :5] = (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0)
_C[1, 0] = -5.6688
_C[2, :2] = (-2.430093356833875, -0.2063599157091915)
_C[3, :3] = (-0.1073529058151375, -9.594562251023355, -20.47028614809616)
_C[4, :4] = (7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616)
_C[5, :5] = (8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
             -6.058818238834054)
#: the solution's weights (stiffly accurate: the last stage's point plus k_6)
_M = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895,
               1.0, 1.0])
FAC_MIN, FAC_MAX, FAC_REJECT, FAC_SAFE = 0.2, 6.0, 0.1, 0.9


@njit(cache=True)
def _solve_small(g, b):
    """b := g⁻¹ b for a small dense g (Gaussian elimination with partial pivoting; g is
    overwritten). False where g is singular."""
    n = b.size
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(g[r, c]) > abs(g[p, c]):
                p = r
        if g[p, c] == 0.0:
            return False
        if p != c:
            for j in range(n):
                g[c, j], g[p, j] = g[p, j], g[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = g[r, c] / g[c, c]
            for j in range(c, n):
                g[r, j] -= f * g[c, j]
            b[r] -= f * b[c]
    for c in range(n - 1, -1, -1):
        s = b[c]
        for j in range(c + 1, n):
            s -= g[c, j] * b[j]
        b[c] = s / g[c, c]
    return True


@njit(inline="always")
def rodas4(fj, y0, t_eval, args, rtol, atol, max_steps, h0=0.0):
    """The states at t_eval (increasing) of y' = f(t, y) from y0 at t_eval[0], where
    fj(t, y, with_jac, *args) = (f, df/dy if with_jac), compiled, returning new arrays; the
    first step h0 (0: a thousandth of the span; error control shrinks a step too long).
    Returns (states (len(t_eval), n), status (RODAS), accepted steps, rejected steps)."""
    n = y0.size
    out = np.full((t_eval.size, n), np.nan)
    y = y0.astype(np.float64).copy()
    out[0] = y
    t = t_eval[0]
    span = t_eval[-1] - t_eval[0]
    tiny = 1e-14 * max(abs(t_eval[-1]), span)
    h = h0 if h0 > 0.0 else span * 1e-3
    k = np.empty((6, n))
    g = np.empty((n, n))
    b = np.empty(n)
    ynew = np.empty(n)
    accepted = 0
    rejected = 0
    sqrt_eps = math.sqrt(2.220446049250313e-16)
    for i in range(1, t_eval.size):
        target = t_eval[i]
        while t < target:
            left = target - t
            if h >= 0.99 * left:   # land on the target
                h = left
            f0, jm = fj(t, y, True, *args)
            delta = sqrt_eps * max(abs(t), span)
            ft = (fj(t + delta, y, False, *args)[0] - f0) / delta
            reject_last = False
            while True:
                if accepted + rejected >= max_steps:
                    return out, RODAS.too_many_steps, accepted, rejected
                if h <= tiny or t + 0.1 * h == t:
                    return out, RODAS.step_too_small, accepted, rejected
                fac = 1.0 / (h * _GAMMA)
                ok = True
                for s in range(6):
                    if s == 0:
                        f = f0
                    else:
                        for j in range(n):
                            acc = y[j]
                            for q in range(s):
                                acc += _A[s, q] * k[q, j]
                            ynew[j] = acc
                        f = fj(t + _ALPHA[s] * h, ynew, False, *args)[0]
                    for j in range(n):
                        acc = f[j] + _GAMMAS[s] * h * ft[j]
                        for q in range(s):
                            acc += _C[s, q] / h * k[q, j]
                        b[j] = acc
                        for c in range(n):
                            g[j, c] = -jm[j, c]
                        g[j, j] += fac
                    if not _solve_small(g, b):
                        ok = False
                        break
                    k[s] = b
                err = math.inf
                if ok:
                    err = 0.0
                    for j in range(n):
                        acc = y[j]
                        for q in range(6):
                            acc += _M[q] * k[q, j]
                        ynew[j] = acc
                        err += (k[5, j] / (atol + rtol * max(abs(y[j]), abs(acc)))) ** 2
                    err = max(math.sqrt(err / n), 1e-10)
                if not math.isfinite(err):  # a singular or overflowing stage
                    rejected += 1
                    h *= FAC_REJECT
                    reject_last = True
                    continue
                grow = min(FAC_MAX, max(FAC_MIN, FAC_SAFE / err ** 0.25))
                if err <= 1.0:
                    accepted += 1
                    t = target if h == left else t + h
                    y[:] = ynew
                    h = h * min(grow, 1.0) if reject_last else h * grow
                    break
                rejected += 1
                h *= FAC_REJECT if reject_last else grow
                reject_last = True
        out[i] = y
    return out, RODAS.ok, accepted, rejected
