"""`inchworm-lab shape`: the body at one actuation."""

from __future__ import annotations

from ..studies.shape_report import shape_at
from ._common import add_output, add_robot, robot
from ._types import float_in, int_in


def register(sub) -> None:
    p = sub.add_parser("shape", help="the body shape, feet offset, CoM and contacts at one A",
                       description="Solve the arclength constraint for actuation A = "
                                   "(A_L, A_R) (paper eqs. 1-6, 11, 12) and report the shape.")
    p.add_argument("--a-left", type=float_in(0.0, 100.0), required=True, metavar="X",
                   help="left actuation amplitude A_L (paper units; 0.75 is the paper's max)")
    p.add_argument("--a-right", type=float_in(0.0, 100.0), required=True, metavar="Y",
                   help="right actuation amplitude A_R")
    p.add_argument("--points", type=int_in(2, 100_000), default=101,
                   help="curve samples in the output (default 101)")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    r = shape_at(robot(args), args.a_left, args.a_right, args.points)
    scale = "unbounded" if r.feasible_scale is None else f"{r.feasible_scale:.6g} x"
    text = (f"A = ({r.a_left:g}, {r.a_right:g}): feet distance {r.feet_distance_mm:.6f} mm "
            f"(delta-lambda {r.delta_lambda_mm:.6f} mm), CoM_x {r.com_x_mm:.6f} mm\n"
            f"feasible up to {scale} this actuation\n"
            + "\n".join(f"  contact {s.where:>10}: {s.start_mm:8.3f} - {s.end_mm:8.3f} mm, "
                        f"friction {s.friction}" for s in r.contact_segments))
    out.emit(r, text)
    return 0
