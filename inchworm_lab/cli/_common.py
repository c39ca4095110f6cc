"""What every command shares: a parser whose errors are one line, the calibration and gait
options, and the output (text or strict JSON on stdout, progress on stderr). The option types
are in _types.py."""

from __future__ import annotations

import argparse
from typing import Any

from ..board.gait_file import read_gait
from ..errors import UsageError
from ..jsonable import to_json
from ..model.command import GaitCommand
from ..model.gait import Trapezoid
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..store import load_robot
from ._types import SECONDS, SECONDS_OR_ZERO, existing_file, float_in, int_in


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- shared options ---------------------------------------------------------------------------
def add_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print machine-readable JSON only")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")


def add_task_map(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the cases run (serial in this process by default)")
    g = g.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int_in(1, 1024), default=None, metavar="N",
                   help="run the cases on N local Dask worker processes (needs "
                        "pip install 'inchworm-lab[dask]'); results identical to serial")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the cases on a running Dask cluster (e.g. one started by "
                        "dask-jobqueue on SLURM machines); its workers need inchworm-lab")


def task_map_of(args):
    """The task map the options ask for, as a context manager (see studies.taskmap)."""
    from ..studies.taskmap import task_map
    return task_map(args.workers, args.scheduler)


def add_robot(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot-calibration", metavar="TOML", type=existing_file, default=None,
                   help="the robot's calibration (shape, mass, friction; default: the paper's "
                        "robot, calibration/paper-robot.toml)")


def robot(args) -> RobotParams:
    return load_robot(args.robot_calibration)


def add_gait(p: argparse.ArgumentParser, amplitude: bool = True) -> None:
    g = p.add_argument_group("gait (the paper's asymmetric trapezoid, Fig. 6b)")
    d = Trapezoid()
    g.add_argument("--actuation-time", type=SECONDS, default=d.actuation_time_s, metavar="S",
                   help=f"seconds each SMA is on, ramp included (default {d.actuation_time_s})")
    g.add_argument("--rise-time", type=SECONDS, default=d.rise_time_s, metavar="S",
                   help=f"ramp-on time (default {d.rise_time_s})")
    g.add_argument("--phase-shift", type=SECONDS_OR_ZERO, default=d.phase_shift_s, metavar="S",
                   help=f"delay of the second side (default {d.phase_shift_s})")
    g.add_argument("--period", type=SECONDS, default=d.period_s, metavar="S",
                   help=f"gait period (default {d.period_s})")
    if amplitude:
        g.add_argument("--amplitude", type=float_in(0.0, 100.0), default=None, metavar="A",
                       help="actuation amplitude A, in the paper's units (default: the robot "
                            "calibration's a_max_cm, 0.75 for the paper's robot)")
    g.add_argument("--fall-time", type=SECONDS_OR_ZERO, default=d.fall_time_s, metavar="S",
                   help="deactivation time; 0 is the paper's step (default 0)")
    g.add_argument("--direction", choices=("forward", "reverse"), default="forward",
                   help="forward leads with the left SMA; reverse swaps the phase order")


def add_command(p: argparse.ArgumentParser, where: str = "") -> None:
    """--duty and --gait: the board's command (what `command_gait` reads); `where` names the
    subcommand they apply to in the help."""
    at = f"{where}; " if where else ""
    p.add_argument("--duty", type=int_in(0, 1000), default=750, metavar="PERMILLE",
                   help=f"PWM duty at full actuation, 0-1000 ({at}default 750); the board "
                        "caps it at its duty limit (default 800)")
    p.add_argument("--gait", type=existing_file, default=None, metavar="TOML",
                   help=f"a board gait file, each side its own timing and duty ({at}instead "
                        "of the trapezoid options)")


def trapezoid(args, params: RobotParams | None = None) -> Trapezoid:
    amp = getattr(args, "amplitude", None)
    if amp is None:
        amp = params.a_max_cm if params is not None else Trapezoid().amplitude
    return Trapezoid(args.actuation_time, args.rise_time, args.phase_shift, args.period, amp,
                     args.fall_time, 1 if args.direction == "forward" else -1)


def command_gait(args):
    """The gait the board runs: from `--gait FILE`, or the trapezoid options at `--duty`; both
    at once is refused (the trapezoid options would be ignored)."""
    trap = trapezoid(args)
    if args.gait is None:
        return GaitCommand.from_trapezoid(trap, args.duty)
    if trap != Trapezoid() or args.duty != 750:
        raise UsageError("--gait gives the whole gait: leave out the trapezoid options and "
                         "--duty")
    return read_gait(args.gait)


# -- output -------------------------------------------------------------------------------------
class Output:
    """Text or JSON on stdout; progress on stderr unless --json or --quiet."""

    def __init__(self, args):
        self.json = bool(getattr(args, "json", False))
        quiet = self.json or bool(getattr(args, "quiet", False))
        if quiet:
            self.progress: Progress = SILENT
        else:
            from ._progress import TqdmProgress
            self.progress = TqdmProgress()

    def emit(self, result: Any, text: str) -> None:
        print(to_json(result) if self.json else text)

