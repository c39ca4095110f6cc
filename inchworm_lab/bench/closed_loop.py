"""The closed loop against open loop on coils that are not the controller's model.

    inchworm-lab bench closed-loop [--quick]

Each row is one hidden setting of the simulated board's thermal coils (board/coils.py: a wire
heated by the duty's electrical power, Newton cooling, a martensite fraction with separate
heating and cooling windows and the cosine law between them, minor loops rescaled through the
last reversal). Two families of hidden settings (GRID), each side its own:

* the SMA gain (the strain per transformed fraction: A = gain * fraction, what the model's
  lag calls its saturation A and a calibration its gain_left / gain_right; issue 21's "SMA
  gains from -40 % to +40 % of nominal") x0.6 or x1.4, with the thermal time constant (the heat
  capacity) x0.5, x1 or x2, against a target of GAIN_TARGET_A: the most a coil 0.6x the gain
  reaches is 0.6 of 0.655, so a target it can reach lies below 0.39 (the default target,
  0.623, is beyond every coil under 0.92x the gain);
* the electrical power (the resistance: the dead zone and what the duty cap reaches move with
  it) x0.6, x1 or x1.4, with the time constant, against the default target (0.623): a coil at
  0.6x the power cannot reach it under the 800 permille cap, the table says by how much.

The coils run the board's duty millisecond by millisecond; the camera is modelled by sampling
A at 30 fps with Gaussian noise of the fit's typical sigma (0.004); the controller's gait
after cycle k runs from cycle k + 2, as on the board. For each side: the peak's relative
error at cycle 3 (the first cycle the controller changed), the RMS error of A(t) against
the target at cycle 5 in open and in closed loop, their ratio (and at cycle 8), whether the
coil can reach the target at all under the board's ceilings and the best peak it can (the
duty cap held for the longest on time the heat budget allows), and the largest duty sent.
The target is the default shape (ilc.ShapeTarget.default), starting LEAD_S after each side's
command (the wire's dead time: without the lead the side that starts at the cycle's start
could not be driven earlier).

Per setting, the displacement: the twin's body (experiment/twin.py, its hidden contact and
friction, the quasi-static motion) driven by the coils' true A(t), mean over cycles 5-8,
open and closed loop, against the model's prediction for the target gait (the calibration's
quasi-static model along the target's A(t) loop, experiment/predict.py).

This is the controller's own loop without the camera's images (a closed-loop run on the
simulated rig, `run --closed-loop`, films the same coils: tests/test_ilc.py runs one), so a
grid of settings costs seconds, not minutes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import events as ev
from ..board.coils import CoilSpec, ThermalCoil
from ..experiment.control import CycleResult
from ..experiment.ilc import Limits, ShapeILC, ShapeTarget, heat_ok
from ..experiment.predict import displacement_between
from ..experiment.twin import DEFAULT_HIDDEN, Twin, hidden_params
from ..model.command import GaitCommand, SideGait, duty_table
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..store import load_surrogate

FPS = 30.0
NOISE = 0.004
#: the target starts this long after each side's command: the thermal wire starts to move
#: about 2.3 s after a 2 s ramp from cold begins (it must warm to its transformation)
LEAD_S = 2.5
#: the target's amplitude for the gain family (a coil 0.6x the gain reaches 0.39)
GAIN_TARGET_A = 0.35
#: (gain scale, power scale, time-constant scale) per side, left then right: the gain family
#: (against GAIN_TARGET_A) then the power family (against the default target)
GRID = ([(((g1, 1.0, t1), (g2, 1.0, t2)), GAIN_TARGET_A)
         for (t1, t2) in ((1.0, 1.0), (0.5, 2.0), (2.0, 0.5))
         for (g1, g2) in ((0.6, 1.4), (1.4, 0.6))]
        + [(((1.0, p1, t1), (1.0, p2, t2)), None)
           for (p1, p2), (t1, t2) in (((0.6, 1.4), (1.0, 1.0)), ((1.4, 0.6), (0.5, 2.0)),
                                      ((1.4, 1.0), (2.0, 0.5)), ((1.0, 1.0), (1.0, 1.0)),
                                      ((1.0, 1.0), (0.5, 2.0)), ((1.0, 1.0), (2.0, 0.5)))])
#: the cycles the displacement is averaged over (1-based, inclusive)
DISPLACEMENT_CYCLES = (5, 8)


class CoilPlant:
    """Two coils (anything with `step(duty, dt_s) -> A`, or `follow(duties, dt_s) -> A's`)
    driven as the board drives them, a duty per ms, and sampled as the camera samples them."""

    def __init__(self, coils, noise: float = NOISE, seed: int = 0, cap: int = 800,
                 fps: float = FPS):
        self.coils, self.noise, self.cap, self.fps = coils, noise, cap, fps
        self.rng = np.random.default_rng(seed)

    def cycle(self, gait: GaitCommand):
        """(frame times from the cycle's start, true A (n, 2), measured A (n, 2))."""
        duty = duty_table(gait, self.cap) / 1000.0
        a = np.empty_like(duty)
        for i, coil in enumerate(self.coils):
            if hasattr(coil, "follow"):
                a[:, i] = coil.follow(duty[:, i], 1e-3)
                continue
            for ms, d in enumerate(duty[:, i].tolist()):
                a[ms, i] = coil.step(d, 1e-3)
        t = np.arange(0.0, gait.period_ms / 1000.0, 1.0 / self.fps)
        true = a[np.clip(np.round(t * 1000).astype(int), 0, len(a) - 1)]
        return t, true, true + self.rng.normal(0.0, self.noise, true.shape)


def thermal_coils(power: tuple[float, float], tau: tuple[float, float],
                  spec: CoilSpec | None = None,
                  gain: tuple[float, float] = (1.0, 1.0)) -> list[ThermalCoil]:
    """The simulated board's default thermal coils with each side's electrical power, thermal
    time constant and SMA gain scaled."""
    coils = (spec or CoilSpec()).coils()
    out = []
    for coil, p, s, g in zip(coils, power, tau, gain, strict=True):
        assert isinstance(coil, ThermalCoil)
        out.append(replace(coil, resistance_ohm=coil.resistance_ohm / p,
                           heat_capacity_j_per_k=coil.heat_capacity_j_per_k * s,
                           gain=coil.gain * g))
    return out


def best_peak(coil: ThermalCoil, side: SideGait, limits: Limits, period_ms: int,
              cycles: int = 3) -> float:
    """The largest A the coil reaches under the board's ceilings: the duty cap at once (a
    20 ms ramp) from the side's start, on for the on-time limit (within the period), the
    duty lowered until the heat budget holds (as the controller does), over `cycles` cycles
    from cold (the peak of the last)."""
    on = min(limits.max_on_ms, period_ms - side.start_ms - 2)
    s = SideGait(side.start_ms, 20, on, 0, limits.duty_cap_permille)
    while s.duty_permille > 0 and not heat_ok(s, period_ms, limits.heat_permille):
        s = replace(s, duty_permille=int(s.duty_permille * 0.97))
    duty = duty_table(GaitCommand(period_ms, s, s), limits.duty_cap_permille)[:, 0] / 1000.0
    peak = 0.0
    for _ in range(cycles):
        peak = max(coil.step(d, 1e-3) for d in duty.tolist())
    return float(peak)


def loop(plant: CoilPlant, robot: RobotParams, gait: GaitCommand, target: ShapeTarget,
         cycles: int, closed: bool = True, body: Twin | None = None,
         moved: list[float] | None = None, **ilc) -> tuple[list[tuple], ShapeILC]:
    """Per cycle (true peak error per side, RMS of target - true A per side, the gait that
    ran), and the controller; with `body`, the displacement (mm) of that body driven by the
    true A over each cycle is appended to `moved`."""
    ctl = ShapeILC(robot, gait, target, Limits(plant.cap), **ilc)
    gaits = [gait] * cycles
    out = []
    for k in range(1, cycles + 1):
        g = gaits[k - 1]
        t, true, seen = plant.cycle(g)
        want = target.at(t)
        top = target.a.max(axis=0)
        if body is not None and moved is not None:
            t0_us = (k - 1) * g.period_ms * 1000
            before = body.foot_x_mm
            body.advance([(t0_us + int(round(ts * 1e6)), float(al), float(ar))
                          for ts, (al, ar) in zip(t, true, strict=True)]
                         + [(k * g.period_ms * 1000, float(true[-1, 0]), float(true[-1, 1]))])
            moved.append(body.foot_x_mm - before)
        out.append((np.abs(true.max(axis=0) - top) / top,
                    np.sqrt(np.mean((want - true) ** 2, axis=0)), g))
        if closed and k <= cycles - 2:
            sig = np.full(t.size, plant.noise)
            new = ctl.on_cycle(CycleResult(ev.CycleSummary(k, k, 0, 0, 0.0, 0.0, 0.0), g, t,
                                           seen[:, 0], seen[:, 1], sig, sig, 0, cycles - k))
            if new is not None:
                gaits[k + 1:] = [new] * (cycles - k - 1)
    return out, ctl


def twin_body(robot: RobotParams) -> Twin:
    """The simulated rig's body with its default hidden contact and friction (the scene's
    defaults, docs/twin.md), quasi-static: what the twin's foot does under a given A(t)."""
    hidden = hidden_params(robot, DEFAULT_HIDDEN["f_gnd_mm"], DEFAULT_HIDDEN["c_min_mm"],
                           DEFAULT_HIDDEN["mu_low_scale"], DEFAULT_HIDDEN["mu_high_scale"])
    return Twin(hidden, surrogate=load_surrogate(robot), motion="quasi-static")


def predicted_mm(robot: RobotParams, target: ShapeTarget) -> float:
    """The model's displacement per cycle for the target gait: the calibration's quasi-static
    model along the target's A(t) loop (the board's closed loop of shapes, cycle after
    cycle)."""
    loc = Locomotion(robot, load_surrogate(robot))
    t = np.append(target.t_s, target.period_s)
    a = np.vstack([target.a, target.a[:1]])
    return float(displacement_between(loc, t, a[:, 0], a[:, 1],
                                      np.array([0.0, target.period_s]))[0])


def closed_loop_rows(robot: RobotParams | None = None, quick: bool = False,
                     progress: Progress = SILENT, cycles: int = 8) -> list[dict]:
    """One row per side of each hidden setting (GRID; `quick`: the first of each family)."""
    robot = robot or RobotParams()
    gait = GaitCommand()
    lim = Limits()
    grid = [GRID[0], GRID[6]] if quick else GRID
    targets = {amp: ShapeTarget.default(robot, gait, amplitude=amp, lead_s=LEAD_S)
               for amp in {amp for _, amp in grid}}
    predicted = {amp: predicted_mm(robot, tg) for amp, tg in targets.items()}
    c0, c1 = DISPLACEMENT_CYCLES
    task = progress.task("closed loop", len(grid), "settings")
    rows = []
    try:
        for hidden, amp in grid:
            target = targets[amp]
            gains, powers, taus = zip(*hidden, strict=True)

            def coils(gains=gains, powers=powers, taus=taus):
                return thermal_coils(powers, taus, gain=gains)
            res, ctl = {}, None
            mm: dict[bool, list[float]] = {}
            for closed in (False, True):
                mm[closed] = []
                res[closed], c = loop(CoilPlant(coils()), robot, gait, target, cycles, closed,
                                      body=twin_body(robot), moved=mm[closed])
                ctl = c if closed else ctl
            assert ctl is not None
            reach = [best_peak(c, gait.sides[i], lim, gait.period_ms)
                     for i, c in enumerate(coils())]
            moved = {closed: float(np.mean(mm[closed][c0 - 1:c1]))
                     for closed in (False, True)}
            for side in (0, 1):
                top = float(target.a[:, side].max())
                duties = [r[2].sides[side].duty_permille for r in res[True]]
                rows.append({
                    "side": "left" if side == 0 else "right", "gain": gains[side],
                    "power": powers[side], "tau": taus[side], "target_peak": top,
                    "reachable": bool(reach[side] >= top), "best_peak": reach[side],
                    "peak_error_cycle3": float(res[True][2][0][side]),
                    "peak_error_cycle5": float(res[True][4][0][side]),
                    "rms_open_cycle5": float(res[False][4][1][side]),
                    "rms_closed_cycle5": float(res[True][4][1][side]),
                    "ratio": float(res[False][4][1][side] / res[True][4][1][side]),
                    "rms_closed_cycle8": float(res[True][-1][1][side]),
                    "ratio_cycle8": float(res[False][-1][1][side] / res[True][-1][1][side]),
                    "max_duty": max(duties), "last_duties": duties[-3:],
                    "frozen": any(s.frozen for s in ctl.steps),
                    "mm_predicted": predicted[amp], "mm_open": moved[False],
                    "mm_closed": moved[True]})
            task.advance()
    finally:
        task.close()
    return rows
