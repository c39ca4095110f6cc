"""The experiment's hook: after each gait cycle, a controller sees what the cycle did and may
hand the board the gait for a later cycle.

    class MyController:
        name = "mine"
        def on_cycle(self, result: CycleResult) -> GaitCommand | None:
            ...  # None: keep the gait

The engine (`experiment.run`) calls `on_cycle` once per complete cycle, in order, with the
cycle's summary, the gait it ran and the A(t) the camera measured in it; a returned gait goes
to the board as the next cycle's (the board swaps it in at a cycle boundary, checked against
its ceilings and heat budget first), is recorded in the session as a SET_NEXT_GAIT command, and
the cycle bounds and the open-loop prediction follow it from the cycle it takes effect in.
`step_event` is the controller's state after it, recorded in the session (`/control`).
`OpenLoop` (the default) never changes the gait; `ilc.ShapeILC` learns the gait that makes
the measured A(t) follow a target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .. import events as ev
from ..model.command import GaitCommand


@dataclass(frozen=True)
class CycleResult:
    """What one complete cycle did, as the controller sees it."""

    summary: ev.CycleSummary
    gait: GaitCommand               # what the board ran in this cycle
    #: the cycle's fitted frames: time from the cycle's start (s), A and its 1-sigma
    t_s: np.ndarray
    a_left: np.ndarray
    a_right: np.ndarray
    sigma_left: np.ndarray
    sigma_right: np.ndarray
    #: the board's fault flags in its latest telemetry (0: none)
    faults: int
    #: cycles of the run after this one
    cycles_left: int


class Controller(Protocol):
    @property
    def name(self) -> str: ...

    def on_cycle(self, result: CycleResult) -> GaitCommand | None:
        """The gait for the next cycle the board can still change, or None to keep it."""

    def step_event(self) -> ev.ControlStep | None:
        """Its state after the last on_cycle, for the session file (None: nothing to
        record)."""


class OpenLoop:
    """The gait as commanded, every cycle."""

    name = "open loop"

    def on_cycle(self, result: CycleResult) -> GaitCommand | None:
        return None

    def step_event(self) -> ev.ControlStep | None:
        return None
