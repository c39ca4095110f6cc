"""The best gait the board can run: within the firmware's waveform family (per side: start,
ramp, hold, fall, duty; and the period), through the robot's SMA response and locomotion
model, under the board's limits.

The search: scipy's differential evolution over ten continuous values (command_of: the
period; per side the pulse, fall, rise as shares of what the limits leave, and the duty; the
right side's start, so either side may lead), each candidate rounded to the whole ms and
permille the board takes, then a compass search from its best. The shares keep every
pulse within `max_on_ms`, a rest of `min_cool_ms` and the period by construction; a
candidate over the heat budget is penalised
by how far it is out, without running the model; the others are run through the SMA
response (model/command.py; the knots every KNOT_MS) and the quasi-static model over
`cycles` cycles from cold, and scored by the last cycle (the coils' heat carried from
cycle to cycle settles within two cycles for the nominal coils). Each
generation's candidates go through the task map (serial, or Dask), so the search scales out
as `sweep` does. The winner and the paper's gait are then re-run through `simulate`, the
same path as `inchworm-lab simulate` (knots every 20 ms, the model's error bound), and those
are the figures reported.

A robust design scores every candidate over robots drawn (Latin hypercube) in stated ranges
of uncertain parameters (the contact's f_GND and c_min, say) by their mean or their least
displacement. NOT DONE: drawing them from an identified posterior instead of ranges.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import differential_evolution

from ..board.protocol import AckError, GaitCommand, SideGait, check_next_gait
from ..board.sim import Limits
from ..errors import InchwormError, UsageError
from ..model.command import commanded_actuation
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.surrogate import load_surrogate
from ..progress import SILENT, Progress
from .simulate import simulate
from .taskmap import SerialMap, TaskMap

#: the A(t) knot spacing of the search (the reported figures use simulate's 20 ms)
KNOT_MS = 50
OBJECTIVES = ("cycle", "minute")
COMBINE = ("expected", "worst")
#: the search box's period (ms) and a fall's largest share of its pulse
PERIOD_MS = (4000, 20000)
FALL_SHARE = (0.0, 0.6)
#: a candidate the board refuses scores PENALTY plus its distance out (mm, never reached)
PENALTY = 1e3


@dataclass(frozen=True)
class GaitScore:
    """A gait's predicted displacement (mm) per cycle and per minute, by `simulate`."""

    command: dict
    per_cycle_mm: float
    per_minute_mm: float
    estimated_error_mm: float
    peak_a: tuple[float, float]
    #: over a robust design's robots: the mean and the least per cycle (mm), else None
    expected_mm: float | None = None
    worst_mm: float | None = None


@dataclass
class GaitDesign:
    """What optimize_gait found: the best gait and the paper's, scored alike."""

    objective: str
    best: GaitScore
    paper: GaitScore
    limits: dict
    evaluations: int
    generations: int
    seconds: float
    workers: int
    #: the best score after each generation (mm per cycle or per minute)
    history: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: a robust design's combination of its robots ("expected" or "worst")
    combine: str = "expected"

    @property
    def gain(self) -> float:
        """best / paper in the objective (a robust design's: its combined figure per cycle,
        over the period per minute)."""
        def value(s: GaitScore) -> float:
            combined = s.expected_mm if self.combine == "expected" else s.worst_mm
            per = s.per_cycle_mm if combined is None else combined
            return per if self.objective == "cycle" else per * 60000 / s.command["period_ms"]
        return value(self.best) / value(self.paper)

    def gait(self) -> GaitCommand:
        return GaitCommand.from_dict(self.best.command)


def _pulse_room(period_ms: float, limits: Limits) -> float:
    return max(200.0, min(limits.max_on_ms, period_ms - limits.min_cool_ms))


def command_of(x, limits: Limits) -> GaitCommand:
    """The board's gait from the search's values: the period, then per side the pulse (on +
    fall) as a share of what the limits leave, the fall's share of the pulse, the rise's share
    of the on time, the duty; and the right side's start as a share of its room (rounded as
    the board takes them). Only the heat budget can be violated by construction."""
    period = int(round(float(x[0])))
    room = _pulse_room(period, limits)
    sides = []
    for i, start_share in ((1, 0.0), (5, float(x[9]))):
        pulse = max(2, int(round(float(x[i]) * room)))
        fall = int(round(float(x[i + 1]) * pulse))
        on = max(1, pulse - fall)
        rise = max(1, int(round(float(x[i + 2]) * on)))
        start = int(round(start_share * max(0, period - on - fall)))
        sides.append(SideGait(start, rise, on, pulse - on if fall else 0,
                              int(round(float(x[i + 3])))))
    return GaitCommand(period, *sides)


def values_of(g: GaitCommand, limits: Limits) -> list[float]:
    """command_of's inverse (up to its rounding)."""
    room = _pulse_room(g.period_ms, limits)
    out: list[float] = [g.period_ms]
    for s in g.sides:
        pulse = s.on_ms + s.fall_ms
        out += [pulse / room, s.fall_ms / pulse, s.rise_ms / s.on_ms, s.duty_permille]
    r = g.right
    out.append(r.start_ms / max(1, g.period_ms - r.on_ms - r.fall_ms))
    return out


def refusal(g: GaitCommand, limits: Limits) -> float:
    """0 for a gait the board runs under `limits`, else how far out it is (ms / period, a
    positive number that grows with the violation)."""
    out = 0.0
    for s in g.sides:
        end = s.start_ms + s.on_ms + s.fall_ms
        out += max(0, end - g.period_ms) / g.period_ms
        out += max(0, s.on_ms + s.fall_ms - limits.max_on_ms) / g.period_ms
        out += max(0, limits.min_cool_ms - (g.period_ms - s.on_ms - s.fall_ms)) / g.period_ms
        out += max(0, s.duty_permille - limits.duty_cap_permille) / 1000.0
    if out == 0.0 and check_next_gait(g, limits.duty_cap_permille, limits.max_on_ms,
                                      limits.heat_permille) != AckError.OK:
        # over the heat budget: the mean duty's excess
        for s in g.sides:
            mean = (s.duty_permille * (s.on_ms - s.rise_ms / 2 + s.fall_ms / 2)) / g.period_ms
            out += max(0.0, mean - limits.heat_permille) / 1000.0 + 1e-3
    return out


@dataclass(frozen=True)
class Objective:
    """The score of one candidate (a picklable callable: the task the map runs). Lower is
    better: minus the displacement in the objective's unit; over several robots (a robust
    design) their mean ("expected") or their least ("worst")."""

    robot: RobotParams
    limits: Limits
    objective: str = "cycle"
    cycles: int = 2
    #: the robots a robust design scores against (empty: `robot` alone)
    robots: tuple[RobotParams, ...] = ()
    combine: str = "expected"

    def __call__(self, x) -> float:
        g = command_of(np.asarray(x), self.limits)
        out = refusal(g, self.limits)
        if out > 0 or not g.valid():
            return PENALTY + out
        try:
            per = [self.displacement_mm(g, r) for r in (self.robots or (self.robot,))]
        except InchwormError:                    # a shape outside the feasible domain
            return PENALTY
        per_cycle = float(np.mean(per)) if self.combine == "expected" else float(min(per))
        return -(per_cycle if self.objective == "cycle" else per_cycle * 60000 / g.period_ms)

    def displacement_mm(self, g: GaitCommand, robot: RobotParams | None = None) -> float:
        """The last cycle's quasi-static displacement (mm) from cold."""
        robot = robot or self.robot
        ca = commanded_actuation(g, self.cycles, robot, self.limits.duty_cap_permille,
                                 knot_ms=KNOT_MS)
        loc = _locomotion(robot)
        legs = ca.gait.legs()
        start = (self.cycles - 1) * g.period_ms / 1000.0
        last = [leg for leg in legs if leg.t0_s >= start - 1e-9]
        return 10.0 * sum(v for v, _ in loc.qs_legs(last))


_LOC: dict[RobotParams, Locomotion] = {}


def _locomotion(robot: RobotParams) -> Locomotion:
    """One Locomotion per robot and process (a Dask worker keeps its own)."""
    if robot not in _LOC:
        if len(_LOC) > 64:
            _LOC.clear()
        _LOC[robot] = Locomotion(robot, load_surrogate(robot))
    return _LOC[robot]


def robust_robots(robot: RobotParams, ranges: dict[str, tuple[float, float]], samples: int,
                  seed: int = 0) -> tuple[RobotParams, ...]:
    """`samples` robots with the `ranges`' fields drawn by Latin hypercube (the rest of
    `robot` kept): the uncertainty a robust design is scored over."""
    from scipy.stats import qmc
    if not ranges:
        return ()
    names = sorted(ranges)
    lo = np.array([ranges[k][0] for k in names], float)
    hi = np.array([ranges[k][1] for k in names], float)
    if samples < 2 or not np.all(hi > lo):
        raise UsageError("a robust design needs at least 2 samples and LO < HI on each range")
    u = qmc.LatinHypercube(d=len(names), seed=seed).random(samples)
    out = []
    for row in lo + u * (hi - lo):
        try:
            out.append(robot.replace(**{k: float(v) for k, v in zip(names, row, strict=True)}))
        except InchwormError as e:
            raise UsageError(f"a robust range gives an invalid robot: {e}") from None
    return tuple(out)


@dataclass(frozen=True)
class _Prepare:
    robots: tuple[RobotParams, ...]

    def __call__(self) -> None:
        for r in self.robots:
            _locomotion(r)


class _MapWorkers:
    """differential_evolution's `workers`: a map-like callable over the task map."""

    def __init__(self, tasks: TaskMap, robots: tuple[RobotParams, ...]):
        self.tasks, self.robots, self.calls = tasks, robots, 0

    def __call__(self, fn, xs):
        self.calls += 1
        return self.tasks.map(fn, [np.asarray(x) for x in xs],
                              prepare=_Prepare(self.robots) if self.calls == 1 else None)


def score(robot: RobotParams, g: GaitCommand, limits: Limits, cycles: int = 2,
          robots: tuple[RobotParams, ...] = ()) -> GaitScore:
    """A gait's figures by `simulate` (the last of `cycles` cycles from cold), and over a
    robust design's robots their mean and least."""
    def last(r: RobotParams):
        return simulate(r, g, cycles=cycles, solver="quasi-static",
                        duty_cap_permille=limits.duty_cap_permille)

    res = last(robot)
    per = float(res.displacement_per_cycle_mm[-1])
    peak = (float(max(res.actuation["a_left"])), float(max(res.actuation["a_right"])))
    expected = worst = None
    if robots:
        each = [float(last(r).displacement_per_cycle_mm[-1]) for r in robots]
        expected, worst = float(np.mean(each)), float(min(each))
    return GaitScore(asdict(g), per, per * 60000 / g.period_ms, float(res.estimated_error_mm),
                     peak, expected, worst)


def optimize_gait(robot: RobotParams, objective: str = "cycle", limits: Limits | None = None,
                  generations: int = 30, population: int = 8, seed: int = 0,
                  tasks: TaskMap | None = None, workers: int = 1,
                  progress: Progress = SILENT, local_rounds: int = 6,
                  robust: dict[str, tuple[float, float]] | None = None, robust_samples: int = 8,
                  combine: str = "expected") -> GaitDesign:
    """The gait that moves `robot` furthest per cycle (objective "cycle") or per minute
    ("minute") under the board's `limits` (the board's defaults unless given), starting the
    search from the paper's gait, then `local_rounds` of a compass search from the best
    (module docstring). With `robust` ({field: (lo, hi)}, e.g. the contact parameters' stated
    ranges) every candidate is scored over `robust_samples` robots drawn in those ranges, by
    their mean displacement (combine "expected") or their least ("worst")."""
    if objective not in OBJECTIVES:
        raise UsageError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if generations < 1 or population < 2:
        raise UsageError("give at least one generation and a population of at least 2")
    limits = limits or Limits()
    if not limits.valid():
        raise UsageError(f"limits beyond the firmware's ceilings: {limits}")
    paper_gait = GaitCommand()
    side = [(0.02, 1.0), FALL_SHARE, (0.02, 1.0), (0.0, limits.duty_cap_permille)]
    bounds = [PERIOD_MS, *side, *side, (0.0, 1.0)]
    if combine not in COMBINE:
        raise UsageError(f"combine must be one of {COMBINE}, got {combine!r}")
    robots = robust_robots(robot, robust or {}, robust_samples, seed)
    fn = Objective(robot, limits, objective, robots=robots, combine=combine)
    t0 = time.perf_counter()
    tasks = tasks or SerialMap()
    mapper = _MapWorkers(tasks, robots or (robot,))
    history: list[float] = []
    task = progress.task("optimize-gait", generations, "generations")
    unit = "mm/cycle" if objective == "cycle" else "mm/min"

    def callback(intermediate_result):
        history.append(-float(intermediate_result.fun))
        task.advance()
        task.describe(f"best {history[-1]:.3f} {unit}")

    x0 = np.clip(values_of(paper_gait, limits), [b[0] for b in bounds],
                 [b[1] for b in bounds])
    try:
        res = differential_evolution(fn, bounds, x0=x0, popsize=population,
                                     maxiter=generations, seed=seed, polish=False,
                                     updating="deferred", workers=mapper, tol=0.0,
                                     callback=callback, init="sobol")
    finally:
        task.close()
    x, fx, n_local = _compass(fn, res.x, float(res.fun), bounds, mapper, local_rounds)
    history.append(-fx)
    best = command_of(x, limits)
    notes = []
    if fx >= PENALTY:
        raise UsageError("no candidate gait the board would run moved the robot: widen the "
                         "limits or give more generations")
    scored_best = score(robot, best, limits, robots=robots)
    scored_paper = score(robot, paper_gait, limits, robots=robots)
    if robots:
        notes.append(f"robust design: each candidate scored by the {combine} displacement "
                     f"over {len(robots)} robots with " + ", ".join(
                         f"{k} in [{lo:g}, {hi:g}]"
                         for k, (lo, hi) in sorted((robust or {}).items())))
    elif fn.objective == "cycle" and scored_best.per_cycle_mm < scored_paper.per_cycle_mm:
        notes.append("the search did not beat the paper's gait: more --generations")
    return GaitDesign(objective, scored_best, scored_paper, asdict(limits),
                      int(res.nfev) + n_local, len(history) - 1, time.perf_counter() - t0,
                      workers, history, notes, combine)


def _compass(fn, x, fx: float, bounds, mapper, rounds: int):
    """A compass search from the evolution's best (the score is piecewise constant in the
    rounded ms and permille, so a gradient sees nothing): each round tries +- a step on every
    value (one batch through the task map), moves to the best improvement or halves the
    steps. Returns the point, its score and the evaluations made."""
    lo, hi = np.array([b[0] for b in bounds], float), np.array([b[1] for b in bounds], float)
    step = 0.1 * (hi - lo)
    x = np.asarray(x, float)
    n = 0
    for _ in range(rounds):
        trials = [np.clip(x + sign * step[i] * np.eye(x.size)[i], lo, hi)
                  for i in range(x.size) for sign in (1, -1)]
        scores = mapper(fn, trials)
        n += len(trials)
        k = int(np.argmin(scores))
        if scores[k] < fx:
            x, fx = trials[k], float(scores[k])
        else:
            step = step / 2
    return x, fx, n

