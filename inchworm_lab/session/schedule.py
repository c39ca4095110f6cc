"""What a session commanded the board, read from its metadata and command records: the gait of
each cycle (the run's gait, and the gaits a controller sent with SET_NEXT_GAIT from the cycle
each took effect in) and the board's duty cap.

A replay's open-loop prediction and identification (studies/identify) both need this schedule;
it is the pure part of experiment/replay.py's `_prediction`, a layer down so that studies can
read it.
"""

from __future__ import annotations

import json

from .. import events as ev
from ..model.command import GaitCommand
from .reader import Session

#: the board's duty cap when a session does not record its limits (board/sim.py Limits)
DEFAULT_DUTY_CAP_PERMILLE = 800


def gait_schedule(session: Session) -> list[GaitCommand] | None:
    """The gait of each of the run's cycles (index k - 1 for cycle k), or None for a session
    without a board gait (a tracked video)."""
    meta = session.metadata.get("session", {})
    if "gait_json" not in meta:
        return None
    gaits = [GaitCommand.from_dict(json.loads(meta["gait_json"]))] * int(meta.get("cycles", 1))
    for c in session.of(ev.Command):
        if c.name == "SET_NEXT_GAIT":
            args = {k: v for k, v in c.args.items() if k not in ("controller", "from_cycle")}
            k = int(c.args["from_cycle"]) - 1
            gaits[k:] = [GaitCommand.from_dict(args)] * (len(gaits) - k)
    return gaits


def duty_cap_permille(session: Session) -> int:
    """The duty cap the board ran under (its recorded limits), else the board's default."""
    text = session.metadata.get("session", {}).get("board_limits_json")
    if not text:
        return DEFAULT_DUTY_CAP_PERMILLE
    return int(json.loads(text).get("limits", {}).get("duty_cap_permille",
                                                        DEFAULT_DUTY_CAP_PERMILLE))
