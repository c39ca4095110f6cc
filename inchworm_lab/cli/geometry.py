"""`inchworm-lab geometry`: the connection, its curvature and the friction switches over the
feasible actuation domain; loops' displacements as line and as area integrals."""

from __future__ import annotations

import argparse

from ..board.gait_file import read_gait
from ..errors import UsageError
from ..jsonable import jsonable
from ..model.command import GaitCommand
from ..studies.geometry import geometry, paper_loop
from ..view.plots import plot_geometry
from ._common import add_output, add_robot, robot
from ._types import existing_file, figure_file, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "geometry", help="shape-space geometry: connection, curvature, switches, loops",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="The quasi-static model's geometry (Hatton and Choset; docs/geometry.md): "
                    "the local connection omega = -K grad(Delta-lambda) over the feasible "
                    "actuation domain, its constraint curvature, and the friction switching "
                    "boundaries where K jumps. For each loop (the idealised paper gait's "
                    "square by default, and every --loop) its displacement as the line "
                    "integral and as the area integral of the curvature, with the difference "
                    "and the switching curves' jump term that makes it up.\n\n"
                    "  inchworm-lab geometry --plot geometry.png --gait optimised.toml")
    p.add_argument("--loop", action="append", default=[], metavar="AL,AR;AL,AR;...",
                   help="a closed polygon in (A_L, A_R), three vertices or more (repeatable)")
    p.add_argument("--gait", action="append", default=[], type=existing_file, metavar="TOML",
                   help="a gait file whose path (through the SMA response) is drawn and "
                        "integrated (repeatable; the board's default gait is always drawn)")
    p.add_argument("--grid", type=int_in(11, 301), default=61,
                   help="grid points per axis of the field (default 61)")
    p.add_argument("--a-max", type=float_in(0.01, 10.0), default=None, metavar="A",
                   help="the field's extent in A (default: 1.25 x what the loops and gaits "
                        "reach, within the feasible domain)")
    p.add_argument("--plot", type=figure_file, default=None, metavar="PNG",
                   help="the figure: curvature, connection arrows, switches, gaits and loops")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def _loop(text: str) -> list[tuple[float, float]]:
    try:
        pts = [tuple(float(v) for v in pair.split(",")) for pair in text.split(";") if pair]
    except ValueError:
        raise UsageError(f"--loop {text!r}: write AL,AR;AL,AR;... with numbers") from None
    if len(pts) < 3 or any(len(p) != 2 for p in pts):
        raise UsageError(f"--loop {text!r}: a loop needs three or more AL,AR vertices")
    return [(p[0], p[1]) for p in pts]


def run(args, out) -> int:
    params = robot(args)
    loops = [("paper (idealised)", paper_loop(params))]
    loops += [(f"loop {i + 1}", _loop(t)) for i, t in enumerate(args.loop)]
    gaits = [("paper gait (board)", GaitCommand())]
    gaits += [(p.stem, read_gait(p)) for p in args.gait]
    if args.plot is not None and args.plot.exists() and not args.plot.is_file():
        raise UsageError(f"{args.plot} is not a file")
    r = geometry(params, loops, gaits, args.grid, a_max=args.a_max, progress=out.progress)
    data = jsonable({"law": r.law, "regions": r.regions,
                     "loops": [{"name": lp.name, "vertices": lp.vertices, **lp.mm,
                                "jumps_mm": {k: v * 10 for k, v in lp.integrals.jumps.items()},
                                "warnings": lp.integrals.warnings} for lp in r.loops],
                     "gaits": [{"name": g.name, "command": g.command,
                                "displacement_mm": g.displacement_mm} for g in r.gaits]})
    if args.plot:
        data["plot"] = str(plot_geometry(r, args.plot))
    out.emit(data, _text(r, data.get("plot")))
    return 0


def _text(r, plot) -> str:
    lines = [f"friction law {r.law}; {len(r.regions)} friction regions on the grid "
             "(K = the quasi-static ratio; the curvature vanishes where K is constant):"]
    for reg in r.regions[:6]:
        lines.append(f"  {reg['share']:6.1%} of the domain, K {reg['k_min']:.4f} .. "
                     f"{reg['k_max']:.4f}")
    for lp in r.loops:
        m = lp.mm
        lines.append(f"{lp.name}: line integral {m['line_cm']:.6f} mm; area integral of the "
                     f"curvature {m['area_cm']:.6f} ± {m['area_error_cm']:.1e} mm; difference "
                     f"{m['difference_cm']:.6f} mm")
        if lp.integrals.smooth:
            lines.append("  no switching curve crosses the loop: the two agree")
        for k, v in lp.integrals.jumps.items():
            lines.append(f"  jump across {k}: {v * 10:.6f} mm")
        if lp.integrals.jumps:
            lines.append(f"  line - (area + jumps) = {m['closure_cm']:.2e} mm (stated error "
                         f"{m['area_error_cm'] + m['jump_error_cm'] + m['line_error_cm']:.1e})")
        lines += [f"  note: {w}" for w in lp.integrals.warnings]
    for g in r.gaits:
        lines.append(f"{g.name}: {g.displacement_mm:.4f} mm per cycle along its path "
                     "(second cycle from cold)")
    if plot:
        lines.append(f"figure: {plot}")
    return "\n".join(lines)
