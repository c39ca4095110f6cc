"""`inchworm-lab run`: an experiment on the simulated rig (default) or a real one."""

from __future__ import annotations

import shlex
import sys
from datetime import datetime
from pathlib import Path

from ..board.ports import resolve_port
from ..camera.markers import MarkerSpec
from ..errors import UsageError
from ..events import Sink
from ..experiment.rig import open_rig
from ..experiment.run import RunConfig, run_experiment
from ..paths import default_output
from ..session.writer import SessionWriter
from ._common import add_command, add_gait, add_output, add_robot, command_gait, robot
from ._types import existing_file, figure_file, int_in, output_file, refuse_existing
from .markers import add_body_markers
from .tables import cycle_table
from .track import add_ground, led_disc


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run an experiment: board, camera and model in one loop, recorded",
        description="Run gait cycles on the board while the camera films the robot: markers "
                    "and the shape A(t) per frame, the model's predictions beside the "
                    "measured displacement per cycle, everything recorded to an MCAP session. "
                    "Without --port/--camera: the built-in simulated rig (faster than real "
                    "time). The coils are off at the end whatever happens.")
    p.add_argument("--port", default=None, metavar="URL",
                   help="the board: a serial port (/dev/ttyACM0, COM5), auto (the one XIAO "
                        "on USB) or pyserial URL (default: the simulated board, sim://)")
    p.add_argument("--camera", default=None, metavar="SRC",
                   help="a camera index (0), device path, stream URL or video file, or "
                        "scene://?fps=30&size=640x480&noise=2 (the simulated camera; the "
                        "default). scene:// also sets the hidden twin (docs/twin.md): "
                        "f_gnd_mm, c_min_mm, mu_low_scale, mu_high_scale, friction (viscous, "
                        "coulomb), motion (dynamic, quasi-static), mass_scale, drift, "
                        "marker_sigma_mm and the coils (coil=thermal|lag, gain_left, ...)")
    p.add_argument("--camera-calibration", type=Path, default=None, metavar="TOML",
                   help="the camera's calibration with a plane mapping (required with a "
                        "real camera; the simulated one brings its own)")
    p.add_argument("--leds", nargs="*", type=led_disc, default=None, metavar="X,Y,R",
                   help="a real camera's view of the sync LED discs in px, left then right: "
                        "kept out of marker detection, and timed against the board's edges "
                        "(the camera's latency)")
    p.add_argument("--cycles", type=int_in(1, 10000), default=2, help="gait cycles (default 2)")
    add_ground(p)
    add_command(p)
    add_gait(p, amplitude=False)
    add_body_markers(p)
    p.add_argument("--max-area", type=int_in(1, 10**7), default=4000,
                   help="largest marker blob, px")
    p.add_argument("--closed-loop", action="store_true",
                   help="correct the gait cycle by cycle so that the A(t) the camera measures "
                        "follows --target (iterative learning control; the board's ceilings "
                        "and heat budget hold; docs/closed-loop.md)")
    p.add_argument("--target", type=existing_file, default=None, metavar="TOML",
                   help="the closed loop's target A(t) per side over one cycle (default: the "
                        "paper's idealised trapezoid in A with the gait's timing)")
    p.add_argument("--out", type=output_file, default=None, metavar="MCAP",
                   help="the session file (default: sessions/run-DATE.mcap in the working "
                        "folder)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the session file --out names when it exists")
    p.add_argument("--view", action="store_true", help="show the run live in a rerun viewer")
    p.add_argument("--serve", action="store_true",
                   help="serve rerun's web viewer (a lab PC without a display)")
    p.add_argument("--rrd", type=output_file, default=None, metavar="RRD",
                   help="also save a rerun recording")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="the session's figure (as replay --plot): A(t), the displacement "
                        "over time beside both predictions, their differences per cycle")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    if args.view:  # before anything starts: a run that cannot be shown is not begun
        from ..view.rerun_view import display_problem
        problem = display_problem()
        if problem:
            raise UsageError(problem)
    if args.port is not None:
        args.port = resolve_port(args.port)  # `auto`: the XIAO on USB, before the rig opens it
    params = robot(args)
    gait = command_gait(args)
    if args.target is not None and not args.closed_loop:
        raise UsageError("--target is the closed loop's: give --closed-loop too")
    spec = MarkerSpec.parse(args.color, count=args.markers, max_area_px=args.max_area)
    refuse_existing(args.out, args.overwrite, "--out")
    path = args.out or default_output(
        f"sessions/run-{datetime.now().strftime('%Y%m%d-%H%M%S')}.mcap")
    rig = open_rig(params, args.port, args.camera, args.camera_calibration,
                   tuple(args.leds or ()),
                   grey=spec.brightness is not None, progress=out.progress)
    view = None
    if args.view or args.serve or args.rrd:
        from ..view.rerun_view import RerunView
        view = RerunView.open(spawn=args.view, serve=args.serve, rrd=args.rrd)
        if view.web_url:
            print(f"inchworm-lab run: watch the run at {view.web_url}", file=sys.stderr)
    sinks: list[Sink] = [SessionWriter(path)] + ([view] if view is not None else [])
    cfg = RunConfig(gait, args.cycles, spec, args.markers,
                    origin="inchworm-lab " + shlex.join(sys.argv[1:]),
                    max_unfitted_share=args.max_unfitted / 100, height_axis=args.height_axis)
    if args.closed_loop:
        cfg = _closed_loop(cfg, params, rig, args.target)
    try:
        res = run_experiment(rig, params, cfg, sinks, path, out.progress)
    finally:
        rig.close()
    text = cycle_table(res) + f"\nsession: {path}"
    if args.plot and res.frames:
        from ..experiment.replay import replay
        from ..view.plots import plot_session
        again = replay(path, traces=True)
        plot_session(again.traces, again.frame_events, again.cycles, args.plot,
                     title=path.name)
        text += f"\nplot: {args.plot}"
    out.emit(res, text)
    if not res.ok:
        print(f"inchworm-lab run: {'error' if res.exit_status == 'error' else 'stopped'}: "
              f"{res.message} (coils off; session finalised: {path})", file=sys.stderr)
    if res.exit_status == "interrupted":
        return 130
    return 0 if res.ok else 2


def _closed_loop(cfg: RunConfig, params, rig, target_file: Path | None) -> RunConfig:
    """The run with the shape ILC as its controller, its target in the session's metadata."""
    import json
    from dataclasses import replace

    from ..experiment.ilc import Limits, ShapeILC, ShapeTarget
    limits = Limits.of(rig.board.limits)
    target = (ShapeTarget.from_toml(target_file) if target_file is not None else
              ShapeTarget.default(params, cfg.gait, limits.duty_cap_permille))
    controller = ShapeILC(params, cfg.gait, target, limits)
    return replace(cfg, controller=controller,
                   metadata={**cfg.metadata, "control_target_json": json.dumps(target.as_dict())})
