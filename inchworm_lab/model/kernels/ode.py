"""The viscous law's dynamic right-hand side on one smooth piece (model/friction/viscous.py):
(X_com, Omega)' from the Chebyshev series of c, q and g in the piece's smoothstep time."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .rosenbrock import rodas4


@njit(cache=True)
def _smoothstep_inverse(u):
    """tau in [0, 1] with tau^2 (3 - 2 tau) = u (the middle root of the cubic)."""
    return 0.5 - math.sin(math.asin(1.0 - 2.0 * u) / 3.0)


@njit(cache=True)
def clenshaw(z, coef):
    """The columns of coef (Chebyshev coefficients, (n, columns)) summed at z in [-1, 1]."""
    z2 = 2.0 * z
    n, cols = coef.shape
    out = np.empty(cols)
    for j in range(cols):
        b1 = 0.0
        b2 = 0.0
        for i in range(n - 1, 0, -1):
            b1, b2 = z2 * b1 - b2 + coef[i, j], b1
        out[j] = z * b1 - b2 + coef[0, j]
    return out


@njit(cache=True)
def piece_series(t, t0, dur, coef):
    """The columns of coef (Chebyshev coefficients in tau) at time t, t = t0 + dur
    smoothstep(tau)."""
    u = min(max((t - t0) / dur, 0.0), 1.0)
    return clenshaw(2.0 * _smoothstep_inverse(u) - 1.0, coef)


@njit(cache=True)
def second_order(y, accel, d_accel, with_jac):
    """(X_com, Omega)' = (Omega, accel) and, with_jac, its Jacobian (d_accel = d accel /
    d Omega): the body-frame state's right-hand side under either friction law, in
    rosenbrock.rodas4's form."""
    out = np.empty(2)
    out[0] = y[1]
    out[1] = accel
    jac = np.zeros((2, 2))
    if with_jac:
        jac[0, 1] = 1.0
        jac[1, 1] = d_accel
    return out, jac


@njit(cache=True)
def piece_fj(t, y, with_jac, t0, dur, coef, m):
    """(X_com, Omega)' = (Omega, (-c (Omega - g) - q) / m) on one smooth piece and, with_jac,
    its Jacobian."""
    c, q, g = piece_series(t, t0, dur, coef)
    return second_order(y, (-c * (y[1] - g) - q) / m, -c / m, with_jac)


@njit(cache=True)
def piece_rhs(t, y, t0, dur, coef, m):
    return piece_fj(t, y, False, t0, dur, coef, m)[0]


@njit(cache=True)
def piece_jac(t, y, t0, dur, coef, m):
    return piece_fj(t, y, True, t0, dur, coef, m)[1]


@njit(cache=True)
def piece_solve(y0, t_eval, args, rtol, atol, max_steps):
    """rodas4 on piece_fj (args: its own after with_jac)."""
    return rodas4(piece_fj, y0, t_eval, args, rtol, atol, max_steps)
