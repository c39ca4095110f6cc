"""Tanh-sinh (double-exponential) quadrature on [0, 1], with both node complements exact.

The shape integrands have algebraic endpoint singularities (the beta bump's slope behaves like
x**(alpha-2) and (1-x)**(beta-2), unbounded when an exponent is below 2). Tanh-sinh converges
exponentially for such integrands, and a fixed rule is vectorised over many shapes at once.
Nodes are returned as the distance fraction from each end of the interval, each computed without
cancellation, so integrands can form their singular factors from the small distance directly.

Also the embedded Gauss-Legendre rule in a smoothstep variable that the locomotion solvers use
on each smooth piece of a gait leg (`embedded_gauss_legendre`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np
from numpy.polynomial import legendre


@dataclass(frozen=True)
class UnitRule:
    """A quadrature rule on [0, 1]: sum(weight * g(x)), x = from_left = 1 - from_right."""

    from_left: np.ndarray
    from_right: np.ndarray
    weight: np.ndarray
    step: float


@lru_cache(maxsize=8)
def tanh_sinh(step: float = 1.0 / 12.0, tiny: float = 1e-290) -> UnitRule:
    """The tanh-sinh rule with step `step`, truncated where a node comes within `tiny` of an end.

    x(t) = 1 / (1 + exp(-2 u)), u = pi/2 sinh(t): from_left = 1/(1+exp(-2u)),
    from_right = 1/(1+exp(2u)), dx/dt = pi/2 cosh(t) / (2 cosh(u)**2).
    """
    t_max = np.arcsinh(np.log(1.0 / tiny) / np.pi)  # where exp(-2u) ~ tiny
    k = np.arange(-int(np.ceil(t_max / step)), int(np.ceil(t_max / step)) + 1)
    t = k * step
    u = 0.5 * np.pi * np.sinh(t)
    with np.errstate(over="ignore"):  # exp overflows to inf at the far ends: node dropped
        from_left = 1.0 / (1.0 + np.exp(-2.0 * u))
        from_right = 1.0 / (1.0 + np.exp(2.0 * u))
        weight = step * 0.5 * np.pi * np.cosh(t) / (2.0 * np.cosh(u) ** 2)
    keep = (from_left > tiny) & (from_right > tiny)
    left, right, w = (np.ascontiguousarray(a[keep]) for a in (from_left, from_right, weight))
    for arr in (left, right, w):
        arr.setflags(write=False)
    return UnitRule(left, right, w, step=step)


def smoothstep(tau):
    """tau^2 (3 - 2 tau): maps [0, 1] onto itself with zero slope at both ends (which makes
    the square-root behaviour of contact lengths at a lift-off switch smooth in tau)."""
    return tau * tau * (3.0 - 2.0 * tau)


def smoothstep_slope(tau):
    return 6.0 * tau * (1.0 - tau)


@cache
def embedded_gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Legendre with n and n // 2 nodes on [0, 1] in tau, weights times the smoothstep
    slope, sorted by tau (in order along a piece, for contact tracking), and which nodes
    belong to the n-node rule."""
    x, w = legendre.leggauss(n)
    xh, wh = legendre.leggauss(n // 2)
    tau = 0.5 * (np.concatenate([x, xh]) + 1.0)
    wt = 0.5 * np.concatenate([w, wh]) * smoothstep_slope(tau)
    is_fine = np.arange(tau.size) < n
    order = np.argsort(tau, kind="stable")
    return tau[order], wt[order], is_fine[order]
