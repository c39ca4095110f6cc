"""`inchworm-lab replay`: re-open a session: view, re-track, re-fit, export, plot."""

from __future__ import annotations

from ..camera.markers import MarkerSpec
from ..errors import UsageError
from ..events import Sink
from ..experiment.replay import replay
from ..session.csvfile import write_frames_csv
from ..view.plots import plot_session
from ._common import add_output, add_robot, robot
from ._types import existing_file, figure_file, int_in, output_file
from .markers import COLOR_HELP
from .tables import cycle_table


def register(sub) -> None:
    p = sub.add_parser("replay", help="re-open a recorded session (view, re-track, export)",
                       description="Read a session file (MCAP; a file cut short by a crash "
                                   "is read up to its last complete second) and show it in "
                                   "rerun, re-track the recorded frames or re-fit the "
                                   "recorded markers with new settings, export the per-frame "
                                   "table and plot the paper's Figs. 8-9 for it.")
    p.add_argument("session", type=existing_file, help="the session file (.mcap)")
    p.add_argument("--view", action="store_true", help="show it in a rerun viewer")
    p.add_argument("--rrd", type=output_file, default=None, metavar="RRD",
                   help="write a rerun recording (open with `rerun FILE.rrd`)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--retrack", action="store_true",
                   help="detect the markers again in the recorded frames and re-fit")
    g.add_argument("--refit", action="store_true",
                   help="re-fit A(t) from the recorded markers (e.g. with another "
                        "--robot-calibration)")
    p.add_argument("--color", default=None, help="marker colour for --retrack: " + COLOR_HELP)
    p.add_argument("--max-area", type=int_in(1, 10**7), default=4000,
                   help="largest marker blob for --retrack, px")
    p.add_argument("--csv", type=output_file, default=None, help="per-frame fits as CSV")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="A(t), displacement and the per-cycle comparison (Figs. 8-9)")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    params = robot(args) if args.robot_calibration else None
    spec = None
    if args.color:
        spec = MarkerSpec.parse(args.color, max_area_px=args.max_area)
    sinks: list[Sink] = []
    if args.view or args.rrd:
        from ..view.rerun_view import RerunView, display_problem
        problem = display_problem() if args.view else None
        if problem:
            raise UsageError(problem)
        sinks.append(RerunView.open(spawn=args.view, rrd=args.rrd, max_image_fps=0))
    res = replay(args.session, sinks, args.retrack, args.refit, params, spec, out.progress,
                 traces=bool(args.plot))
    data: dict[str, object] = {"result": res}
    lines = [f"{res.session}: " + ("complete" if res.complete else
                                   f"cut short ({res.problem}); recovered what was written")
             + (f", {res.recomputed}" if res.recomputed else ""), cycle_table(res)]
    if res.damaged:
        lines.insert(1, f"DAMAGED: {len(res.damaged)} chunk(s) failed their CRC and were "
                        "skipped, their messages lost: " + "; ".join(res.damaged)
                     + f" (`inchworm-lab session repair {res.session} OUT.mcap` writes what is "
                       "left as a whole file)")
    if args.csv:
        data["csv"] = str(write_frames_csv(res.frame_events, args.csv))
        lines.append(f"per-frame table: {args.csv}")
    if args.plot:
        data["plot"] = str(plot_session(res.traces, res.frame_events, res.cycles, args.plot,
                                        title=str(res.session.name)))
        lines.append(f"plot: {args.plot}")
    if args.rrd:
        data["rrd"] = str(args.rrd)
        lines.append(f"rerun recording: {args.rrd}")
    out.emit(data, "\n".join(lines))
    return 0
