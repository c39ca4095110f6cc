"""`inchworm-lab prepare`: build once what the first run needs (surrogates, kernels)."""

from __future__ import annotations

from ..experiment.prepare import prepare
from ._common import add_output, add_robot, robot
from ._types import int_in


def register(sub) -> None:
    p = sub.add_parser(
        "prepare", help="build what the first run needs, once (surrogates, compiled kernels)",
        description="Build the robot's shape surrogate, its marker surrogate and the compiled "
                    "kernels (by a one-cycle dry run on the simulated rig) into the cache, so "
                    "that the first `inchworm-lab run` starts as fast as the next. Each step "
                    "is skipped when its product is cached: a second call says everything is "
                    "ready.")
    p.add_argument("--markers", type=int_in(3, 64), default=7,
                   help="the markers the runs will track (default 7)")
    p.add_argument("--force", action="store_true",
                   help="compile the kernels again (a dry run) even when they are cached")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    r = prepare(robot(args), args.markers, args.force, out.progress)
    lines = [f"  {s.name:<28} {'ready' if s.ready_before else 'built':<6} "
             f"{s.seconds:7.1f} s  {s.detail}" for s in r.steps]
    head = ("everything is ready" if r.ready_before else
            f"prepared in {r.seconds:.1f} s") + f" (cache: {r.cache})"
    out.emit(r, "\n".join([head, *lines, *(f"note: {n}" for n in r.notes)]))
    return 0
