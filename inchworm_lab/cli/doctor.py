"""`inchworm-lab doctor`: check the rig before a run, one line per check with its fix."""

from __future__ import annotations

from ..board.ports import resolve_port
from ..camera.markers import MarkerSpec
from ..experiment.doctor import describe, doctor
from ._common import add_output, add_robot, robot
from ._types import existing_file, float_in, int_in
from .markers import add_body_markers
from .track import led_disc


def register(sub) -> None:
    p = sub.add_parser(
        "doctor", help="check the rig: board, camera, calibrations, markers, sync LEDs",
        description="The first thing to run on a rig: finds the board (firmware and protocol "
                    "version, limits, latched faults, heartbeat round trip), opens the camera "
                    "(its rate and size, exposure, whether the camera calibration is of its "
                    "resolution), checks both calibrations (present, consistent, how old), "
                    "counts the markers on a captured frame (and proposes their colour), and "
                    "blinks the sync LEDs once (each coil 0.3 s at 1%% duty) to see them "
                    "light in the image. Each check is one line: ok, warn, fail (with the fix "
                    "on the next line) or skip (after a failure it needs). Without "
                    "--port/--camera: the simulated rig, whose URL options inject faults "
                    "(sim://?fault=estop, ?protocol=2; scene://?leds=dark, ?x_start_mm=-200). "
                    "Exit status: 0 when no check failed (warnings allowed), 1 when any "
                    "failed, 2 for bad options.")
    p.add_argument("--port", default=None, metavar="URL",
                   help="the board: a serial port, auto (the one XIAO on USB) or pyserial URL "
                        "(default: the simulated board, sim://)")
    p.add_argument("--camera", default=None, metavar="SRC",
                   help="a camera index, device path, stream URL or video file, or scene://... "
                        "(the simulated camera; the default with a simulated board)")
    p.add_argument("--camera-calibration", type=existing_file, default=None, metavar="TOML",
                   help="the camera's calibration (needed with a real camera; with the "
                        "simulated one it is checked against the simulated camera's frames)")
    p.add_argument("--leds", nargs="*", type=led_disc, default=None, metavar="X,Y,R",
                   help="where the sync LEDs are in the frame, px, left then right (the "
                        "simulated rig knows its own)")
    add_body_markers(p)
    p.add_argument("--max-area", type=int_in(1, 10**7), default=4000,
                   help="largest marker blob, px")
    p.add_argument("--seconds", type=float_in(0.2, 60.0), default=2.0, metavar="S",
                   help="how long the camera is filmed (default 2)")
    p.add_argument("--no-blink", action="store_true",
                   help="do not drive the coils: the LEDs are then only found, not blinked")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    if args.port is not None:
        args.port = resolve_port(args.port)
    spec = MarkerSpec.parse(args.color, count=args.markers, max_area_px=args.max_area)
    report = doctor(robot(args), args.port, args.camera, args.camera_calibration,
                    tuple(args.leds or ()), args.markers, spec, args.robot_calibration,
                    args.seconds, not args.no_blink, out.progress)
    out.emit(report.as_dict(), "\n".join(describe(report)))
    return report.exit_code
