"""A gait that corrects itself: iterative learning control of the coils' shape A(t).

    controller = ShapeILC(robot, gait, ShapeTarget.default(robot, gait), limits)
    run_experiment(rig, robot, RunConfig(gait, cycles=6, controller=controller), ...)

Each cycle of a run is one trial of the same task: make each side's actuation A(t) follow a
target over the cycle. After trial k the controller has the A(t) the camera measured in it
(each frame's fit with its sigma) and the command the board ran; it sends the command of the
next cycle the board can still change (k + 2: the board swaps gaits at cycle boundaries and
cycle k + 1 is running). The command is the board's waveform family, per side: the duty
amplitude, the start, the ramp, the on time and the fall (a duty ramp-down, which slows a coil
that cools faster than the target).

The learning law, per side:

1. **The model, corrected by the trial.** The controller has two models of a coil: the
   first-order lag of `model/sma.py` behind a dead time (its gain, saturation duty, both
   time constants and the dead time refitted to the trial, weighted least squares on the
   frames' A with their sigma, from the A measured at the trial's start), and the thermal
   model with hysteresis that studies/identify fits per side (`Thermal`: model/sma.ThermalSma
   with its power held, in two laws of its branches, linear and cosine), refitted to the
   last JOINT_TRIALS trials at once with the nominal gain as a prior of GAIN_PRIOR, its state
   carried from cycle to cycle. The one with the lower BIC on the trial predicts. Unlike the
   lag the thermal model has a wire's dead zone, its saturation (the fraction reaches 1) and
   the hysteresis that holds A while the wire cools (docs/closed-loop.md has the diagnosis:
   with the lag alone a hot coil's peak stayed 5-9 % off).
2. **The best command**: the (duty, start, ramp, on time, fall) whose predicted A(t) is closest
   to the target over the cycle and whose peak is the target's (bounded least squares, the
   peak weighted as the whole cycle). The prediction is the ILC form: the trial's measured A
   plus what the model says a change of command changes, A_meas + M(u) - M(u_ran), so what the
   model does not explain is carried as measured (smoothed over 0.3 s). The search is within
   a trust region around the command that ran (TRUST_WIDE where the model fits the trial to
   the noise, else TRUST), and a side far below its target is not driven less. The board's
   ceilings
   hold: duty at most the duty cap, on time plus fall at most the on-time limit, the side's
   mean duty over any 20 s window at most 90 % of the heat budget (the duty is lowered until
   it holds), and every gait sent passes the board's own next-gait check. Constraints apply to
   the command itself, so nothing accumulates beyond them (no windup).
3. **The step**: u_{k+2} = u_{k+1} + gamma (u*_k - u_{k+1}), from the latest command sent.
   gamma = 1 while a side's peak error exceeds 2 %, then `gamma_fine` (0.5): with noise making
   u* noisy, the command's cycle-to-cycle spread is then sqrt(gamma / (2 - gamma)) = 0.58 of
   u*'s. A side whose peak is within 2 % and whose predicted RMS error would improve by less
   than DEADBAND (0.002) keeps its command: the model cannot tell that change from the noise,
   and without the deadband the command wanders along directions the target does not see (a
   longer fall for a shorter on time). A trial that ran the command the last step was
   learned from brings no response to a new command: the side keeps the latest command
   (cycle k + 1 runs it) instead of taking that step twice.

Convergence (the ILC condition): locally the tracking error evolves as e_{k+2} = (I - gamma
J_true J_model^+) e_k; along each direction the controller corrects it shrinks when the ratio
r of the true sensitivity of A to the command to the model's satisfies 0 < gamma r < 2.
Without step 1's refit (`adapt=False`, the nominal model), r is the coil's true gain over the
nominal: the law converges for coils up to 2 / gamma times as sensitive (x2 at gamma = 1,
which covers -40..+40 %); with the refit r is the chosen model's remaining error in that
sensitivity, near 1 wherever it describes the coil (for the thermal model, the ratio of the
wire's transformation slope to its branch law's at the fraction the target needs:
docs/closed-loop.md states it for the linear law on a cosine wire, 0 to pi/2). Outside
the condition the error does not improve: the controller **freezes** (the best command so
far, kept for the rest of the run) when a side's RMS error is worse than its best by more
than 10 % (and by more than the noise) in trials of two different commands. It keeps the
last command, without learning, for one trial at a time, when the board reports a fault,
when fewer than `min_frames` frames were fitted, or when the refit fails.

What it cannot do: a coil colder than the target needs (below about 0.79 of the nominal
power for the default target at the 800 permille cap) saturates at the cap; a coil that cools
slower than the target's fall cannot be made to cool faster (the duty is never negative), so
the RMS error keeps that part (docs/closed-loop.md has the figures).

Every trial's state (the errors, the command sent, the gain, the refitted coil, frozen or not
and why) is a `ControlStep`, in the session file (/control) and the run's table.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from .. import events as ev
from ..board.protocol import AckError, check_next_gait
from ..errors import UsageError
from ..model.command import GaitCommand, SideGait
from ..model.kernels.sma import thermal_cosine_response, thermal_response
from ..model.params import RobotParams
from ..model.sma import SmaModel, ThermalSma
from .control import CycleResult

#: the controller's time step: the duty is held over each (the firmware's 1 ms integer ramp
#: differs from it by under 0.2 % of the ramp in A; the lag's step is exact for a held duty)
DT_S = 0.01
#: grid of the target and of the tracking error
GRID_S = 0.05
HEAT_WINDOW_S = 20.0
HEAT_MARGIN = 0.9
#: the largest change of a command in one trial: duty (permille), start, ramp, hold, fall (ms)
TRUST = np.array([120.0, 600.0, 600.0, 600.0, 600.0])
#: the trust region where the model fits the trial to GOOD_FIT_CHI2 per frame (the frames'
#: noise: a model that describes the coil, as the thermal one does a wire's dead zone and
#: saturation that made the lag's prediction untrustworthy there)
TRUST_WIDE = np.array([400.0, 2000.0, 2000.0, 2000.0, 2000.0])
GOOD_FIT_CHI2 = 4.0
#: the relative peak error within which a side has converged: the fine gain and the deadband
CONVERGED = 0.02
#: a coil whose measured peak is below this share of the target's is not driven less
UNDER = 0.8
#: the thermal model is refitted to this many trials in a row, the latest included
JOINT_TRIALS = 3
#: the prior on the thermal model's gain: the nominal's, with this relative sigma
GAIN_PRIOR = 0.4
#: the predicted RMS improvement in A below which a converged side keeps its command
DEADBAND = 0.002
#: the command's change that costs as much as 0.0003 RMS error in A (duty, then the times)
REG_STEP = np.array([10.0, 100.0, 100.0, 100.0, 100.0])


@dataclass(frozen=True)
class ShapeTarget:
    """A(t) per side over one cycle: (n,) times from the cycle's start (s), (n, 2) A."""

    period_s: float
    t_s: np.ndarray
    a: np.ndarray
    description: str = ""

    @classmethod
    def default(cls, robot: RobotParams, gait: GaitCommand, duty_cap_permille: int = 800,
                amplitude: float | None = None, lead_s: float = 0.0) -> ShapeTarget:
        """The paper's idealised trapezoid in A with the gait's timing: each side rises to
        the amplitude over its ramp, holds until its on time ends and falls as the coil
        cools freely (the fastest fall a coil can make: the nominal cooling time constant).
        The amplitude is the paper's a-bar (the robot's a_max) where the nominal coil can
        reach it under the duty cap, else 90 % of what it reaches (the margin a coil a little
        colder than the nominal needs). `lead_s` starts each side's target that much after
        the side's command starts: room for a coil with a dead time (a wire that must warm to
        its transformation before it moves) to be driven earlier, which the side that starts
        at the cycle's start cannot otherwise be."""
        reach = float(min(SmaModel.of(robot, side).steady(duty_cap_permille / 1000.0)
                          for side in (0, 1)))
        amp = amplitude if amplitude is not None else min(robot.a_max_cm, 0.9 * reach)
        period = gait.period_ms / 1000.0
        t = np.arange(0.0, period + 1e-9, GRID_S)
        a = np.zeros((t.size, 2))
        for side, s in enumerate(gait.sides):
            rise, on = s.rise_ms / 1000.0, s.on_ms / 1000.0

            def shape(u, rise=rise, on=on):  # the side's A, u s after it starts
                up = np.clip(u / rise, 0.0, 1.0) * amp
                down = amp * np.exp(-np.maximum(u - on, 0.0) / robot.sma_tau_cool_s)
                return np.where(u < 0, 0.0, np.where(u < on, up, down))
            u = t - s.start_ms / 1000.0 - lead_s
            # this cycle's trapezoid, or the previous cycle's fall still cooling
            a[:, side] = np.maximum(shape(u), shape(u + period))
        why = f"the idealised trapezoid in A to {amp:.3f}, free cooling after each on time"
        if lead_s:
            why += f", {lead_s:g} s after each side's command starts"
        if amp < robot.a_max_cm and amplitude is None:
            why += (f" (the paper's a-bar {robot.a_max_cm:g} is beyond the nominal coil under "
                    f"the {duty_cap_permille} permille cap: it reaches {reach:.3f})")
        return cls(period, t, a, why)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        t = np.mod(np.asarray(t_s, float), self.period_s)
        return np.column_stack([np.interp(t, self.t_s, self.a[:, i]) for i in (0, 1)])

    def as_dict(self) -> dict:
        return {"period_ms": int(round(self.period_s * 1000)),
                "t_ms": [float(v * 1000.0) for v in self.t_s],
                "a_left": self.a[:, 0].tolist(), "a_right": self.a[:, 1].tolist(),
                "description": self.description}

    def to_toml_text(self) -> str:
        d = self.as_dict()
        # JSON's strings and arrays of numbers are TOML's (a description may hold quotes)
        return ("# a closed-loop target: A per side over one cycle (inchworm-lab run "
                "--closed-loop --target)\n[target]\n"
                f"period_ms = {d['period_ms']}\ndescription = {json.dumps(d['description'])}\n"
                f"t_ms = {json.dumps(d['t_ms'])}\na_left = {json.dumps(d['a_left'])}\n"
                f"a_right = {json.dumps(d['a_right'])}\n")

    @classmethod
    def from_toml(cls, path: str | Path) -> ShapeTarget:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))["target"]
            t = np.asarray(data["t_ms"], float) / 1000.0
            a = np.column_stack([np.asarray(data["a_left"], float),
                                 np.asarray(data["a_right"], float)])
            period = float(data["period_ms"]) / 1000.0
        except FileNotFoundError:
            raise UsageError(f"{p}: no such target file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError,
                ValueError) as e:
            raise UsageError(f"{p}: not a target file ([target] with period_ms, t_ms, "
                             f"a_left, a_right): {e}") from None
        if not (t.ndim == 1 and t.size >= 2 and a.shape == (t.size, 2) and np.all(np.diff(t) > 0)
                and np.all(np.isfinite(a)) and np.all(a >= 0) and np.all(a <= 1.5)
                and t[0] >= 0 and t[-1] <= period + 1e-9):
            raise UsageError(f"{p}: t_ms must increase within one period and A lie in "
                             "[0, 1.5], one value per time and side")
        return cls(period, t, a, str(data.get("description", p.name)))


@dataclass
class Coil:
    """The controller's model of one coil: the lag of model/sma.py with its own gain and
    time constants, behind a dead time (a wire that must warm to its transformation before it
    moves), all refitted to each trial."""

    gain: float
    d_sat: float
    tau_heat_s: float
    tau_cool_s: float
    delay_s: float = 0.0

    @classmethod
    def of(cls, robot: RobotParams, side: int) -> Coil:
        m = SmaModel.of(robot, side)
        return cls(m.a_sat, m.d_sat, m.tau_heat_s, m.tau_cool_s)

    def response(self, s: SideGait | tuple, period_s: float, a0: float) -> np.ndarray:
        """A at the end of each DT_S step of a cycle under the side's trapezoid `s` (the
        duty of the step's middle, `delay_s` earlier; before the cycle, the same gait's)."""
        t_mid = (np.arange(int(round(period_s / DT_S))) + 0.5) * DT_S
        duty = side_duty(s, period_s, t_mid - self.delay_s)
        return SmaModel(self.gain, self.d_sat, self.tau_heat_s, self.tau_cool_s,
                        a0).follow(duty, DT_S)


#: the thermal model's fit coordinates (gain, tau, heat_start, heat window, q, rho: as
#: studies/identify fits it, so that box bounds keep the hysteresis loop a loop) and bounds
THERMAL_LO = np.array([0.02, 0.05, 0.0, 0.01, 0.0, 0.02])
THERMAL_HI = np.array([1.5, 30.0, 0.95, 2.0, 1.0, 0.98])
#: the first fit's starts besides the robot's own values (tau, heat_start, heat window, q,
#: rho; the gain from the trial's largest A)
THERMAL_STARTS = ((1.0, 0.2, 0.3, 0.5, 0.5), (3.0, 0.3, 0.3, 0.5, 0.3), (6.0, 0.15, 0.5, 0.5, 0.5))


@dataclass
class Thermal:
    """The controller's model of one coil with hysteresis: model/sma.ThermalSma, the thermal
    model studies/identify fits per side (theta' = (duty^power - theta) / tau_s, the
    austenite fraction between a heating branch H(theta) and a cooling branch C(theta) below
    it, A = gain * fraction), refitted to each trial with its power held (1: Joule heating, a
    temperature rise proportional to the duty; one duty level cannot separate it from the
    windows). Unlike the lag it describes a wire's dead zone (no motion below heat_start),
    its saturation (the fraction reaches 1) and the hysteresis that holds A while the wire
    cools to cool_start; its state (theta, fraction) carries from cycle to cycle."""

    gain: float
    tau_s: float
    heat_start: float
    heat_finish: float
    cool_start: float
    cool_finish: float
    power: float = 1.0
    #: the branches' law: "linear" (model/sma.ThermalSma's) or "cosine" (Liang and Rogers')
    law: str = "linear"

    @classmethod
    def of(cls, robot: RobotParams, side: int) -> Thermal:
        m = ThermalSma.of(robot, side)
        return cls(m.gain, m.tau_s, m.heat_start, m.heat_finish, m.cool_start,
                   m.cool_finish, m.power)

    @classmethod
    def at(cls, x, power: float = 1.0, law: str = "linear") -> Thermal:
        """From fit coordinates (gain, tau, heat_start, window, q, rho)."""
        gain, tau, hs, wh, q, rho = (float(v) for v in x)
        hf = hs + wh
        cf = hs * (1.0 - q)
        return cls(gain, tau, hs, hf, cf + rho * (hf - cf), cf, power, law)

    def coords(self) -> np.ndarray:
        hs, hf, cs, cf = self.heat_start, self.heat_finish, self.cool_start, self.cool_finish
        q = 1.0 - cf / hs if hs > 0 else 0.0
        rho = (cs - cf) / (hf - cf)
        return np.clip([self.gain, self.tau_s, hs, hf - hs, q, rho], THERMAL_LO, THERMAL_HI)

    def run(self, duty: np.ndarray, state: tuple[float, float] = (0.0, 0.0)
            ) -> tuple[np.ndarray, tuple[float, float]]:
        """A after each DT_S step of `duty` (0..1, held over each) from `state` (theta,
        fraction; (0, 0) is cold), and the state at the end."""
        out = np.empty(duty.size + 1)
        kernel = thermal_cosine_response if self.law == "cosine" else thermal_response
        th, f = kernel(np.ascontiguousarray(duty, float), np.full(duty.size, DT_S),
                                 self.gain, self.tau_s, self.power, self.heat_start,
                                 self.heat_finish, self.cool_start, self.cool_finish,
                                 float(state[0]), float(state[1]), out)
        return out[1:], (float(th), float(f))


def cycle_duty(s: SideGait | tuple, period_s: float) -> np.ndarray:
    """The side's duty at the middle of each DT_S step of one cycle."""
    return side_duty(s, period_s, (np.arange(int(round(period_s / DT_S))) + 0.5) * DT_S)


def side_duty(s: SideGait | tuple, period_s: float, t_s: np.ndarray) -> np.ndarray:
    """One side's trapezoid duty (0..1) at times into the cycle, for continuous (start, rise,
    on, fall, duty) in ms and permille (as the firmware's, without its integer rounding)."""
    start, rise, on, fall, duty = (asdict(s).values() if isinstance(s, SideGait) else s)
    u = (np.asarray(t_s, float) - start / 1000.0) % period_s
    rise_s, on_s, fall_s = rise / 1000.0, on / 1000.0, fall / 1000.0
    up = np.clip(u / max(rise_s, 1e-9), 0.0, 1.0)
    down = 1.0 - np.clip((u - on_s) / fall_s, 0.0, 1.0) if fall_s > 0 else np.zeros_like(u)
    return duty / 1000.0 * np.where(u < on_s, up, np.where(u < on_s + fall_s, down, 0.0))


def heat_ok(s: SideGait, period_ms: int, heat_permille: int) -> bool:
    """Whether the side's mean duty over every 20 s window of the repeated gait stays within
    HEAT_MARGIN of the board's heat budget."""
    period_s = period_ms / 1000.0
    n_window = int(round(HEAT_WINDOW_S / DT_S))
    t = (np.arange(int(round(period_s / DT_S)) * 2 + n_window) + 0.5) * DT_S
    d = side_duty(s, period_s, t)
    c = np.concatenate([[0.0], np.cumsum(d)])
    means = (c[n_window:] - c[:-n_window]) / n_window
    return float(means.max()) * 1000.0 <= HEAT_MARGIN * heat_permille


@dataclass
class Limits:
    """What the board enforces on a gait (its current limits; see board/sim.Limits)."""

    duty_cap_permille: int = 800
    max_on_ms: int = 6000
    heat_permille: int = 500

    @classmethod
    def of(cls, limits: dict) -> Limits:
        return cls(int(limits.get("duty_cap_permille", 800)),
                   int(limits.get("max_on_ms", 6000)), int(limits.get("heat_permille", 500)))


@dataclass
class _Side:
    coil: Coil
    best: SideGait
    thermal: Thermal
    #: the model the controller predicts with: "lag" or "thermal" (the one that fits the
    #: latest trial better), and its chi^2 per frame there
    kind: str = "lag"
    chi2_frame: float = math.nan
    lag_chi2: float = math.nan
    fits: dict[str, Thermal] = field(default_factory=dict)   # the last fit of each law
    stepped_from: SideGait | None = None   # the command of the trial the last step used
    best_rms: float = math.inf
    rms: list[float] = field(default_factory=list)
    grew: int = 0
    grew_on: SideGait | None = None      # the command of the last trial counted in `grew`


class ShapeILC:
    """Iterative learning control of A(t) (module docstring): a `control.Controller`."""

    name = "closed loop (shape ILC)"

    def __init__(self, robot: RobotParams, gait: GaitCommand, target: ShapeTarget,
                 limits: Limits | None = None, gamma_fine: float = 0.5, adapt: bool = True,
                 min_frames: int = 10, gamma: float = 1.0, noise_floor: float = 0.005,
                 laws: tuple[str, ...] = ("linear", "cosine")):
        if abs(target.period_s * 1000 - gait.period_ms) > 0.5:
            raise UsageError(f"the target spans {target.period_s:g} s, the gait's period is "
                             f"{gait.period_ms / 1000:g} s")
        if not (0 < gamma_fine <= gamma < 2):
            raise UsageError("learning gains: 0 < gamma_fine <= gamma < 2")
        self.robot, self.target, self.limits = robot, target, limits or Limits()
        self.gamma, self.gamma_fine, self.adapt = gamma, gamma_fine, adapt
        self.laws = laws if adapt else ()
        self.use_thermal = bool(self.laws)
        self.min_frames, self.noise_floor = min_frames, noise_floor
        self.command = gait
        self.sides = [_Side(Coil.of(robot, i), gait.sides[i], Thermal.of(robot, i))
                      for i in (0, 1)]
        self.ran: dict[int, GaitCommand] = {}   # the gait each summed-up cycle ran
        #: the frames of each trial fitted (times, A per side, sigma per side)
        self.trials: dict[int, tuple] = {}
        self.nominal_gain = [Thermal.of(robot, i).gain for i in (0, 1)]
        self.frozen = ""          # why learning stopped for good ("" while it learns)
        self.steps: list[ev.ControlStep] = []

    # -- the Controller protocol ---------------------------------------------------------
    def on_cycle(self, result: CycleResult) -> GaitCommand | None:
        k = result.summary.cycle
        ran = result.gait
        self.ran[k] = ran
        if not self._hold_reason(result):
            self.trials[k] = (result.t_s, (result.a_left, result.a_right),
                              tuple(np.maximum(v, 2e-3) for v in (result.sigma_left,
                                                                  result.sigma_right)))
        err_rms, err_peak = self._errors(result)
        hold = self._hold_reason(result)
        sent: GaitCommand | None = None
        gains = [math.nan, math.nan]
        if not self.frozen and not hold:
            self._watch(err_rms, ran)
        if self.frozen:
            why = self.frozen
            keep = GaitCommand(self.command.period_ms, self.sides[0].best, self.sides[1].best)
            if keep != self.command:
                sent = self.command = keep
        elif hold:
            why = hold
        else:
            why = ""
            new_sides = []
            for i in (0, 1):
                side, s_ran = self.sides[i], ran.sides[i]
                if self.adapt:
                    ok = self._refit(side, i, result, s_ran)
                    if not ok:
                        why = f"side {i}: the refit of the coil failed; command kept"
                        new_sides = list(self.command.sides)
                        break
                    if self.use_thermal:
                        self._refit_thermal(side, i, result, k)
                latest = self.command.sides[i]  # sent after the trial ran: build on it
                if side.stepped_from == s_ran and latest != s_ran:
                    # this trial ran the command the last step was learned from: it brings
                    # no response to a new command, and its step has been taken (cycle
                    # k + 1 runs it); wait for that cycle rather than take the step again
                    new_sides.append(latest)
                    continue
                predict, trial_a, trust = self._predictor(side, i, result, k)
                best = self._best(i, s_ran, result, predict, trial_a, trust)
                if best is None:                # within the deadband
                    new_sides.append(latest)
                    continue
                g = self.gamma if err_peak[i] > CONVERGED else self.gamma_fine
                gains[i] = g
                side.stepped_from = s_ran
                new_sides.append(self._constrain(self._blend(latest, best, g)))
            cmd = GaitCommand(self.command.period_ms, *new_sides)
            lim = self.limits
            if (cmd != self.command and cmd.valid() and check_next_gait(
                    cmd, lim.duty_cap_permille, lim.max_on_ms, lim.heat_permille) == AckError.OK):
                sent = self.command = cmd
        coils = [(sd.thermal.gain, sd.thermal.tau_s, sd.thermal.tau_s) if sd.kind == "thermal"
                 else (sd.coil.gain, sd.coil.tau_heat_s, sd.coil.tau_cool_s) for sd in self.sides]
        self.steps.append(ev.ControlStep(
            result.summary.t_ns, k, self.name, bool(self.frozen or hold), why,
            float(gains[0]), float(gains[1]), float(err_rms[0]), float(err_rms[1]),
            float(err_peak[0]), float(err_peak[1]), *coils[0], *coils[1],
            sent.values() if sent is not None else ()))
        return sent

    def step_event(self) -> ev.ControlStep | None:
        return self.steps[-1] if self.steps else None

    # -- pieces ------------------------------------------------------------------------------
    def _errors(self, r: CycleResult) -> tuple[list[float], list[float]]:
        """Per side: the RMS over the cycle of target - measured (frames interpolated to the
        target grid where frames cover it) and the relative error of the peak."""
        if r.t_s.size < 2:
            return [math.nan, math.nan], [math.nan, math.nan]
        grid = self.target.t_s[(self.target.t_s >= r.t_s[0]) & (self.target.t_s <= r.t_s[-1])]
        want = self.target.at(grid)
        rms, peak = [], []
        for i, a in enumerate((r.a_left, r.a_right)):
            got = np.interp(grid, r.t_s, a)
            rms.append(float(np.sqrt(np.mean((want[:, i] - got) ** 2))))
            top = float(self.target.a[:, i].max())
            # the measured peak from a 5-frame running mean (a single frame's noise biases
            # the maximum upwards by about 2 sigma)
            smooth = np.convolve(a, np.ones(5) / 5, mode="valid") if a.size >= 5 else a
            peak.append(abs(float(np.max(smooth)) - top) / top if top > 0 else math.nan)
        return rms, peak

    def _hold_reason(self, r: CycleResult) -> str:
        if r.faults:
            return f"the board reported faults ({r.faults:#x}): command kept"
        if r.t_s.size < self.min_frames:
            return (f"{r.t_s.size} frames fitted in the cycle (at least {self.min_frames} "
                    "needed): command kept")
        return ""

    def _watch(self, rms: list[float], ran: GaitCommand) -> None:
        """Freeze when a side's error is worse than its best so far by more than 10 % (and
        the noise) in trials of two different commands: a converging law only improves on its
        best (an oscillation that the board's ceilings bound, or a steady climb, does not).
        A second trial of the same command (cycle k + 1 ran what cycle k did) is the same
        evidence again, not a second sign of divergence: one overshoot, which the next step
        corrects, does not freeze the controller."""
        for i, side in enumerate(self.sides):
            if not math.isfinite(rms[i]):
                continue
            side.rms.append(rms[i])
            if rms[i] > 1.1 * side.best_rms + self.noise_floor and ran.sides[i] != side.grew_on:
                side.grew += 1
                side.grew_on = ran.sides[i]
                if side.grew >= 2 and not self.frozen:
                    self.frozen = (f"side {i}: the error was worse than its best "
                                   f"({side.best_rms:.4f}) by more than 10 % in two cycles "
                                   f"(now {rms[i]:.4f}): the model is outside the "
                                   "convergence condition; the best command is kept")
        for i, side in enumerate(self.sides):
            if math.isfinite(rms[i]) and rms[i] < side.best_rms:
                side.best_rms = rms[i]
                side.best = ran.sides[i]       # the command that made this error

    def _refit(self, side: _Side, i: int, r: CycleResult, ran: SideGait) -> bool:
        """The coil's gain, saturation duty, time constants and dead time from the trial
        (from the A measured at its start)."""
        a = (r.a_left, r.a_right)[i]
        sig = np.maximum((r.sigma_left, r.sigma_right)[i], 2e-3)
        period = self.target.period_s
        t_model = np.arange(1, int(round(period / DT_S)) + 1) * DT_S
        a0 = float(a[0])
        c0 = side.coil

        def resid(th):
            coil = Coil(*th)
            return (np.interp(r.t_s, t_model, coil.response(ran, period, a0)) - a) / sig
        x0 = [c0.gain, c0.d_sat, c0.tau_heat_s, c0.tau_cool_s, max(c0.delay_s, 0.05)]
        lo, hi = [0.02, 0.05, 0.01, 0.02, 0.0], [3.0, 5.0, 20.0, 60.0, 3.0]
        try:
            fit = least_squares(resid, np.clip(x0, lo, hi), bounds=(lo, hi), method="dogbox",
                                x_scale=[0.1, 0.1, 0.1, 0.3, 0.1], max_nfev=300)
        except ValueError:
            return False
        if not np.all(np.isfinite(fit.x)) or fit.status <= 0:
            return False
        side.coil = Coil(*(float(v) for v in fit.x))
        side.lag_chi2, side.kind = 2.0 * float(fit.cost), "lag"
        side.chi2_frame = side.lag_chi2 / max(a.size, 1)
        return True

    def _history(self, k: int, i: int, ran: SideGait) -> np.ndarray:
        """Side i's duty over the two cycles before trial k (those that ran; cycle 1 starts
        cold, nothing before it; a cycle not summed up is taken to have run the trial's
        gait): the thermal model's state at the trial's start (a wire's heat decays within
        two 12 s cycles to under 1 %)."""
        period = self.target.period_s
        parts = [cycle_duty(self.ran[j].sides[i] if j in self.ran else ran, period)
                 for j in (k - 2, k - 1) if j >= 1]
        return np.concatenate(parts) if parts else np.zeros(0)

    def _refit_thermal(self, side: _Side, i: int, r: CycleResult, k: int) -> None:
        """The thermal model refitted to the last JOINT_TRIALS trials summed up in a row
        (each a different command once the controller has changed it: together they tell
        the heating curve and the time constant apart, which one trial at one duty barely
        does), each law of its branches (`laws`) on its own (warm: from that law's last fit;
        the first fit from several starts), with the nominal gain as a prior of 40 % (the
        range issue 21 gives; it matters only where a coil barely moved); the best is chosen
        over the lag when it fits better by the Bayesian information criterion (chi^2 + k ln
        n; sigma known; the lag has 5 parameters, the thermal model 6)."""
        period = self.target.period_s
        steps = int(round(period / DT_S))
        js = [k]
        while len(js) < JOINT_TRIALS and js[0] - 1 in self.trials:
            js.insert(0, js[0] - 1)
        pre = self._history(js[0], i, r.gait.sides[i])
        duty = np.concatenate([pre] + [cycle_duty(self.ran[j].sides[i], period) for j in js])
        t_model = np.arange(1, steps + 1) * DT_S
        frames = [(self.trials[j][0], self.trials[j][1][i], self.trials[j][2][i]) for j in js]
        a = frames[-1][1]
        g_nom = self.nominal_gain[i]

        def fit_resid(x, law):
            out, _ = Thermal.at(x, power, law).run(duty)
            res = [(np.interp(t, t_model, out[pre.size + m * steps:pre.size + (m + 1) * steps])
                    - am) / sm for m, (t, am, sm) in enumerate(frames)]
            return np.concatenate([*res, [(x[0] - g_nom) / (GAIN_PRIOR * g_nom)]])
        power = side.thermal.power
        n = max(a.size, 1)
        best_chi2 = side.lag_chi2 + 5 * math.log(n)
        for law in self.laws:
            last = side.fits.get(law)

            def resid(x, law=law):
                return fit_resid(x, law)
            starts = [(last or replace(side.thermal, law=law)).coords()]
            if last is None:
                top = max(float(np.max(a)), 0.05) * 1.05
                starts += [np.clip([top, *x], THERMAL_LO, THERMAL_HI) for x in THERMAL_STARTS]
            fits = []
            for x0 in starts:
                try:
                    fits.append(least_squares(resid, x0, bounds=(THERMAL_LO, THERMAL_HI),
                                              x_scale=[0.1, 0.5, 0.05, 0.05, 0.1, 0.1],
                                              max_nfev=200))
                except ValueError:
                    continue
            fits = [f for f in fits if np.all(np.isfinite(f.x))]
            if not fits:
                continue
            fit = min(fits, key=lambda f: f.cost)
            side.fits[law] = model = Thermal.at(fit.x, power, law)
            # compared with the lag on the latest trial (the data the lag was fitted to)
            chi2 = float(np.sum(fit.fun[-1 - a.size:-1] ** 2))
            if chi2 + 6 * math.log(n) < best_chi2:
                best_chi2 = chi2 + 6 * math.log(n)
                side.thermal, side.kind, side.chi2_frame = model, "thermal", chi2 / n

    def _predictor(self, side: _Side, i: int, r: CycleResult, k: int):
        """(the model's A over cycle k + 2 under a command x, its A over trial k, the trust
        region). The lag from the A measured at the trial's end; the thermal model from its
        state, carried through the trial and cycle k + 1 (the latest command sent)."""
        period = self.target.period_s
        s_ran = r.gait.sides[i]
        if side.kind == "thermal":
            m = side.thermal
            _, s0 = m.run(self._history(k, i, s_ran))
            trial_a, s1 = m.run(cycle_duty(s_ran, period), s0)
            _, s2 = m.run(cycle_duty(self.command.sides[i], period), s1)

            def predict(x):
                return m.run(cycle_duty(_as_side(x), period), s2)[0]
            good = side.chi2_frame <= GOOD_FIT_CHI2
            return predict, trial_a, (TRUST_WIDE if good else TRUST)
        meas = (r.a_left, r.a_right)[i]
        a_end = float(np.median(meas[-5:]))
        coil = side.coil

        def predict_lag(x):
            return coil.response(_as_side(x), period, a_end)
        x_ran = np.array([s_ran.duty_permille, s_ran.start_ms, s_ran.rise_ms,
                          s_ran.on_ms - s_ran.rise_ms, s_ran.fall_ms], float)
        good = side.chi2_frame <= GOOD_FIT_CHI2 and self.adapt
        return predict_lag, predict_lag(x_ran), (TRUST_WIDE if good else TRUST)

    def _best(self, i: int, ran: SideGait, r: CycleResult, model, trial_a: np.ndarray,
              trust: np.ndarray) -> SideGait | None:
        """The (duty, start, ramp, on time, fall) whose A is predicted closest to the target
        (and whose peak is the target's). The prediction is the trial's measured A plus what
        the model says the change of command changes: A_meas + M(u) - M(u_ran), so what the
        model does not explain is kept as measured (the ILC form; with a perfect model it is
        the model's own prediction). From the A the side will start the cycle with (the end
        of this one, as measured)."""
        period = self.target.period_s
        steps = int(round(period / DT_S))
        t_end = np.arange(1, steps + 1) * DT_S
        want = self.target.at(t_end)[:, i]
        meas = (r.a_left, r.a_right)[i]
        seen = np.interp(t_end, r.t_s, meas)
        lim = self.limits
        cap = float(min(lim.duty_cap_permille, 1000))
        period_ms = float(self.command.period_ms)
        on_max = float(min(lim.max_on_ms, period_ms))
        peak_w = math.sqrt(steps)  # the peak's error weighs as much as the whole RMS
        reg = 0.0003 * math.sqrt(steps)

        side = _as_side
        x_ran = np.array([ran.duty_permille, ran.start_ms, ran.rise_ms,
                          ran.on_ms - ran.rise_ms, ran.fall_ms], float)
        # what the model does not explain, smoothed over 0.3 s (the frames' noise would
        # otherwise bias the predicted peak upwards; the model's errors vary more slowly)
        base = _smooth(seen - trial_a, int(round(0.3 / DT_S)) | 1)

        def resid(x):
            duty, start, rise, hold, fall = x
            over = (max(start + rise + hold + fall - period_ms, 0.0)
                    + max(rise + hold + fall - on_max, 0.0))  # the board's pulse limit
            a = base + model(x)
            # the period and on-time limits as a penalty (the box bounds cannot hold them),
            # and a small cost of change: 100 ms or 10 permille weigh as 0.0003 of RMS error,
            # so directions the target does not see (a longer fall for a shorter on time)
            # do not wander with the noise
            return np.concatenate([a - want, [peak_w * (a.max() - want.max()), over / 100.0],
                                   reg * (x - x_ran) / REG_STEP])
        x0 = x_ran.copy()
        x0[0] = min(x0[0], cap)
        lo = np.array([0.0, 0.0, 20.0, 0.0, 0.0])
        hi = np.array([cap, period_ms - 40.0, on_max - 1.0, on_max - 20.0, period_ms / 2])
        # the trust region: the prediction (measured A plus the model's change) is trusted
        # near the command that ran, not across a coil's dead zone or its saturation
        lo = np.maximum(lo, x_ran - trust)
        if float(np.max(_smooth(seen, 15))) < UNDER * float(want.max()):
            # a coil far below the target has not been where the target is: the model's
            # fit says little about it there (a wire that barely moved fits many a model,
            # some of which say the warm coil would overshoot: measured on a coil 2x the
            # time constant), so the step may not drive it less (the coils are monotone:
            # more duty, more A)
            lo[0], lo[3] = max(lo[0], min(x_ran[0], cap)), max(lo[3], x_ran[3])
        hi = np.maximum(np.minimum(hi, x_ran + trust), lo + 1e-6)  # (an empty box: fixed)
        # starts: the command that ran, the same with a 1 s fall (from no fall the fall's
        # gradient is one-sided, and a coil cooling faster than the target needs one), and
        # the latest command sent (the one cycle k + 1 runs: where the last step went, a
        # local optimum the others need not find again)
        lt = self.command.sides[i]
        x_latest = np.array([lt.duty_permille, lt.start_ms, lt.rise_ms, lt.on_ms - lt.rise_ms,
                             lt.fall_ms], float)
        fits = []
        for start_x in (x0, np.array([*x0[:4], 1000.0]), x_latest):
            start_x = np.clip(start_x, lo, hi)
            # dogbox: the trust-region reflective method stalls with variables on their
            # bounds (a start at 0, no fall), which is where a command usually sits
            fits.append(least_squares(resid, start_x, bounds=(lo, hi), method="dogbox",
                                      max_nfev=300))
        fit = min(fits, key=lambda f: f.cost)
        start, rise, on, fall, duty = (int(round(v)) for v in side(fit.x))

        def score(x):  # the predicted RMS error and relative peak error
            a = base + model(x)
            return (float(np.sqrt(np.mean((a - want) ** 2))),
                    abs(float(a.max() - want.max())) / max(float(want.max()), 1e-9))
        now, then = score(x_ran), score(fit.x)
        if then[1] > 0.02 and np.any(trust > TRUST):
            # the wide trust region finds no command the model says reaches the peak: the
            # model is extrapolating (or the coil cannot): take the short step instead
            return self._best(i, ran, r, model, trial_a, TRUST)
        # the deadband: a change that the model says gains less than DEADBAND of RMS error,
        # with the peak already within 2 %, is the noise's, and is not made (None)
        if now[1] < 0.02 and then[1] < 0.02 and now[0] - then[0] < DEADBAND:
            return None
        return SideGait(start, rise, on, fall, duty)

    @staticmethod
    def _blend(ran: SideGait, best: SideGait, g: float) -> SideGait:
        """ran + g (best - ran), field by field, in whole ms and permille."""
        return SideGait(*(int(round(a + g * (b - a))) for a, b in
                          zip(asdict(ran).values(), asdict(best).values(), strict=True)))

    def _constrain(self, s: SideGait) -> SideGait:
        """Within the board's limits: duty cap, on time, ramp within it, the gait's period,
        and the heat budget (duty lowered until it holds)."""
        lim = self.limits
        period = self.command.period_ms
        start = min(max(s.start_ms, 0), period - 2)
        fall = min(max(s.fall_ms, 0), period - start - 2, lim.max_on_ms - 2)
        # the board's pulse (on time and fall) within its on-time limit and the period
        on = max(min(s.on_ms, lim.max_on_ms - fall, period - start - fall), 2)
        rise = min(max(s.rise_ms, 1), on)
        duty = min(max(s.duty_permille, 0), lim.duty_cap_permille, 1000)
        s = SideGait(start, rise, on, fall, duty)
        while duty > 0 and not heat_ok(s, period, lim.heat_permille):
            duty = int(duty * 0.97)
            s = replace(s, duty_permille=duty)
        return s


def _as_side(x) -> tuple:
    """Fit coordinates (duty, start, ramp, hold, fall) -> side_duty's (start, rise, on, fall,
    duty)."""
    duty, start, rise, hold, fall = x
    return (start, rise, rise + hold, fall, duty)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Running mean over n samples (odd), the ends reflected."""
    pad = n // 2
    y = np.pad(x, pad, mode="reflect")
    return np.convolve(y, np.ones(n) / n, mode="valid")
