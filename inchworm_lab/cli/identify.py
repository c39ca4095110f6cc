"""`inchworm-lab identify`: a robot calibration learned from recorded sessions (the actuator,
contact and friction)."""

from __future__ import annotations

from ..store import write_robot
from ..studies.identify import identify, plot_identification
from ._common import add_output, robot
from ._types import existing_file, figure_file, int_in, output_file, refuse_existing


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="learn the robot's SMA response, contact and friction from recorded sessions",
        description="Fit the SMA coils' response to what the camera measured in recorded "
                    "sessions: for each side, the commanded duty (the board's telemetry, "
                    "else the gait) against the fitted A(t) with its σ. Two models are "
                    "fitted, the calibration's first-order lag and a thermal model with "
                    "hysteresis (a temperature with Newton cooling and a transformation "
                    "fraction with separate heating and cooling windows), compared on "
                    "held-out cycles (the last third of each session's cycles) and by an "
                    "information criterion, and the better chosen; the report gives each "
                    "value with its 1-σ, the condition number and what the data cannot "
                    "determine. Writes the base calibration with the identified actuator "
                    "(sma_model and its parameters; values, σ and the sessions in the file's "
                    "comments). Contact and friction: the model, driven by the measured A(t), "
                    "against the measured foot over time: f_GND, c_min, the μ ratio, the "
                    "absolute μ where inertia shows, and the friction law (viscous or "
                    "Coulomb; dynamic or quasi-static), compared on the held-out cycles and "
                    "by BIC, with σ, c_min's χ² profile and what the data cannot determine "
                    "named. The base calibration is --robot-calibration, else the "
                    "one the first session was recorded with. Record three or more cycles "
                    "per session; see docs/identification.md.",
        epilog="example: inchworm-lab identify run1.mcap run2.mcap --out robot.toml "
               "--plot identify.png")
    p.add_argument("sessions", nargs="+", type=existing_file, metavar="SESSION",
                   help="session files (.mcap) recorded by `inchworm-lab run`")
    p.add_argument("--out", type=output_file, required=True, metavar="TOML",
                   help="where to write the identified robot calibration")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out (and --plot) if they exist")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="measured A(t) against each model on the held-out cycles, and the "
                        "residuals; the measured foot over time against the base's and the "
                        "identified model, and c_min's profile")
    p.add_argument("--starts", type=int_in(1, 256), default=8, metavar="N",
                   help="least-squares starts of the thermal model per side (default 8)")
    p.add_argument("--contact-starts", type=int_in(1, 64), default=3, metavar="N",
                   help="least-squares starts of the viscous contact fit (default 3; the "
                        "Coulomb law's from the viscous fit, and the base's with 3 or more)")
    p.add_argument("--profile-points", type=int_in(0, 64), default=7, metavar="N",
                   help="points of c_min's χ² profile (default 7; 0: σ from the Jacobian)")
    p.add_argument("--friction-law", choices=("viscous", "coulomb", "both"), default="both",
                   help="the friction laws fitted and compared (default both; one known "
                        "beforehand saves the other's fit, the Coulomb law's being the dearer)")
    p.add_argument("--actuator-only", action="store_true",
                   help="identify the actuator only; keep the base's contact and friction")
    p.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0,
                   help="seed of the starts (default 0)")
    p.add_argument("--robot-calibration", metavar="TOML", type=existing_file, default=None,
                   help="the base calibration: everything not identified (shape, mass, "
                        "contact, friction) is kept from it, and its own actuator is the "
                        "'before' of the comparison (default: the calibration the first "
                        "session was recorded with, else the paper's robot)")
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    refuse_existing(args.out, args.overwrite, "--out")
    refuse_existing(args.plot, args.overwrite, "--plot")
    base = robot(args) if args.robot_calibration is not None else None
    result = identify(args.sessions, base, progress=out.progress, starts=args.starts,
                      seed=args.seed, contact_starts=args.contact_starts,
                      profile_points=args.profile_points, contact=not args.actuator_only,
                      friction_laws=("viscous", "coulomb") if args.friction_law == "both"
                      else (args.friction_law,))
    path = write_robot(result.params, args.out, comment=result.calibration_comment())
    data: dict[str, object] = {"identify": result, "output": str(path)}
    text = result.report() + f"\n\nwritten to {path} (use it with --robot-calibration)"
    if args.plot:
        data["plot"] = str(plot_identification(result, args.plot))
        text += f"\nfigure: {args.plot}"
    out.emit(data, text)
    return 0
