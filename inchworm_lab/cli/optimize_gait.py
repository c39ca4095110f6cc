"""`inchworm-lab optimize-gait`: the best gait the board can run, per cycle or per minute."""

from __future__ import annotations

import argparse

import numpy as np

from ..board.gait_file import gait_toml_text
from ..board.sim import Limits
from ..errors import UsageError
from ..jsonable import jsonable
from ..studies.optimize_gait import COMBINE, OBJECTIVES, optimize_gait
from ._common import add_output, add_robot, add_task_map, robot, task_map_of
from ._types import int_in, output_file, refuse_existing


def register(sub) -> None:
    p = sub.add_parser(
        "optimize-gait", help="the gait that moves the robot furthest under the board's limits",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Search the firmware's waveform family (per side: start, ramp, hold, fall, "
                    "duty; and the period) for the gait the model predicts moves the robot "
                    "furthest per cycle (or per minute), through each coil's SMA response and "
                    "the quasi-static model, within the board's limits (duty cap, longest "
                    "pulse, rest between pulses, heat budget). Differential evolution from "
                    "the paper's gait; the winner and the paper's gait are scored alike by "
                    "`simulate`'s path. Writes a gait file that `run --gait` and `board "
                    "run-gait` accept, and a closed-loop target (the A(t) the model says the "
                    "gait makes) for `run --closed-loop --target`.\n\n"
                    "  inchworm-lab optimize-gait --out optimised.toml --target target.toml")
    p.add_argument("--objective", choices=OBJECTIVES, default="cycle",
                   help="displacement per cycle (default) or per minute")
    p.add_argument("--generations", type=int_in(1, 10_000), default=30,
                   help="generations of the search (default 30; each is --population x 10 "
                        "model runs, about 0.15 s each here)")
    p.add_argument("--population", type=int_in(2, 100), default=8,
                   help="population per search dimension (default 8)")
    p.add_argument("--local-rounds", type=int_in(0, 100), default=6, metavar="N",
                   help="rounds of the compass search from the evolution's best (default 6; "
                        "20 model runs each)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0, help="the search's seed")
    p.add_argument("--duty-cap", type=int_in(1, 900), default=Limits().duty_cap_permille,
                   metavar="PERMILLE", help="the board's duty cap (default its default, 800)")
    p.add_argument("--max-on", type=int_in(100, 8000), default=Limits().max_on_ms,
                   metavar="MS", help="the board's longest pulse (default 6000 ms)")
    p.add_argument("--heat", type=int_in(1, 600), default=Limits().heat_permille,
                   metavar="PERMILLE", help="the board's heat budget, mean duty (default 500)")
    g = p.add_argument_group("a robust design (scored over uncertain robot parameters)")
    g.add_argument("--robust", action="append", default=[], metavar="FIELD=LO:HI",
                   help="a calibration field whose value is uncertain within [LO, HI], e.g. "
                        "f_gnd_cm=0.02:0.1 (repeatable)")
    g.add_argument("--robust-samples", type=int_in(2, 1000), default=8, metavar="N",
                   help="robots drawn in the ranges (Latin hypercube; default 8)")
    g.add_argument("--robust-combine", choices=COMBINE, default="expected",
                   help="score by the robots' mean displacement (default) or their least")
    p.add_argument("--out", type=output_file, default=None, metavar="TOML",
                   help="write the best gait as a gait file")
    p.add_argument("--target", type=output_file, default=None, metavar="TOML",
                   help="write the A(t) the model predicts for it as a closed-loop target")
    p.add_argument("--overwrite", action="store_true", help="replace existing --out/--target")
    add_task_map(p)
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    refuse_existing(args.out, args.overwrite, "--out")
    refuse_existing(args.target, args.overwrite, "--target")
    params = robot(args)
    limits = Limits(duty_cap_permille=args.duty_cap, max_on_ms=args.max_on,
                    heat_permille=args.heat)
    robust = dict(_range(t) for t in args.robust)
    if len(robust) != len(args.robust):
        raise UsageError("a --robust field is given twice")
    with task_map_of(args) as tasks:
        d = optimize_gait(params, args.objective, limits, args.generations, args.population,
                          args.seed, tasks, args.workers or 1, out.progress,
                          args.local_rounds, robust, args.robust_samples,
                          args.robust_combine)
    data = jsonable(d)
    g = d.gait()
    if args.out:
        args.out.write_text(gait_toml_text(g, (
            f"inchworm-lab optimize-gait --objective {args.objective}: predicted "
            f"{d.best.per_cycle_mm:.4f} mm/cycle, {d.best.per_minute_mm:.3f} mm/min "
            f"(the paper's gait {d.paper.per_cycle_mm:.4f} mm/cycle)")), encoding="utf-8")
        data["gait_file"] = str(args.out)
    if args.target:
        from ..experiment.ilc import ShapeTarget
        from ..model.command import commanded_actuation
        ca = commanded_actuation(g, 2, params, limits.duty_cap_permille)
        period = g.period_ms / 1000.0
        t = np.arange(0.0, period + 1e-9, 0.05)
        a = np.column_stack([np.interp(t + period, ca.gait.t_s, x)
                             for x in (ca.gait.a_left, ca.gait.a_right)])
        target = ShapeTarget(period, t, a, "optimize-gait: the nominal coils' A(t) under the "
                             "optimised gait (second cycle)")
        args.target.write_text(target.to_toml_text(), encoding="utf-8")
        data["target_file"] = str(args.target)
    out.emit(data, _text(d, data))
    return 0


def _range(text: str) -> tuple[str, tuple[float, float]]:
    name, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    try:
        if not (sep and sep2 and name):
            raise ValueError
        return name, (float(lo), float(hi))
    except ValueError:
        raise UsageError(f"--robust {text!r}: write FIELD=LO:HI with numbers") from None


def _side(s: dict) -> str:
    return (f"start {s['start_ms']} ms, ramp {s['rise_ms']} ms, on {s['on_ms']} ms, fall "
            f"{s['fall_ms']} ms, duty {s['duty_permille']} permille")


def _text(d, data) -> str:
    b, p = d.best, d.paper
    lines = [f"best gait ({d.objective}): period {b.command['period_ms']} ms",
             f"  left:  {_side(b.command['left'])}",
             f"  right: {_side(b.command['right'])}",
             f"predicted: {b.per_cycle_mm:.4f} mm/cycle, {b.per_minute_mm:.3f} mm/min "
             f"(peak A {b.peak_a[0]:.3f} / {b.peak_a[1]:.3f}; model error ±"
             f"{b.estimated_error_mm:.1e} mm)",
             f"the paper's gait: {p.per_cycle_mm:.4f} mm/cycle, {p.per_minute_mm:.3f} mm/min",
             *([f"over the robust design's robots: best {b.expected_mm:.4f} mm/cycle "
                f"expected, {b.worst_mm:.4f} worst; the paper's {p.expected_mm:.4f} / "
                f"{p.worst_mm:.4f}"] if b.expected_mm is not None else []),
             f"gain over the paper's gait: {d.gain:.3f}x in the objective",
             f"search: {d.evaluations} model runs, {d.generations} generations, "
             f"{d.seconds:.0f} s"]
    lines += [f"note: {n}" for n in d.notes]
    for k, label in (("gait_file", "gait file"), ("target_file", "closed-loop target")):
        if k in data:
            lines.append(f"{label}: {data[k]}")
    return "\n".join(lines)
