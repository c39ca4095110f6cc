"""The viscous law's dynamic right-hand side on one smooth piece (model/friction/viscous.py):
(X_com, Omega)' from the Chebyshev series of c, q and g in the piece's smoothstep time."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _smoothstep_inverse(u):
    """tau in [0, 1] with tau^2 (3 - 2 tau) = u (the middle root of the cubic)."""
    return 0.5 - math.sin(math.asin(1.0 - 2.0 * u) / 3.0)


@njit(cache=True)
def _piece_coeffs(t, t0, dur, coef):
    """c, q, g at time t from their Chebyshev coefficients in tau, t = t0 + dur smoothstep(tau)
    (coef: (n, 3)), by Clenshaw's recurrence."""
    u = min(max((t - t0) / dur, 0.0), 1.0)
    z = 2.0 * _smoothstep_inverse(u) - 1.0
    z2 = 2.0 * z
    out = np.empty(3)
    n = coef.shape[0]
    for j in range(3):
        b1 = 0.0
        b2 = 0.0
        for i in range(n - 1, 0, -1):
            b1, b2 = z2 * b1 - b2 + coef[i, j], b1
        out[j] = z * b1 - b2 + coef[0, j]
    return out


@njit(cache=True)
def piece_rhs(y, t, t0, dur, coef, m):
    """(X_com, Omega)' = (Omega, (-c (Omega - g) - q) / m) on one smooth piece."""
    c, q, g = _piece_coeffs(t, t0, dur, coef)
    out = np.empty(2)
    out[0] = y[1]
    out[1] = (-c * (y[1] - g) - q) / m
    return out


@njit(cache=True)
def piece_jac(y, t, t0, dur, coef, m):
    c = _piece_coeffs(t, t0, dur, coef)[0]
    out = np.zeros((2, 2))
    out[0, 1] = 1.0
    out[1, 1] = -c / m
    return out
