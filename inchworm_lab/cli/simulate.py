"""`inchworm-lab simulate`: displacement per gait cycle from the shape-centric model."""

from __future__ import annotations

from ..errors import UsageError
from ..jsonable import jsonable
from ..model.friction import LAWS, law_named
from ..model.gait import Trapezoid
from ..studies.sensitivity import sensitivity_grid
from ..studies.simulate import SOLVERS, simulate
from ..view.plots import plot_simulation
from ._common import (
    add_command,
    add_gait,
    add_output,
    add_robot,
    add_task_map,
    command_gait,
    robot,
    task_map_of,
    trapezoid,
)
from ._types import figure_file, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="predict displacement per gait cycle",
        description="Predict the displacement per gait cycle from what the board commands: "
                    "the gait's duty, millisecond by millisecond, through each coil's SMA "
                    "response (the robot calibration's sma_model: the heating and cooling "
                    "lag, or the thermal model with hysteresis `identify` fits; its sma_* and "
                    "gain_* fields) into A(t), then the shape-centric model, quasi-static "
                    "(the paper's assumption) and dynamic side by side. --ideal drives the "
                    "model with the paper's idealised trapezoid in A instead.")
    add_command(p)
    p.add_argument("--duty-cap", type=int_in(0, 1000), default=800, metavar="PERMILLE",
                   help="the board's duty limit (default 800, the firmware's)")
    p.add_argument("--ideal", action="store_true",
                   help="drive the model with the idealised trapezoid in A (--amplitude, "
                        "--fall-time) instead of the command through the SMA response")
    add_gait(p)
    p.add_argument("--cycles", type=int_in(1, 1000), default=3, help="gait cycles (default 3)")
    p.add_argument("--friction-law", choices=tuple(LAWS), default=None,
                   help="viscous (the paper's, force ~ velocity) or coulomb (rate-independent,"
                        " force ~ normal load); default: the robot calibration's")
    p.add_argument("--solver", choices=SOLVERS, default="auto",
                   help="which model is the result: auto takes the quasi-static one where "
                        "inertia changes it by less than --tol (both are computed); "
                        "quasi-static skips the dynamic model")
    p.add_argument("--tol", type=float_in(1e-9, 10.0), default=1e-3, metavar="MM",
                   help="requested displacement accuracy in mm (default 1e-3, range "
                        "1e-9..10); sets the solver choice, the ODE tolerance and the "
                        "surrogate resolution")
    p.add_argument("--rtol", type=float_in(1e-13, 1e-2), default=None,
                   help="ODE relative tolerance of the dynamic model (1e-13..1e-2; default "
                        "from --tol)")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="save A(t) and the left-foot position (like the paper's Fig. 9)")
    p.add_argument("--sensitivity", action="store_true",
                   help="displacement per cycle over a grid of the paper's unstated "
                        "parameters (f_GND, c_min, friction rule, mu units)")
    add_task_map(p)
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    params = robot(args)
    if args.friction_law:
        params = params.replace(friction_law=args.friction_law)
    if args.sensitivity:
        with task_map_of(args) as tasks:
            return _sensitivity(params, trapezoid(args, params), out, tasks)
    if args.workers is not None or args.scheduler is not None:
        raise UsageError("--workers and --scheduler spread the cases of --sensitivity; one "
                         "simulation runs in this process")
    if args.ideal:
        if args.gait is not None:
            raise UsageError("--ideal drives the model with the trapezoid options; a --gait "
                             "file is a board command (leave out --ideal)")
        command, ideal = None, trapezoid(args, params)
    else:
        if args.amplitude is not None:
            raise UsageError("--amplitude sets the idealised A(t) (with --ideal); the "
                             "command's amplitude is its --duty")
        command, ideal = command_gait(args), None
    r = simulate(params, command, ideal, args.cycles, args.solver, args.tol, args.rtol,
                 args.duty_cap, samples_per_leg=8 if args.plot else 0, progress=out.progress)
    data = jsonable(r)
    if args.plot:
        data["plot"] = str(plot_simulation(r.trajectory, args.plot,
                                           r.displacement_per_cycle_mm))
    out.emit(data, _text(r))
    return 0


def _cycles(mm: list[float]) -> str:
    return ", ".join(f"{v:.4f}" for v in mm) + " mm"


def _text(r) -> str:
    act = r.actuation
    if r.gait_source == "command":
        c = r.command
        sma = act["sma"]
        how = (f"thermal model, time constants {sma['tau_s'][0]:g} / {sma['tau_s'][1]:g} s"
               if sma.get("model") == "thermal" else
               f"heating {sma['tau_heat_s']:g} s, cooling {sma['tau_cool_s']:g} s")
        src = (f"gait: the board's command (duty {c['left']['duty_permille']}/"
               f"{c['right']['duty_permille']} permille, cap {c['duty_cap_permille']}) "
               f"through the SMA response ({how}): A peaks at {act['peak'][0]:.3f} / "
               f"{act['peak'][1]:.3f}")
    else:
        src = (f"gait: idealised trapezoid in A (amplitude {r.ideal['amplitude']:g}, fall "
               f"{r.ideal['fall_time_s']:g} s)")
    qs, dyn = r.quasi_static, r.dynamic
    lines = [src,
             f"quasi-static (inertia neglected, the paper's assumption, Sec. III-B): "
             f"{_cycles(qs.displacement_per_cycle_mm)}  "
             f"({100 * qs.displacement_per_cycle_body_lengths[-1]:.2f}% of L)"]
    law = law_named(r.friction_law)
    inertia = law.describe_inertia(r.mass_g, r.time_constant_s)
    if dyn is not None:
        lines.append(f"dynamic ({inertia}): {_cycles(dyn.displacement_per_cycle_mm)}  "
                     f"({100 * dyn.displacement_per_cycle_body_lengths[-1]:.2f}% of L)")
    else:
        lines.append(f"dynamic: not computed (--solver quasi-static; {inertia})")
    holds = r.solver_reason.startswith("quasi") or "within --tol" in r.solver_reason
    lines.append("the paper's assumption " + ("holds here: inertia is negligible at --tol"
                                              if holds else
                                              "does not hold for this mass and friction: "
                                              "the dynamic figure is the model's prediction"))
    lines.append(f"the result: {r.solver} ({'auto: ' if r.solver_requested == 'auto' else ''}"
                 f"{r.solver_reason}); computation error <= {r.estimated_error_mm:.2g} mm "
                 "per cycle")
    lines += [f"note: {w}" for w in (dyn.warnings if dyn is not None else [])]
    if r.estimated_error_mm > r.tol_mm:
        lines.append(f"note: that is more than --tol {r.tol_mm:.2g} mm"
                     + (law.dynamic_accuracy_note if r.solver == "dynamic" else ""))
    return "\n".join(lines)


def _sensitivity(params, trap: Trapezoid, out, tasks) -> int:
    r = sensitivity_grid(params, trap.gait(), progress=out.progress, tasks=tasks)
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
