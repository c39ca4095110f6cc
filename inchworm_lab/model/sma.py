"""The SMA coils' response: from the commanded duty to the actuation A it produces.

Each coil is a heater whose shape memory alloy contracts as it warms. Two models, one per
robot (RobotParams.sma_model), behind one interface (`Coil`: `step`, `steady`, `a`):

* "lag" (`SmaModel`, the default): a first-order lag in A with a short heating and a long
  cooling time constant and saturation, so A(t) trails the command as in the paper's Fig. 8
  (the shape "follows an almost symmetric trapezoidal pattern" although the current is
  stepped off). Parameters: gain_left/right, sma_tau_heat_s, sma_tau_cool_s,
  sma_duty_saturation, one set for both coils.
* "thermal" (`ThermalSma`): the alloy's physics. A temperature-like state theta (0 at
  ambient, 1 where full duty settles) heated in proportion to duty^p (p = 1: Joule heating
  of a constant resistance under PWM) and cooled by Newton's law,
  theta' = (duty^p - theta) / tau; the austenite (contracted) fraction moves on heating only
  across the window [heat_start, heat_finish] and on cooling only across the lower window
  [cool_finish, cool_start] (hysteresis: between the branches it keeps its value); A =
  gain * fraction. A duty below heat_start^(1/p) does not actuate a cold coil (the dead
  zone), and heat left from one cycle shortens the next one's rise. Parameters: the
  sma_thermal_* pairs and each side's gain.

Both updates are the exact solution for a duty held constant over the step, so a duty that
changes once per board millisecond (the firmware's integer trapezoid) is followed exactly:
the response has no stepping error, only rounding (the lag's `respond` loop, the kernels in
model/kernels/sma.py). `respond` does that for both sides at once with the robot's model;
`response` also returns the coils' state at the end, from which a run continued in pieces is
the run computed at once. Used by the simulated board (the lag), the simulated scene and the
model's prediction from a commanded gait (model/command.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .gait import Gait
from .kernels import sma as _k
from .params import THERMAL_FIELDS, ParameterError, RobotParams, thermal_problem


class Coil(Protocol):
    """One SMA coil: its actuation `a`, advanced by a duty held over a step."""

    @property
    def a(self) -> float: ...

    def steady(self, duty):
        """The A a cold coil settles at under a held duty (or an array of duties)."""

    def step(self, duty: float, dt_s: float) -> float:
        """Hold `duty` (0..1) for dt_s (exactly); the new A."""


@dataclass
class SmaModel:
    """Actuation A of one SMA coil from its duty: dA/dt = (A_ss - A) / tau, with tau_heat
    while A rises and tau_cool while it falls; A_ss = a_sat * (1 - exp(-duty / d_sat)) /
    (1 - exp(-1 / d_sat)) saturates towards full duty (duty in 0..1)."""

    a_sat: float = 0.75
    d_sat: float = 0.5
    tau_heat_s: float = 0.35
    tau_cool_s: float = 1.2
    a: float = 0.0

    @classmethod
    def of(cls, params: RobotParams, side: int) -> SmaModel:
        """The coil of `side` (0 left, 1 right) of a robot, cold."""
        return cls((params.gain_left, params.gain_right)[side], params.sma_duty_saturation,
                   params.sma_tau_heat_s, params.sma_tau_cool_s)

    def steady(self, duty):
        """A_ss of a duty, or of an array of duties."""
        return self.a_sat * (1 - np.exp(-np.asarray(duty, float) / self.d_sat)) / (
            1 - math.exp(-1 / self.d_sat))

    def follow(self, duty, dt_s: float) -> np.ndarray:
        """A after each of the steps, `duty` (n,) held over each in turn (the state moves
        on): `step` unrolled, exact for the lag."""
        target = self.steady(duty).tolist()
        heat, cool = math.exp(-dt_s / self.tau_heat_s), math.exp(-dt_s / self.tau_cool_s)
        a, out = self.a, np.empty(len(target))
        for i, tgt in enumerate(target):
            a = tgt + (a - tgt) * (heat if tgt > a else cool)
            out[i] = a
        self.a = float(a)
        return out

    def step(self, duty: float, dt_s: float) -> float:
        target = self.steady(duty)
        tau = self.tau_heat_s if target > self.a else self.tau_cool_s
        self.a = float(target + (self.a - target) * math.exp(-dt_s / tau))  # exact, duty held
        return self.a


@dataclass
class ThermalSma:
    """One coil's thermal model with hysteresis (the module docstring): theta' = (duty^power
    - theta) / tau_s; frac = min(max(frac, H(theta)), C(theta)) with the heating branch H
    rising from 0 at heat_start to 1 at heat_finish and the cooling branch C from 0 at
    cool_finish to 1 at cool_start; A = gain * frac. Temperatures in units of the rise full
    duty settles at."""

    gain: float = 0.75
    tau_s: float = 0.8
    power: float = 1.0
    heat_start: float = 0.15
    heat_finish: float = 0.6
    cool_start: float = 0.45
    cool_finish: float = 0.05
    theta: float = 0.0
    frac: float = 0.0

    def __post_init__(self) -> None:
        why = thermal_problem(self.tau_s, self.power, self.heat_start, self.heat_finish,
                              self.cool_start, self.cool_finish)
        if why or not self.gain > 0:
            raise ParameterError(f"thermal SMA model: {why or f'gain must be > 0 ({self.gain})'}")

    @classmethod
    def of(cls, params: RobotParams, side: int) -> ThermalSma:
        """The coil of `side` (0 left, 1 right) of a robot, cold."""
        return cls((params.gain_left, params.gain_right)[side],
                   *(getattr(params, n)[side] for n in THERMAL_FIELDS))

    @property
    def a(self) -> float:
        return self.gain * self.frac

    def heating_branch(self, theta):
        return np.clip((np.asarray(theta, float) - self.heat_start)
                       / (self.heat_finish - self.heat_start), 0.0, 1.0)

    def cooling_branch(self, theta):
        return np.clip((np.asarray(theta, float) - self.cool_finish)
                       / (self.cool_start - self.cool_finish), 0.0, 1.0)

    def steady(self, duty):
        """A a cold coil settles at under a held duty: gain * H(duty^power) (the heating
        branch; a coil brought down from a higher duty settles higher, on C)."""
        return self.gain * self.heating_branch(np.asarray(duty, float) ** self.power)

    @property
    def dead_zone_duty(self) -> float:
        """The duty below which a cold coil does not actuate: heat_start^(1/power)."""
        return self.heat_start ** (1.0 / self.power)

    def step(self, duty: float, dt_s: float) -> float:
        """Exact for a duty held over the step (theta moves monotonically towards its target,
        and the play operator's value at a monotone input's end depends on the end only)."""
        target = duty ** self.power if duty > 0 else 0.0
        self.theta = target + (self.theta - target) * math.exp(-dt_s / self.tau_s)
        self.frac = float(min(max(self.frac, self.heating_branch(self.theta)),
                              self.cooling_branch(self.theta)))
        return self.a

    def at_rest(self, a: float) -> ThermalSma:
        """This coil resting at actuation `a` after cooling (the coolest state that holds it:
        on the cooling branch; cold at a = 0), for a caller that knows only A (see
        `response` for the exact state)."""
        f = min(max(a / self.gain, 0.0), 1.0)
        self.frac = f
        self.theta = 0.0 if f == 0.0 else self.cool_finish + f * (self.cool_start
                                                                  - self.cool_finish)
        return self


def coil(params: RobotParams, side: int) -> Coil:
    """The coil of `side` (0 left, 1 right) of a robot, cold, in the robot's model."""
    return ThermalSma.of(params, side) if params.sma_model == "thermal" else \
        SmaModel.of(params, side)


@dataclass(frozen=True)
class CoilState:
    """A coil's state between steps: A, and for the thermal model its temperature and
    transformed fraction (NaN for the lag, whose state is A alone)."""

    a: float
    theta: float = float("nan")
    frac: float = float("nan")


@dataclass(frozen=True)
class SmaResponse:
    #: A of both coils at the step boundaries, (n + 1, 2)
    a: np.ndarray
    #: each coil's state after the last step (to continue from)
    end: tuple[CoilState, CoilState]


def response(params: RobotParams, duty: np.ndarray, dt_s: float,
             start: tuple[CoilState, CoilState] | None = None) -> SmaResponse:
    """A of both coils in the robot's model (RobotParams.sma_model) under `duty` (n, 2) in
    0..1, each row held for dt_s, from `start` (cold when None), and their state at the end:
    continued from that state, a run computed in pieces is the run computed at once."""
    duty = np.asarray(duty, dtype=float)
    start = start or (CoilState(0.0, 0.0, 0.0), CoilState(0.0, 0.0, 0.0))
    if params.sma_model != "thermal":
        a = respond(params, duty, dt_s, (start[0].a, start[1].a))
        return SmaResponse(a, (CoilState(float(a[-1, 0])), CoilState(float(a[-1, 1]))))
    out = np.zeros((duty.shape[0] + 1, 2))
    steps = np.full(duty.shape[0], float(dt_s))
    end = []
    for side in (0, 1):
        c = ThermalSma.of(params, side)
        s = start[side]
        if not (math.isfinite(s.theta) and math.isfinite(s.frac)):
            c.at_rest(s.a)
            s = CoilState(c.a, c.theta, c.frac)
        col = np.empty(duty.shape[0] + 1)
        th, f = _k.thermal_response(np.ascontiguousarray(duty[:, side]), steps, c.gain,
                                    c.tau_s, c.power, c.heat_start, c.heat_finish,
                                    c.cool_start, c.cool_finish, s.theta, s.frac, col)
        out[:, side] = col
        end.append(CoilState(c.gain * f, th, f))
    return SmaResponse(out, (end[0], end[1]))


def respond(params: RobotParams, duty: np.ndarray, dt_s: float,
            a0: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A of both coils, from `a0` (cold by default), under `duty` (n, 2) in 0..1, each row
    held for dt_s: (n + 1, 2) values at the step boundaries, in the robot's model
    (RobotParams.sma_model). Exact for both models; for the lag, whose state is A, a run
    computed in pieces, each from the last one's end, is the run computed at once. The
    thermal model's state is more than A: from a0 != 0 it starts at rest at that A
    (ThermalSma.at_rest); `response` carries the exact state."""
    if params.sma_model == "thermal":
        return response(params, duty, dt_s, (CoilState(a0[0]), CoilState(a0[1]))).a
    duty = np.asarray(duty, dtype=float)
    out = np.zeros((duty.shape[0] + 1, 2))
    out[0] = a0
    for side in (0, 1):
        coil = SmaModel.of(params, side)
        coil.a = float(a0[side])
        out[1:, side] = coil.follow(duty[:, side], dt_s)
    return out


def knots_of(t_s: np.ndarray, a: np.ndarray, corners: np.ndarray, knot_s: float,
             name: str = "sma-response") -> tuple[Gait, float]:
    """A piecewise-linear Gait through the response samples (t_s, a (n, 2)): knots every
    knot_s plus every `corners` time (where the command's slope changes, so the response's
    kinks are knots). Returns it and the largest deviation of its linear interpolation from
    the samples (the approximation's error in A, checked on every sample)."""
    t = np.asarray(t_s, float)
    grid = t[0] + knot_s * np.arange(int(math.floor((t[-1] - t[0]) / knot_s + 1e-9)) + 1)
    keep_t = np.union1d(np.union1d(grid, np.asarray(corners, float)), t[[0, -1]])
    keep_t = keep_t[(keep_t >= t[0]) & (keep_t <= t[-1])]
    idx = np.unique(np.clip(np.searchsorted(t, keep_t - 1e-12), 0, t.size - 1))
    g = Gait.from_samples(t[idx], a[idx, 0], a[idx, 1], name=name)
    return g, float(np.max(np.abs(np.stack(g.at(t), axis=1) - a)))


def sma_actuation(gait, cycles: int, params: RobotParams, dt_s: float = 1e-3,
                  knot_s: float = 0.02) -> Gait:
    """The actuation the coils reach under an idealised command: each side's command A(t)
    (normalised by the side's gain, as a PWM duty) through the SMA response, sampled every
    dt_s; knots every knot_s and at the command's corners."""
    period = gait.period_s or gait.duration_s
    n = int(round(cycles * period / dt_s))
    t = np.arange(n + 1) * dt_s
    mid = (np.arange(n) + 0.5) * dt_s
    cl, cr = gait.at(mid)
    duty = np.stack([np.minimum(cl / params.gain_left, 1.0),
                     np.minimum(cr / params.gain_right, 1.0)], axis=1)
    a = respond(params, duty, dt_s)
    corners = np.concatenate([gait.t_s + k * period for k in range(cycles)])
    return knots_of(t, a, corners, knot_s, name="sma-lagged")[0]
