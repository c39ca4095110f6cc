"""`inchworm-lab session check|repair`: is a session file whole, and rewriting one that is not."""

from __future__ import annotations

from ..errors import UsageError
from ..session.reader import read_session
from ..session.repair import repair
from ._common import add_output
from ._types import existing_file, output_file, refuse_existing


def register(sub) -> None:
    p = sub.add_parser(
        "session", help="check a session file, or repair a killed or damaged one",
        description="check: read the whole file, every chunk's CRC checked, and say whether "
                    "it is complete and undamaged (exit 1 if not). repair IN OUT: write every "
                    "readable record of IN to OUT as a complete, indexed MCAP file (what a "
                    "kill cut short or a damaged chunk lost stays lost); OUT opens in "
                    "Foxglove and passes `rerun mcap check`.")
    p.add_argument("action", choices=["check", "repair"])
    p.add_argument("file", type=existing_file, help="the session file (MCAP)")
    p.add_argument("out", nargs="?", type=output_file, default=None,
                   help="repair: the repaired file to write")
    p.add_argument("--overwrite", action="store_true", help="repair: replace OUT if it exists")
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    if args.action == "check":
        s = read_session(args.file)
        out.emit({"file": str(s.path), "complete": s.complete, "damaged": s.damaged,
                  "problem": s.problem, "frames": len(s.frames), "messages": s.messages,
                  "exit_status": s.exit_status},
                 s.describe() + ("" if s.whole else
                                 f"\nnot whole: `inchworm-lab session repair {s.path} OUT.mcap`"))
        return 0 if s.whole else 1
    if args.out is None:
        raise UsageError("repair needs the file to write: session repair IN OUT")
    refuse_existing(args.out, args.overwrite, "OUT")
    r = repair(args.file, args.out)
    lost = (f"; {len(r.damaged)} damaged chunk(s) skipped: " + "; ".join(r.damaged)
            if r.damaged else "")
    out.emit(r, f"{r.out}: {r.frames} frames, {r.messages} messages from {r.source} ("
                + ("it was complete" if r.complete_before else f"it ended early: {r.problem}")
                + f"{lost})")
    return 0
