"""The SMA coils' response to a duty held over each step (model/sma.py), one compiled loop per
coil: the first-order lag (`SmaModel`) and the thermal model with hysteresis (`ThermalSma`).

Both updates are the exact solution over a step whose duty is constant (the board changes its
duty once per millisecond), so the response on the board's millisecond grid has no stepping
error, only rounding; identification (studies/identify) evaluates them thousands of times per
fit, which in a Python loop cost 70 ms per minute of session and here well under 1 ms.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def lag_response(duty, dt_s, a_sat, d_sat, tau_heat_s, tau_cool_s, a0, out):
    """A of one lag coil from a0 under duty[i] (0..1) held for dt_s: out[0] = a0, out[i + 1]
    after row i (out has duty.size + 1 entries); the arithmetic of sma.respond's lag."""
    heat = math.exp(-dt_s / tau_heat_s)
    cool = math.exp(-dt_s / tau_cool_s)
    norm = 1.0 - math.exp(-1.0 / d_sat)
    a = a0
    out[0] = a
    for i in range(duty.size):
        tgt = a_sat * (1.0 - math.exp(-duty[i] / d_sat)) / norm
        a = tgt + (a - tgt) * (heat if tgt > a else cool)
        out[i + 1] = a
    return a


@njit(cache=True)
def thermal_response(duty, dt_s, gain, tau_s, power, heat_start, heat_finish, cool_start,
                     cool_finish, theta0, frac0, out):
    """A = gain * frac of one thermal coil from (theta0, frac0) under duty[i] (0..1) held for
    dt_s: out[0] at the start, out[i + 1] after row i; returns (theta, frac) at the end.

    theta' = (duty^power - theta) / tau_s, solved exactly over the step (theta moves
    monotonically towards duty^power); the fraction is the play operator between the heating
    branch H(theta) = clip((theta - heat_start) / (heat_finish - heat_start)) and the cooling
    branch C(theta) = clip((theta - cool_finish) / (cool_start - cool_finish)), H <= C:
    frac = min(max(frac, H(theta)), C(theta)). For a monotone theta over a step that is the
    operator's exact value at the step's end (it depends on the end point only)."""
    decay = math.exp(-dt_s / tau_s)
    wh = heat_finish - heat_start
    wc = cool_start - cool_finish
    th = theta0
    f = frac0
    out[0] = gain * f
    for i in range(duty.size):
        u = duty[i]
        tgt = u ** power if u > 0.0 else 0.0
        th = tgt + (th - tgt) * decay
        hb = min(max((th - heat_start) / wh, 0.0), 1.0)
        cb = min(max((th - cool_finish) / wc, 0.0), 1.0)
        f = min(max(f, hb), cb)
        out[i + 1] = gain * f
    return th, f
