"""The closed loop against open loop on coils that are not the controller's model.

    inchworm-lab bench closed-loop [--quick]

Each row is one hidden setting of the simulated board's thermal coils (board/coils.py: a wire
heated by the duty's electrical power, Newton cooling, a martensite fraction with separate
heating and cooling windows; the controller models a first-order lag): each side's electrical
power scaled (its resistance; -40 % to +40 %) and its thermal time constant scaled (its heat
capacity; x0.5 to x2). The coils run the board's duty millisecond by millisecond; the camera
is modelled by sampling A at 30 fps with Gaussian noise of the fit's typical sigma (0.004);
the controller's gait after cycle k runs from cycle k + 2, as on the board. For each side:
the peak's relative error at cycle 3 (the first cycle the controller changed), the RMS error
of A(t) against the target at cycle 5 in open and in closed loop, their ratio (and at cycle 8,
after a controller that froze has had its best command back), and whether
the coil can reach the target at all under the duty cap. The target is the default one
(ilc.ShapeTarget.default), starting LEAD_S after each side's command (the wire's dead time:
without the lead the side that starts at the cycle's start could not be driven earlier).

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
from ..experiment.ilc import Limits, ShapeILC, ShapeTarget
from ..model.command import GaitCommand, duty_table
from ..model.params import RobotParams
from ..progress import SILENT, Progress

FPS = 30.0
NOISE = 0.004
#: the target starts this long after each side's command: the thermal wire starts to move
#: about 2.3 s after a 2 s ramp from cold begins (it must warm to its transformation)
LEAD_S = 2.5
#: (power scale, time-constant scale) per side, left then right
GRID = [((p1, t1), (p2, t2)) for (p1, p2) in ((0.6, 1.4), (1.4, 0.6), (1.0, 1.0))
        for (t1, t2) in ((1.0, 1.0), (0.5, 2.0), (2.0, 0.5), (0.5, 0.5))]


class CoilPlant:
    """Two coils (anything with `step(duty, dt_s) -> A`, or `follow(duties, dt_s) -> A's`)
    driven as the board drives them, a duty per ms, and sampled as the camera samples them."""

    def __init__(self, coils, noise: float = NOISE, seed: int = 0, cap: int = 800):
        self.coils, self.noise, self.cap = coils, noise, cap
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
        t = np.arange(0.0, gait.period_ms / 1000.0, 1.0 / FPS)
        true = a[np.clip(np.round(t * 1000).astype(int), 0, len(a) - 1)]
        return t, true, true + self.rng.normal(0.0, self.noise, true.shape)


def thermal_coils(power: tuple[float, float], tau: tuple[float, float],
                  spec: CoilSpec | None = None) -> list[ThermalCoil]:
    """The simulated board's default thermal coils with each side's electrical power and
    thermal time constant scaled."""
    coils = (spec or CoilSpec()).coils()
    out = []
    for coil, p, s in zip(coils, power, tau, strict=True):
        assert isinstance(coil, ThermalCoil)
        out.append(replace(coil, resistance_ohm=coil.resistance_ohm / p,
                           heat_capacity_j_per_k=coil.heat_capacity_j_per_k * s))
    return out


def _reach(coil, cap: int) -> float:
    """The A a coil settles at under the duty cap held (the most it can give)."""
    for _ in range(600):
        a = coil.step(cap / 1000.0, 1.0)  # exact for a held duty: 10 minutes at the cap
    return float(a)


def loop(plant: CoilPlant, robot: RobotParams, gait: GaitCommand, target: ShapeTarget,
         cycles: int, closed: bool = True, **ilc) -> tuple[list[tuple], ShapeILC]:
    """Per cycle (true peak error per side, RMS of target - true A per side, the gait that
    ran), and the controller."""
    ctl = ShapeILC(robot, gait, target, Limits(plant.cap), **ilc)
    gaits = [gait] * cycles
    out = []
    for k in range(1, cycles + 1):
        g = gaits[k - 1]
        t, true, seen = plant.cycle(g)
        want = target.at(t)
        top = target.a.max(axis=0)
        out.append((np.abs(true.max(axis=0) - top) / top,
                    np.sqrt(np.mean((want - true) ** 2, axis=0)), g))
        if closed and k <= cycles - 2:
            sig = np.full(t.size, plant.noise)
            new = ctl.on_cycle(CycleResult(ev.CycleSummary(k, k, 0, 0, 0.0, 0.0, 0.0), g, t,
                                           seen[:, 0], seen[:, 1], sig, sig, 0, cycles - k))
            if new is not None:
                gaits[k + 1:] = [new] * (cycles - k - 1)
    return out, ctl


def closed_loop_rows(robot: RobotParams | None = None, quick: bool = False,
                     progress: Progress = SILENT) -> list[dict]:
    robot = robot or RobotParams()
    gait = GaitCommand()
    target = ShapeTarget.default(robot, gait, lead_s=LEAD_S)
    grid = GRID[:3] if quick else GRID
    task = progress.task("closed loop", len(grid), "settings")
    rows = []
    try:
        for (p1, t1), (p2, t2) in grid:
            res = {}
            for closed in (False, True):
                plant = CoilPlant(thermal_coils((p1, p2), (t1, t2)))
                res[closed], ctl = loop(plant, robot, gait, target, 8, closed)
            reach = [_reach(c, plant.cap) for c in thermal_coils((p1, p2), (t1, t2))]
            for side, (p, t) in enumerate(((p1, t1), (p2, t2))):
                rows.append({
                    "side": "left" if side == 0 else "right", "power": p, "tau": t,
                    "reachable": bool(reach[side] >= target.a[:, side].max()),
                    "peak_error_cycle3": float(res[True][2][0][side]),
                    "rms_open_cycle5": float(res[False][4][1][side]),
                    "rms_closed_cycle5": float(res[True][4][1][side]),
                    "ratio": float(res[False][4][1][side] / res[True][4][1][side]),
                    "rms_closed_cycle8": float(res[True][7][1][side]),
                    "ratio_cycle8": float(res[False][7][1][side] / res[True][7][1][side]),
                    "frozen": any(s.frozen for s in ctl.steps)})
            task.advance()
    finally:
        task.close()
    return rows
