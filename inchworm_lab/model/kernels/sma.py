"""The SMA coils' response to a duty held over each step (model/sma.py), one compiled loop per
coil: the first-order lag (`SmaModel`) and the thermal model with hysteresis (`ThermalSma`).

Both updates are the exact solution over a step whose duty is constant (the board changes its
duty once per millisecond), so the response on the board's millisecond grid has no stepping
error, only rounding, and a run of milliseconds at one duty may be one step (identification,
studies/identify, steps from one duty change or frame to the next: ten times fewer steps).
Identification evaluates them thousands of times per fit, which in a Python loop cost 70 ms
per minute of session and here about 1 ms.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def lag_response(duty, dt_s, a_sat, d_sat, tau_heat_s, tau_cool_s, a0, out):
    """A of one lag coil from a0 under duty[i] (0..1) held for dt_s[i]: out[0] = a0,
    out[i + 1] after step i (out has duty.size + 1 entries); the arithmetic of sma.respond's
    lag. Steps may differ in length (a run of equal duties as one step is exact)."""
    norm = 1.0 - math.exp(-1.0 / d_sat)
    heat = cool = 1.0
    last_dt = -1.0
    last_u = -1.0
    tgt = 0.0
    a = a0
    out[0] = a
    for i in range(duty.size):
        if dt_s[i] != last_dt:
            last_dt = dt_s[i]
            heat = math.exp(-last_dt / tau_heat_s)
            cool = math.exp(-last_dt / tau_cool_s)
        if duty[i] != last_u:
            last_u = duty[i]
            tgt = a_sat * (1.0 - math.exp(-last_u / d_sat)) / norm
        a = tgt + (a - tgt) * (heat if tgt > a else cool)
        out[i + 1] = a
    return a


@njit(cache=True)
def thermal_response(duty, dt_s, gain, tau_s, power, heat_start, heat_finish, cool_start,
                     cool_finish, theta0, frac0, out):
    """A = gain * frac of one thermal coil from (theta0, frac0) under duty[i] (0..1) held for
    dt_s[i]: out[0] at the start, out[i + 1] after step i; returns (theta, frac) at the end.

    theta' = (duty^power - theta) / tau_s, solved exactly over the step (theta moves
    monotonically towards duty^power); the fraction is the play operator between the heating
    branch H(theta) = clip((theta - heat_start) / (heat_finish - heat_start)) and the cooling
    branch C(theta) = clip((theta - cool_finish) / (cool_start - cool_finish)), H <= C:
    frac = min(max(frac, H(theta)), C(theta)). For a monotone theta over a step that is the
    operator's exact value at the step's end (it depends on the end point only), so steps of
    any length are exact."""
    return _thermal_play(duty, dt_s, gain, tau_s, power, heat_start, heat_finish, cool_start,
                         cool_finish, theta0, frac0, out, False)


@njit(cache=True)
def thermal_cosine_response(duty, dt_s, gain, tau_s, power, heat_start, heat_finish,
                            cool_start, cool_finish, theta0, frac0, out):
    """`thermal_response` with the branches of the cosine law (Liang and Rogers'; C^1 at the
    windows' ends): H(theta) = (1 - cos(pi h)) / 2 with h the linear branch's clip, C alike.
    The play operator between them is exact over a step as there (each branch is monotone in
    theta). Experiment/ilc.py's controller fits it beside the linear one: a wire whose
    transformation flattens near its ends is described by it with a gain near its own."""
    return _thermal_play(duty, dt_s, gain, tau_s, power, heat_start, heat_finish, cool_start,
                         cool_finish, theta0, frac0, out, True)


@njit(cache=True)
def _thermal_play(duty, dt_s, gain, tau_s, power, heat_start, heat_finish, cool_start,
                  cool_finish, theta0, frac0, out, cosine):
    """The two responses' one loop: the temperature's exact step, the branches (linear, or
    with `cosine` the cosine law's), the play operator between them."""
    wh = heat_finish - heat_start
    wc = cool_start - cool_finish
    decay = 1.0
    last_dt = -1.0
    last_u = -1.0
    tgt = 0.0
    th = theta0
    f = frac0
    out[0] = gain * f
    for i in range(duty.size):
        if dt_s[i] != last_dt:
            last_dt = dt_s[i]
            decay = math.exp(-last_dt / tau_s)
        if duty[i] != last_u:
            last_u = duty[i]
            tgt = last_u ** power if last_u > 0.0 else 0.0
        th = tgt + (th - tgt) * decay
        hb = min(max((th - heat_start) / wh, 0.0), 1.0)
        cb = min(max((th - cool_finish) / wc, 0.0), 1.0)
        if cosine:
            hb = 0.5 * (1.0 - math.cos(math.pi * hb))
            cb = 0.5 * (1.0 - math.cos(math.pi * cb))
        f = min(max(f, hb), cb)
        out[i + 1] = gain * f
    return th, f
