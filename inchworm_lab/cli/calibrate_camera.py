"""`inchworm-lab calibrate-camera`: camera intrinsics and the locomotion plane's mm scale."""

from __future__ import annotations

import argparse

from ..camera.calibration import calibrate
from ..paths import default_output, work_dir
from ._common import add_output
from ._types import existing_file, float_in, output_file


def board_size(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must look like 6x9 (inner corners, columns x rows)") from None
    if not (2 <= cols <= 100 and 2 <= rows <= 100):
        raise argparse.ArgumentTypeError(f"{text}: each side needs 2..100 inner corners")
    return cols, rows


def register(sub) -> None:
    p = sub.add_parser("calibrate-camera", help="camera intrinsics from checkerboard views",
                       description="Calibrate the camera from checkerboard images (OpenCV), "
                                   "reject unreadable, board-less and outlier views, apply a "
                                   "quality gate (exit status 1 when it fails) and write TOML.")
    p.add_argument("images", nargs="+", type=existing_file, help="checkerboard images")
    p.add_argument("--board", type=board_size, default=(6, 9),
                   help="inner corners COLSxROWS (default 6x9)")
    p.add_argument("--square-mm", type=float_in(0.0, 1000.0, lo_open=True), required=True,
                   help="checker square size, mm")
    p.add_argument("--plane-view", type=existing_file, default=None, metavar="IMAGE",
                   help="a view with the board lying in the locomotion plane: gives px -> mm")
    p.add_argument("--output", type=output_file, default=None, metavar="TOML",
                   help=f"where to write the camera calibration (default "
                        f"{work_dir() / 'camera.toml'}; $INCHWORM_LAB_HOME moves it)")
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    cal = calibrate(args.images, args.board, args.square_mm, args.plane_view, out.progress)
    path = args.output or default_output("camera.toml")
    cal.to_toml(path)
    data = {**cal.as_dict(), "output": str(path)}
    k = cal.camera_matrix
    scale = cal.mm_per_px()
    text = (f"{'PASSED' if cal.passed else 'FAILED'}: reprojection RMS {cal.rms_px:.4f} px over "
            f"{len(cal.views_used)} views ({len(cal.views_rejected)} rejected)\n"
            f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} px\n"
            + (f"locomotion plane: {scale:.5f} mm/px at the image centre\n" if scale else
               "locomotion plane scale unknown (no --plane-view)\n")
            + "".join(f"  rejected {n}: {why}\n" for n, why in cal.views_rejected.items())
            + f"written to {path}")
    out.emit(data, text)
    return 0 if cal.passed else 1
