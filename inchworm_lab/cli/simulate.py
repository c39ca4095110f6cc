"""`inchworm-lab simulate`: displacement per gait cycle from the shape-centric model."""

from __future__ import annotations

from ..jsonable import jsonable
from ..studies.sensitivity import sensitivity_grid
from ..studies.simulate import SOLVERS, simulate
from ..view.plots import plot_simulation
from ._common import add_gait, add_output, add_robot, robot, trapezoid
from ._types import figure_file, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser("simulate", help="predict displacement per gait cycle",
                       description="Simulate the robot under a trapezoid gait with the "
                                   "shape-centric model (quasi-static line integral or "
                                   "body-frame dynamics).")
    add_gait(p)
    p.add_argument("--cycles", type=int_in(1, 1000), default=3, help="gait cycles (default 3)")
    p.add_argument("--solver", choices=SOLVERS, default="auto",
                   help="auto picks quasi-static only where inertia is negligible at --tol")
    p.add_argument("--tol", type=float_in(1e-9, 10.0), default=1e-6, metavar="MM",
                   help="requested displacement accuracy in mm (default 1e-6, range "
                        "1e-9..10); sets the surrogate resolution and the solver choice")
    p.add_argument("--rtol", type=float_in(1e-13, 1e-2), default=1e-8,
                   help="ODE relative tolerance of the dynamic model (1e-13..1e-2)")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="save A(t) and the left-foot position (like the paper's Fig. 9)")
    p.add_argument("--sensitivity", action="store_true",
                   help="displacement per cycle over a grid of the paper's unstated "
                        "parameters (f_GND, c_min, friction rule, mu units)")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    params = robot(args)
    trap = trapezoid(args, params)
    if args.sensitivity:
        return _sensitivity(params, trap, out)
    r = simulate(params, trap, args.cycles, args.solver, args.tol, args.rtol,
                 samples_per_leg=8 if args.plot else 0, progress=out.progress)
    data = jsonable(r)
    if args.plot:
        data["plot"] = str(plot_simulation(r.trajectory, args.plot))
    text = (f"solver: {r.solver} ({'auto: ' if args.solver == 'auto' else ''}"
            f"{r.solver_reason})\n"
            "displacement per cycle: "
            + ", ".join(f"{v:.6f} mm" for v in r.displacement_per_cycle_mm)
            + f"  ({100 * r.displacement_per_cycle_body_lengths[-1]:.3f}% of the body length)\n"
            f"estimated error: {r.estimated_error_mm:.2g} mm (surrogate tolerance "
            f"{r.surrogate_tol_mm:.0e} mm)")
    out.emit(data, text)
    return 0


def _sensitivity(params, trap, out) -> int:
    r = sensitivity_grid(params, trap.gait(), progress=out.progress)
    head = (f"{'f_GND mm':>8} {'c_min mm':>8} {'rule':>14} {'mu units':>9} "
            f"{'QS mm':>8} {'dyn mm':>8} {'dyn %L':>7}")
    lines = [head, "-" * len(head)]
    lines += [f"{w.f_gnd_mm:8.2f} {w.c_min_mm:8.1f} {w.friction_rule:>14} {w.mu_units:>9} "
              f"{w.quasi_static_mm:8.3f} {w.dynamic_mm:8.3f} {100 * w.dynamic_body_lengths:7.2f}"
              for w in r.rows]
    lines.append(f"paper (Fig. 9, simulated): {r.paper_simulated_mm:g} mm = 12.0% of L; "
                 f"measured: {r.paper_measured_mm:g} mm = 13.2%")
    out.emit(r, "\n".join(lines))
    return 0
