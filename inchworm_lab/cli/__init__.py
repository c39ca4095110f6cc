"""The inchworm-lab command line: `inchworm-lab COMMAND --help` explains each command.

Each command is a module here that parses its options (ranges checked at parse time), calls
one library function and prints its result as text or strict JSON. A user's mistake (any
`InchwormError`) is one line on stderr and exit status 2; anything else is a bug and shows
its traceback (exit status 1).
"""

from __future__ import annotations

import logging
import sys

from .. import __version__
from ..errors import InchwormError
from . import (
    bench,
    board,
    calibrate,
    calibrate_camera,
    doctor,
    geometry,
    identify,
    markers,
    optimize_gait,
    prepare,
    replay,
    run,
    session,
    shape,
    simulate,
    sweep,
    synth,
    track,
)
from ._common import Output, Parser

COMMANDS = (prepare, doctor, run, replay, session, shape, simulate, geometry, optimize_gait, sweep,
            identify, board, calibrate, calibrate_camera, markers, synth, track, bench)


def build_parser() -> Parser:
    ap = Parser(prog="inchworm-lab",
                description="Run, film, model and replay SMA inchworm locomotion experiments. "
                            "All lengths printed in mm; the model's units are documented in "
                            "docs/model.md.")
    ap.add_argument("--version", action="version", version=f"inchworm-lab {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status. --help and --version exit (SystemExit 0)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        return int(exc.code) if isinstance(exc.code, int) else 2
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args, Output(args))
    except InchwormError as exc:
        message = " ".join(str(exc).split())
        print(f"inchworm-lab {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"inchworm-lab {args.command}: interrupted", file=sys.stderr)
        return 130
