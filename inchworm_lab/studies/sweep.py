"""Sweeps: the model's displacement per cycle over a design of gaits and robots.

    cases = grid_design({"duty_permille": [600, 700, 800], "phase_ms": [1000, 2000]})
    result = sweep(robot, cases, "sweep.csv", tasks=SerialMap())   # or a DaskMap

A case is a set of values for named axes: the gait's and the robot calibration's numeric
fields (`robot_axes()`: contact, friction, actuator, shape). The gait is either the board's
command (`GAIT_AXES`, the arguments of `GaitCommand.symmetric`: both sides alike, one phase
apart; the default) or, with `ideal=True`, the paper's idealised trapezoid in A (`IDEAL_AXES`,
the fields of `model.gait.Trapezoid`). Each case is one call of `studies.simulate.simulate`, the
`simulate` command's own path (the command through the SMA response, then the shape-centric
model; or the trapezoid straight into the model, about 50x cheaper: a few legs instead of one
every 20 ms), so a sweep's row is what `simulate` prints for that gait and robot. A case the
model cannot run (a gait the board refuses, an actuation outside the feasible shapes, an
invalid robot) is a row with its error, not the end of the sweep.

The file is CSV, one row per case, the inputs beside the outputs, every float written as its
shortest round-trip repr (so a table read back is the table computed, bit for bit). Cases run in
chunks through the task map and each chunk is appended (and flushed to disk) as it completes, in
the cases' order: a sweep killed halfway leaves a file of whole chunks (a torn last line is
dropped), and the same sweep run again on it computes only the cases it lacks. The design (the
robot, the settings and a hash of the cases) is the file's first line, so a different sweep
cannot resume into it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..errors import InchwormError, UsageError
from ..model.command import GaitCommand
from ..model.gait import Trapezoid
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..store import load_surrogate
from .simulate import simulate
from .taskmap import SerialMap, TaskMap

#: the board gait's axes (GaitCommand.symmetric's arguments), integers, with their defaults
GAIT_AXES = {"period_ms": 12000, "rise_ms": 2000, "on_ms": 4000, "fall_ms": 0,
             "phase_ms": 2000, "duty_permille": 750}
#: the idealised trapezoid's axes (model.gait.Trapezoid's fields), with their defaults
IDEAL_AXES = {f.name: f.default for f in fields(Trapezoid)}
HEADER_TAG = "# inchworm-lab sweep "
OUTPUTS = ("ok", "error", "solver", "mean_mm_per_cycle", "mm_per_minute", "estimated_error_mm")


class SweepError(InchwormError, ValueError):
    """A sweep file that cannot be resumed or read."""


def robot_axes() -> tuple[str, ...]:
    """The robot calibration's numeric fields a sweep may vary."""
    return tuple(f.name for f in fields(RobotParams) if f.type in ("float", "int", float, int))


def _gait_axes(ideal: bool) -> dict:
    return IDEAL_AXES if ideal else GAIT_AXES


def _check_axes(names, ideal: bool = False) -> None:
    gait = _gait_axes(ideal)
    bad = sorted(set(names) - set(gait) - set(robot_axes()))
    if bad:
        other = _gait_axes(not ideal)
        hint = (f" ({', '.join(sorted(set(bad) & set(other)))}: a gait axis of the "
                f"{'command' if ideal else 'idealised trapezoid (--ideal)'})"
                if set(bad) & set(other) else "")
        raise UsageError(f"unknown sweep axis {', '.join(bad)}{hint}; gait axes: "
                         f"{', '.join(gait)}; robot axes: {', '.join(robot_axes())}")


def grid_design(axes: Mapping[str, Sequence[float]], ideal: bool = False
                ) -> list[dict[str, float]]:
    """Every combination of the axes' values (the last axis varies fastest)."""
    _check_axes(axes, ideal)
    if not axes or any(len(v) == 0 for v in axes.values()):
        raise UsageError("a grid needs at least one axis, each with at least one value")
    names = list(axes)
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(list(axes[n]) for n in names))]


def random_design(ranges: Mapping[str, tuple[float, float]], n: int, seed: int = 0,
                  ideal: bool = False) -> list[dict[str, float]]:
    """`n` cases drawn uniformly in the ranges (a command's axis rounded to whole ms or
    permille), reproducible from `seed`."""
    _check_axes(ranges, ideal)
    whole = set() if ideal else set(GAIT_AXES)
    if n < 1 or not ranges:
        raise UsageError("a random design needs at least one case and one axis range")
    for name, (lo, hi) in ranges.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise UsageError(f"range of {name}: {lo}..{hi} is not an interval")
    rng = np.random.default_rng(seed)
    draws = {name: rng.uniform(lo, hi, n) for name, (lo, hi) in ranges.items()}
    return [{name: (int(round(v[i])) if name in whole else float(v[i]))
             for name, v in draws.items()} for i in range(n)]


@dataclass(frozen=True)
class SweepCase:
    """What one task needs: the base robot, the case's values, the simulation settings."""

    index: int
    robot: RobotParams
    values: dict[str, float]
    cycles: int
    solver: str
    tol_mm: float
    ideal: bool = False


def case_inputs(case: SweepCase) -> tuple[GaitCommand | Trapezoid, RobotParams]:
    """The gait (the board's command, or the idealised trapezoid) and the robot of a case
    (the base robot with the case's fields)."""
    axes = _gait_axes(case.ideal)
    robot_changes = {k: v for k, v in case.values.items() if k not in axes}
    robot = case.robot.replace(**robot_changes)
    if case.ideal:
        return Trapezoid(**{k: case.values.get(k, d) for k, d in axes.items()}), robot
    gait = {k: int(case.values.get(k, d)) for k, d in axes.items()}
    for k in axes:
        if k in case.values and case.values[k] != gait[k]:
            raise UsageError(f"{k}={case.values[k]}: the command's axes take whole numbers")
    return GaitCommand.symmetric(**gait), robot


def run_case(case: SweepCase) -> dict:
    """One case's outputs (a top-level function of a picklable case: the task the map runs)."""
    try:
        gait, robot = case_inputs(case)
        if isinstance(gait, GaitCommand):
            command, ideal, period_s = gait, None, gait.period_ms / 1000.0
        else:
            command, ideal, period_s = None, gait, gait.period_s
        r = simulate(robot, command, ideal, cycles=case.cycles, solver=case.solver,
                     tol_mm=case.tol_mm)
    except InchwormError as e:
        return {"ok": False, "error": str(e).splitlines()[0], "solver": "",
                "mean_mm_per_cycle": math.nan, "mm_per_minute": math.nan,
                "estimated_error_mm": math.nan,
                **{f"cycle_{i + 1}_mm": math.nan for i in range(case.cycles)}}
    per = r.displacement_per_cycle_mm
    mean = float(np.mean(per))
    return {"ok": True, "error": "", "solver": r.solver, "mean_mm_per_cycle": mean,
            "mm_per_minute": mean * 60.0 / period_s,
            "estimated_error_mm": r.estimated_error_mm,
            **{f"cycle_{i + 1}_mm": float(v) for i, v in enumerate(per)}}


@dataclass
class SweepResult:
    path: Path
    cases: int
    computed: int           # cases computed by this call (the rest were in the file)
    failed: int             # cases whose row holds an error
    seconds: float
    workers: int
    columns: list[str]
    best: dict | None       # the row with the largest mean displacement per cycle
    best_per_minute: dict | None
    rows: list[dict] = field(repr=False, default_factory=list)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _parse(column: str, text: str, whole: set[str]):
    if column in ("error", "solver"):
        return text
    if column == "ok":
        return text == "1"
    if column == "case" or column in whole:
        return int(text)
    return float(text)


def _columns(axis_names: Sequence[str], cycles: int) -> list[str]:
    return (["case", *axis_names, *OUTPUTS]
            + [f"cycle_{i + 1}_mm" for i in range(cycles)])


def _design_line(robot: RobotParams, axis_names: Sequence[str], cases, cycles, solver,
                 tol_mm, ideal: bool) -> str:
    values = json.dumps([[c[n] for n in axis_names] for c in cases], separators=(",", ":"))
    spec = {"robot": robot.as_dict(), "gait": "ideal" if ideal else "command",
            "axes": list(axis_names), "cycles": cycles,
            "solver": solver, "tol_mm": tol_mm, "cases": len(cases),
            "cases_sha256": hashlib.sha256(values.encode()).hexdigest()}
    return HEADER_TAG + json.dumps(spec, sort_keys=True, separators=(",", ":"))


def read_sweep(path: str | Path) -> tuple[str, list[str], list[dict]]:
    """A sweep file's design line, columns and whole rows (a torn last line left out)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"{p}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SweepError(f"{p}: cannot read it as a sweep file ({e})") from None
    lines = text.split("\n")
    if len(lines) < 2 or not lines[0].startswith(HEADER_TAG):
        raise SweepError(f"{p}: not a sweep file written by inchworm-lab (no design line)")
    design = lines[0]
    try:
        ideal = json.loads(design[len(HEADER_TAG):]).get("gait") == "ideal"
    except (json.JSONDecodeError, AttributeError):
        raise SweepError(f"{p}: its design line is damaged") from None
    whole = {"direction"} if ideal else set(GAIT_AXES)
    columns = next(csv.reader([lines[1]]))
    rows = []
    complete = lines[2:-1]  # the text after the last newline is a torn line (or empty)
    for n, line in enumerate(complete, start=3):
        cells = next(csv.reader([line]))
        if len(cells) != len(columns):
            raise SweepError(f"{p}:{n}: {len(cells)} fields, the header has {len(columns)}")
        try:
            rows.append({c: _parse(c, v, whole) for c, v in zip(columns, cells,
                                                                strict=True)})
        except ValueError as e:
            raise SweepError(f"{p}:{n}: {e}") from None
    return design, columns, rows


def sweep(robot: RobotParams, cases: Sequence[Mapping[str, float]], path: str | Path,
          cycles: int = 2, solver: str = "quasi-static", tol_mm: float = 1e-3,
          tasks: TaskMap | None = None, progress: Progress = SILENT, chunk: int = 256,
          resume: bool = True, ideal: bool = False) -> SweepResult:
    """Run `cases` (from grid_design or random_design; `ideal` when their gait axes are the
    idealised trapezoid's) into the CSV at `path`, through `tasks` (serial by default),
    resuming from a file this same sweep left."""
    if not cases:
        raise UsageError("a sweep needs at least one case")
    if cycles < 1 or chunk < 1:
        raise UsageError("a sweep needs at least one cycle per case and one case per chunk")
    axis_names = list(cases[0])
    if any(list(c) != axis_names for c in cases):
        raise UsageError("every case of a sweep sets the same axes")
    _check_axes(axis_names, ideal)
    tasks = tasks or SerialMap()
    p = Path(path)
    columns = _columns(axis_names, cycles)
    design = _design_line(robot, axis_names, cases, cycles, solver, tol_mm, ideal)
    done: list[dict] = []
    if p.exists() and p.stat().st_size > 0:
        if not resume:
            raise UsageError(f"{p} exists (resume it, or choose another file)")
        old_design, old_columns, done = read_sweep(p)
        if old_design != design or old_columns != columns:
            raise UsageError(f"{p} holds another sweep (other cases, robot or settings): "
                             "choose another file to start this one")
        _rewrite(p, design, columns, done)  # drop a torn last line before appending
    else:
        _rewrite(p, design, columns, [])
    start = len(done)
    if [r["case"] for r in done] != list(range(start)):
        raise SweepError(f"{p}: its rows are not the sweep's first cases in order")
    todo = [SweepCase(i, robot, dict(cases[i]), cycles, solver, tol_mm, ideal)
            for i in range(start, len(cases))]
    t0 = time.perf_counter()
    bar = progress.task("sweep", len(cases), "cases")
    bar.update(start)
    prepare: _Prepare | None = _Prepare(robot)
    rows = list(done)
    try:
        for k in range(0, len(todo), chunk):
            part = todo[k:k + chunk]
            outs = tasks.map(run_case, part, SILENT, "sweep", prepare=prepare)
            prepare = None  # the workers keep what it built
            new = [{"case": c.index, **c.values, **o} for c, o in zip(part, outs, strict=True)]
            _append(p, columns, new)
            rows.extend(new)
            bar.advance(len(part))
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    ok = [r for r in rows if r["ok"]]
    best = max(ok, key=lambda r: r["mean_mm_per_cycle"], default=None)
    best_min = max(ok, key=lambda r: r["mm_per_minute"], default=None)
    return SweepResult(p, len(cases), len(todo), len(rows) - len(ok), seconds,
                       getattr(tasks, "workers", 1), columns, best, best_min, rows)


class _Prepare:
    """Load the base robot's surrogate (compiling the kernels on first use): once per worker."""

    def __init__(self, robot: RobotParams):
        self.robot = robot

    def __call__(self) -> None:
        load_surrogate(self.robot)


def _rows_text(columns: Sequence[str], rows: Sequence[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([_fmt(r[c]) for c in columns])
    return buf.getvalue()


def _rewrite(p: Path, design: str, columns: Sequence[str], rows: Sequence[dict]) -> None:
    tmp = p.with_name(p.name + ".part")
    head = io.StringIO()
    csv.writer(head, lineterminator="\n").writerow(columns)
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(design + "\n" + head.getvalue() + _rows_text(columns, rows))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)


def _append(p: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    with open(p, "a", encoding="utf-8", newline="") as fh:
        fh.write(_rows_text(columns, rows))
        fh.flush()
        os.fsync(fh.fileno())
