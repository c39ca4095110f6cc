"""`inchworm-lab synth`: render a simulated camera scene of the robot to a folder."""

from __future__ import annotations

from ..board.edges import read_edges
from ..camera.scene import MARKER_BGR, SceneStyle
from ..errors import UsageError
from ..experiment.rig_stills import film_stills
from ..model.locomotion import Locomotion
from ..model.shape_fit import ShapeFitter
from ..store import load_surrogate
from ..studies.synth import synthesize, synthesize_stills
from ._common import add_gait, add_output, add_robot, robot, trapezoid
from ._types import existing_file, float_in, int_in, output_folder


def register(sub) -> None:
    p = sub.add_parser("synth", help="render a simulated camera scene of the robot",
                       description="Render side-view frames of the simulated robot walking "
                                   "the gait (PNG folder), with truth.json and camera.toml; "
                                   "with --stills, the four calibration stills `inchworm-lab "
                                   "calibrate` reads instead.")
    p.add_argument("out", type=output_folder, help="output folder (new or empty)")
    add_gait(p)
    p.add_argument("--cycles", type=int_in(1, 1000), default=1, help="gait cycles (default 1)")
    p.add_argument("--fps", type=float_in(0.0, 1000.0, lo_open=True), default=10.0,
                   help="frames per second (default 10)")
    p.add_argument("--noise", type=float_in(0.0, 255.0), default=2.0, help="8-bit noise sigma")
    p.add_argument("--blur", type=float_in(0.0, 100.0), default=0.0,
                   help="Gaussian blur sigma, px")
    p.add_argument("--tether-x", type=float_in(-1e4, 1e4), default=None, metavar="MM",
                   help="draw a tether crossing the scene at this x (occludes markers)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)
    p.add_argument("--marker-color", choices=sorted(MARKER_BGR), default=None,
                   help="coloured markers on a BGR frame (default: bright grey markers on a "
                        "grey frame); track them with `track --color COLOUR`")
    p.add_argument("--sma", action="store_true",
                   help="shape follows the SMA thermal model's lagged actuation (as the real "
                        "coils do, paper Fig. 8) instead of the command")
    p.add_argument("--board-edges", type=existing_file, default=None, metavar="JSON",
                   help="film a board run: the LEDs switch as the board's did (`board "
                        "run-gait --edges`), the video starting 0.5 s before its first edge")
    p.add_argument("--stills", action="store_true",
                   help="render left.png, both.png, right.png and relaxed.png (each SMA fully "
                        "on at the robot's gains, both on, relaxed) for `inchworm-lab calibrate`")
    p.add_argument("--scene", default=None, metavar="URL",
                   help="with --stills: film them on the simulated rig this scene:// URL "
                        "describes (each still's gait run on the simulated board, the frame "
                        "at 5 s), e.g. 'scene://?physics=rod' for the Cosserat rod "
                        "(docs/rod.md), instead of drawing the model's shape")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the scene an earlier synth wrote into this folder")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    params = robot(args)
    style = SceneStyle(noise=args.noise, blur_px=args.blur, tether_x_mm=args.tether_x,
                       marker_color=args.marker_color)
    sur = load_surrogate(params, progress=out.progress)
    if args.scene is not None and not args.stills:
        raise UsageError("--scene films the calibration stills: give --stills with it")
    if args.stills and args.scene is not None:
        f = film_stills(args.out, params, args.scene, overwrite=args.overwrite,
                        progress=out.progress)
        out.emit(f, f"stills filmed into {f.out}: " + ", ".join(p.name for p in
                                                                f.images.values())
                 + f" (camera.toml, truth.json beside them); calibrate with\n  inchworm-lab "
                   f"calibrate {f.images['left']} {f.images['both']} {f.images['right']} "
                   f"--relaxed {f.images['relaxed']} --camera-calibration "
                   f"{f.camera_calibration}")
        return 0
    if args.stills:
        s = synthesize_stills(args.out, ShapeFitter(sur), style=style, seed=args.seed,
                              overwrite=args.overwrite)
        out.emit(s, f"stills written to {s.out}: " + ", ".join(p.name for p in s.images.values())
                 + f" (camera.toml, truth.json beside them); calibrate with\n  inchworm-lab "
                   f"calibrate {s.images['left']} {s.images['both']} {s.images['right']} "
                   f"--relaxed {s.images['relaxed']} --camera-calibration "
                   f"{s.camera_calibration}")
        return 0
    loc = Locomotion(params, sur)
    edges = read_edges(args.board_edges) if args.board_edges else None
    r = synthesize(args.out, loc, trapezoid(args, params).gait(), args.cycles, args.fps,
                   style=style, seed=args.seed, sma=args.sma, overwrite=args.overwrite,
                   board_edges=edges, progress=out.progress)
    out.emit(r, f"{r.frames} frames written to {r.out} (truth.json, camera.toml beside them)")
    return 0
