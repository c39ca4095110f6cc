"""`inchworm-lab calibrate`: a robot's shape calibration from three stills (paper Fig. 7a)."""

from __future__ import annotations

from ..camera.calibration import CameraCalibration
from ..camera.markers import MarkerSpec
from ..errors import UsageError
from ..paths import default_output
from ..store import write_robot
from ..studies.calibrate_robot import ACCEPTED_ABOVE, calibrate_robot, plot_calibration
from ._common import add_output, add_robot, robot
from ._types import existing_file, figure_file, float_in, int_in, output_file
from .markers import add_body_markers


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="calibrate a robot from three stills (left on, both on, right on)",
        description="Fit a robot's beta exponents, sigma_min, length, each side's full "
                    "actuation and its markers' arclength positions to three stills (left SMA "
                    "fully on, both on, right SMA fully on) and the relaxed body, by one joint "
                    "least-squares fit; report residuals, uncertainties and a verdict; write "
                    "a robot calibration TOML. See docs/calibration.md.")
    p.add_argument("left", type=existing_file, help="still with the left SMA fully on")
    p.add_argument("both", type=existing_file, help="still with both SMAs fully on")
    p.add_argument("right", type=existing_file, help="still with the right SMA fully on")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--relaxed", type=existing_file, metavar="IMAGE",
                   help="still of the relaxed body (gives its length)")
    g.add_argument("--length-mm", type=float_in(1.0, 2000.0), metavar="L",
                   help="the body's length, measured along it, instead of a relaxed still")
    p.add_argument("--camera-calibration", type=existing_file, required=True, metavar="TOML",
                   help="the camera's calibration, with its locomotion-plane mapping")
    add_body_markers(p)
    p.add_argument("--max-area", type=int_in(1, 10**7), default=8000,
                   help="largest marker blob, px")
    p.add_argument("--max-rms-um", type=float_in(300.0, 50000.0), default=300.0, metavar="UM",
                   help="the largest residual RMS a passing calibration may have (default "
                        "300 µm). Raise it only for a body known not to be a beta shape to "
                        "the markers' accuracy (e.g. the Cosserat rod, docs/rod.md); the pass "
                        "then says so, and the residual goes into the TOML's comments")
    p.add_argument("--out", type=output_file, default=None, metavar="TOML",
                   help="where to write the robot calibration (default: robot.toml in the "
                        "working folder); written only when the verdict passes")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="each still with its markers and the fitted body")
    add_robot(p)  # the base: friction, contact and mass are kept from it
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    base = robot(args)
    cam = CameraCalibration.from_toml(args.camera_calibration)
    spec = MarkerSpec.parse(args.color, count=args.markers, max_area_px=args.max_area)
    if len({args.left, args.both, args.right}) < 3:
        raise UsageError("LEFT, BOTH and RIGHT must be three different stills")
    cal = calibrate_robot(args.left, args.both, args.right, cam, args.relaxed, args.length_mm,
                          args.markers, spec, base, max_rms_mm=args.max_rms_um / 1000.0)
    data: dict[str, object] = {"calibration": cal}
    lines = [f"{'PASSED' if cal.passed else 'FAILED'}: residual RMS {cal.rms_mm * 1000:.1f} µm",
             f"  alpha {cal.alpha.value:.4f} ± {cal.alpha.sigma:.4f}, beta {cal.beta.value:.4f} ± "
             f"{cal.beta.sigma:.4f}",
             f"  sigma_min {cal.sigma_min_mm.value:.3f} ± {cal.sigma_min_mm.sigma:.3f} mm, L "
             f"{cal.length_mm.value:.3f} ± {cal.length_mm.sigma:.3f} mm",
             f"  full actuation: left {cal.a_full_left.value:.4f} ± {cal.a_full_left.sigma:.4f}, "
             f"right {cal.a_full_right.value:.4f} ± {cal.a_full_right.sigma:.4f}",
             "  marker fractions " + ", ".join(f"{f.value:.4f}" for f in cal.marker_fractions)]
    lines += [f"  {s.role:>7} ({s.image}): RMS {s.rms_mm * 1000:.1f} µm, feet "
              f"{s.feet_distance_mm:.2f} mm measured, {s.model_feet_distance_mm:.2f} mm model"
              for s in cal.stills]
    lines += [f"  fail: {r}" for r in cal.reasons] + [f"  note: {n}" for n in cal.notes]
    if cal.passed:
        path = args.out or default_output("robot.toml")
        accepted = [n for n in cal.notes if n.startswith(ACCEPTED_ABOVE)]
        write_robot(cal.params, path, comment=f"robot calibration by inchworm-lab calibrate from "
                                         f"{args.left.name}, {args.both.name}, {args.right.name}"
                                         f" (1-sigma):\n" + "\n".join(lines[:4] + accepted)
                                         + f"\n{cal.notes[-1]}")
        data["output"] = str(path)
        lines.append(f"written to {path} (use it with --robot-calibration)")
    else:
        lines.append("nothing written: see the reasons above and docs/calibration.md")
    if args.plot:
        data["plot"] = str(plot_calibration(cal, args.plot))
    out.emit(data, "\n".join(lines))
    return 0 if cal.passed else 1
