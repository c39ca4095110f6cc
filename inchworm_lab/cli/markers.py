"""`inchworm-lab markers`: detect markers on stills, to tune the marker settings."""

from __future__ import annotations

from ..camera.markers import SUBPIXEL, MarkerSpec
from ..errors import UsageError
from ..studies.stills import learn_marker_colour, markers_on_stills
from ._common import add_output
from ._types import float_in, int_in, output_folder


def add_subpixel(p) -> None:
    p.add_argument("--subpixel", choices=SUBPIXEL, default="fit",
                   help="how a marker's centre is measured: fit (default) fits a uniform disc "
                        "over its surround, at the noise limit where markers are round dots "
                        "with a ring of uniform surround >= 1.5 px wide; refine re-centres "
                        "the background-subtracted intensity; centroid is the fastest")
    p.add_argument("--blur", type=float_in(0.0, 20.0), default=0.0, metavar="PX",
                   help="the lens' blur, a Gaussian sigma in px (default 0: sharp): with "
                        "--subpixel fit each centre is fitted as a blurred disc, unbiased "
                        "where a sharp disc fit is not (bench track's blur rows)")


COLOR_HELP = ("blue, green, yellow, red, bright:N (grey threshold) or H,S,V-H,S,V "
              "(OpenCV HSV)")


def add_body_markers(p) -> None:
    """--markers and --color: the robot's markers, for the commands that film it."""
    p.add_argument("--markers", type=int_in(3, 64), default=7, help="markers on the body")
    p.add_argument("--color", default="bright:160", help="marker colour: " + COLOR_HELP)


def register(sub) -> None:
    p = sub.add_parser("markers", help="detect markers on still images (tune colours)",
                       description="Detect markers on stills, to tune the colour settings on "
                                   "a lab's own images. Centres in px, OpenCV convention.")
    p.add_argument("images", nargs="+", help="image files")
    p.add_argument("--color", default="blue", help=COLOR_HELP)
    p.add_argument("--count", type=int_in(1, 1000), default=None,
                   help="expected markers per image: colour markers are then chosen as "
                        "a set (alike in size, contrast and hue, isolated, evenly spaced), "
                        "and an ambiguous set is a warning (exit 1)")
    p.add_argument("--min-area", type=int_in(1, 10**7), default=6, help="smallest blob in px")
    p.add_argument("--max-area", type=int_in(1, 10**7), default=5000, help="largest blob in px")
    add_subpixel(p)
    p.add_argument("--overlay", type=output_folder, default=None, metavar="DIR",
                   help="write annotated images into this folder")
    p.add_argument("--learn", action="store_true",
                   help="propose the marker colour from one image (needs --count): the "
                        "named colour whose COUNT most marker-like blobs (round, isolated, "
                        "distinct) stand out most; prints every colour's showing")
    add_output(p)
    p.set_defaults(func=run)


def _learn(args, out) -> int:
    if args.count is None or len(args.images) != 1:
        raise UsageError("--learn takes one image and --count N (the markers it shows)")
    r = learn_marker_colour(args.images[0], args.count, args.min_area, args.max_area,
                            args.subpixel, args.overlay)
    lines = [f"{r.image}: proposed --color {r.proposed_color}"]
    lines += [f"  {c['color']:>6}: {c['marker_like']} of {c['blobs']} blobs marker-like"
              + (f", the weakest of {args.count} at {c['contrast']:g} levels"
                 if c["contrast"] else "")
              for c in r.candidates]
    m = r.markers
    lines.append(f"{m.count} markers with --color {r.proposed_color}"
                 + (f" ({m.warning})" if m.warning else "")
                 + "".join(f"\n  ({x:.2f}, {y:.2f}) px" for x, y in m.markers_px))
    out.emit(r, "\n".join(lines))
    return 0 if m.ok else 1


def run(args, out) -> int:
    if args.learn:
        return _learn(args, out)
    spec = MarkerSpec.parse(args.color, count=args.count, min_area_px=args.min_area,
                            max_area_px=args.max_area, subpixel=args.subpixel,
                            blur_px=args.blur)
    results = markers_on_stills(args.images, spec, args.overlay)
    lines = []
    for r in results:
        if r.error:
            lines.append(f"{r.image}: {r.error}")
            continue
        lines.append(f"{r.image}: {r.count} markers" + (f" ({r.warning})" if r.warning else "")
                     + "".join(f"\n  ({x:.2f}, {y:.2f}) px" for x, y in r.markers_px)
                     + "".join(f"\n  rejected at ({j['centre_px'][0]:.1f}, "
                               f"{j['centre_px'][1]:.1f}): {j['reason']}" for j in r.rejected))
    data = {r.image: r for r in results}
    out.emit(data, "\n".join(lines))
    return 0 if all(r.ok for r in results) else 1
