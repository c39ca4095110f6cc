"""`inchworm-lab sweep`: the model over a grid or a random design of gaits and robots."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ..errors import UsageError
from ..jsonable import jsonable
from ..studies.simulate import SOLVERS
from ..studies.sweep import GAIT_AXES, IDEAL_AXES, grid_design, random_design, robot_axes, sweep
from ._common import add_output, add_robot, add_task_map, robot, task_map_of
from ._types import float_in, int_in, output_file


def register(sub) -> None:
    p = sub.add_parser(
        "sweep", help="displacement per cycle over a design of gaits and robots",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the model (the `simulate` command's path) for every case of a design "
                    "and write one CSV row per case, the inputs beside the outputs.\n\n"
                    "  grid:   --grid duty_permille=600,700,800 --grid phase_ms=1000:3000:5\n"
                    "  random: --random 1000 --range duty_permille=500:900 --range "
                    "f_gnd_cm=0.02:0.1\n\n"
                    "Axes: the board command's " + ", ".join(GAIT_AXES) + " (whole numbers), "
                    "or with --ideal the idealised trapezoid's " + ", ".join(IDEAL_AXES) + "; "
                    "and the robot calibration's " + ", ".join(robot_axes()) + ".\n\n"
                    "Rows are written as each chunk of cases completes; run the same sweep "
                    "again on its file to finish one that was stopped (only the missing cases "
                    "are computed). --workers N / --scheduler run it on Dask with results "
                    "identical to serial.")
    p.add_argument("--grid", action="append", default=[], metavar="AXIS=V1,V2,..|LO:HI:N",
                   help="a grid axis: its values, or N values from LO to HI (repeat for more "
                        "axes; every combination is a case)")
    p.add_argument("--random", type=int_in(1, 10_000_000), default=None, metavar="N",
                   help="N cases drawn uniformly in the --range axes instead of a grid")
    p.add_argument("--range", action="append", default=[], metavar="AXIS=LO:HI",
                   help="a random design's axis and its interval (repeat for more)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0,
                   help="the random design's seed (default 0)")
    p.add_argument("--ideal", action="store_true",
                   help="the gait axes are the idealised trapezoid's in A (about 50x cheaper "
                        "per case than a command through the SMA response)")
    p.add_argument("--cycles", type=int_in(1, 100), default=2,
                   help="gait cycles per case (default 2; the mean per cycle is reported)")
    p.add_argument("--solver", choices=SOLVERS, default="quasi-static",
                   help="the model of each case (default quasi-static; auto adds the dynamic "
                        "model and keeps the quasi-static one where inertia changes it by "
                        "less than --tol)")
    p.add_argument("--tol", type=float_in(1e-9, 10.0), default=1e-3, metavar="MM",
                   help="requested displacement accuracy in mm (default 1e-3)")
    p.add_argument("--out", type=output_file, default="sweep.csv", metavar="CSV",
                   help="the table (default sweep.csv); an existing one of the same sweep is "
                        "resumed")
    p.add_argument("--overwrite", action="store_true",
                   help="start the sweep afresh even when --out holds one")
    p.add_argument("--chunk", type=int_in(1, 100_000), default=256, metavar="N",
                   help="cases per written chunk (default 256)")
    add_task_map(p)
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def _values(axis: str, text: str, interval_only: bool) -> list[float]:
    if ":" in text:
        parts = text.split(":")
        try:
            nums = [float(v) for v in parts]
        except ValueError:
            raise UsageError(f"{axis}={text}: LO:HI{'' if interval_only else ':N'} are "
                             "numbers") from None
        if interval_only and len(nums) == 2:
            return nums
        if not interval_only and len(nums) == 3 and nums[2] >= 1 and nums[2] == int(nums[2]):
            return np.linspace(nums[0], nums[1], int(nums[2])).tolist()
        raise UsageError(f"{axis}={text}: give {'LO:HI' if interval_only else 'LO:HI:N'}")
    if interval_only:
        raise UsageError(f"{axis}={text}: a --range is LO:HI")
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{axis}={text}: values are numbers separated by commas") from None


def _axes(specs: list[str], interval_only: bool, whole: set[str]) -> dict:
    axes: dict = {}
    for spec in specs:
        name, sep, text = spec.partition("=")
        if not sep or not name:
            raise UsageError(f"{spec!r}: write AXIS=VALUES")
        if name in axes:
            raise UsageError(f"axis {name} given twice")
        vals = _values(name, text, interval_only)
        if any(not math.isfinite(v) for v in vals):
            raise UsageError(f"{spec}: values must be finite")
        if name in whole and not interval_only:
            if any(v != round(v) for v in vals):
                raise UsageError(f"{spec}: {name} takes whole numbers")
            vals = [int(round(v)) for v in vals]
        axes[name] = vals
    return axes


def run(args, out) -> int:
    whole = set() if args.ideal else set(GAIT_AXES)
    if args.random is None:
        if args.range:
            raise UsageError("--range sets a random design's axes: give --random N too")
        if not args.grid:
            raise UsageError("give the design: --grid AXIS=VALUES (repeatable), or --random N "
                             "with --range AXIS=LO:HI")
        cases = grid_design(_axes(args.grid, False, whole), ideal=args.ideal)
    else:
        if args.grid:
            raise UsageError("a design is a --grid or --random, not both")
        ranges = {k: (v[0], v[1]) for k, v in _axes(args.range, True, whole).items()}
        cases = random_design(ranges, args.random, args.seed, ideal=args.ideal)
    if args.overwrite and args.out.exists():
        args.out.unlink()
    params = robot(args)
    with task_map_of(args) as tasks:
        r = sweep(params, cases, args.out, args.cycles, args.solver, args.tol, tasks,
                  out.progress, args.chunk, ideal=args.ideal)
    out.emit(jsonable(r), _text(r))
    return 0


def _case_line(label: str, row: dict | None, axes: list[str]) -> str:
    if row is None:
        return f"{label}: none (every case failed)"
    vals = ", ".join(f"{a}={row[a]:g}" for a in axes)
    return (f"{label}: case {row['case']} ({vals}): {row['mean_mm_per_cycle']:.4f} mm/cycle, "
            f"{row['mm_per_minute']:.3f} mm/min")


def _text(r) -> str:
    axes = [c for c in r.columns[1:] if c not in ("ok", "error", "solver", "mean_mm_per_cycle",
                                                   "mm_per_minute", "estimated_error_mm")
            and not c.startswith("cycle_")]
    workers = f"{r.workers} worker{'s' if r.workers != 1 else ''}"
    done = (f"{r.computed} computed in {r.seconds:.1f} s, "
            f"{r.computed / max(r.seconds, 1e-9):.1f} cases/s on {workers}"
            if r.computed else "none left to compute")
    lines = [f"{r.cases} cases -> {r.path} ({done}"
             + (f"; {r.cases - r.computed} were in the file" if r.computed < r.cases else "")
             + ")"]
    if r.failed:
        first = next(row for row in r.rows if not row["ok"])
        lines.append(f"{r.failed} cases could not be run (their rows hold the error), e.g. "
                     f"case {first['case']}: {first['error']}")
    lines.append(_case_line("most per cycle", r.best, axes))
    lines.append(_case_line("most per minute", r.best_per_minute, axes))
    return "\n".join(lines)
