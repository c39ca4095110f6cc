"""An experiment as a stream of typed documents (after bluesky's RunEngine).

A run emits these events to any number of sinks (the MCAP recorder, the rerun view, the
progress line, the per-cycle table, a list in a test); a replay reads the same events back
from the file and feeds the same sinks. Times are integer nanoseconds on the host's clock
(capture time for frames); board times stay beside them in board µs, never mixed.

    SessionStart  metadata: calibrations, gait, versions, host, rig
    Frame         a camera frame (encoded bytes), its markers and the A(t) fit
    Telemetry     the board's periodic state (duty, LEDs, cycle, faults)
    LedEdge       an LED switching on the board (the sync marks)
    Command       a command the host sent the board
    TwinState     the simulated rig's truth (simulated runs only)
    CycleSummary  one gait cycle: measured displacement beside both predictions
    LogMessage    a line the run reported (a warning, a fault, how it ended)
    SessionStop   how the run ended (exit status and message)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

#: topics, one per event type (the MCAP channel names)
TOPICS = {
    "Frame": "/camera/image",
    "Telemetry": "/board/telemetry",
    "LedEdge": "/board/led_edge",
    "Command": "/board/command",
    "TwinState": "/twin",
    "CycleSummary": "/cycle",
}


@dataclass(frozen=True)
class SessionStart:
    t_ns: int
    metadata: dict[str, str]            # every value a string (MCAP metadata records)


@dataclass(frozen=True)
class Frame:
    t_ns: int                           # capture time
    index: int
    width: int
    height: int
    image_format: str                   # "jpeg" or "png"
    data: bytes = field(repr=False)     # the encoded image, as recorded
    markers_px: np.ndarray = field(repr=False)      # (K, 2), NaN where not seen
    curve_px: np.ndarray = field(repr=False)        # (M, 2) the fitted body, empty if no fit
    fit_ok: bool = False
    a_left: float = float("nan")
    a_right: float = float("nan")
    sigma_a_left: float = float("nan")
    sigma_a_right: float = float("nan")
    foot_x_mm: float = float("nan")     # the left foot in the locomotion plane
    foot_y_mm: float = float("nan")
    theta_rad: float = float("nan")
    residual_rms_mm: float = float("nan")
    markers_seen: int = 0
    dropped_before: int = 0             # frames the pipeline dropped just before this one
    publish_ns: int = 0                 # wall clock when the event was made (for recovery)
    sigma_foot_x_mm: float = float("nan")   # the foot x's 1-sigma from the fit (NaN: unknown)
    #: the same in the locomotion plane, mm (as oriented: +y away from the ground): the
    #: markers (K, 2), NaN where not seen, and the fitted body (M, 2), empty if no fit; empty
    #: where unknown (a frame read back from a file, where /scene holds them for viewers:
    #: `replay --refit` computes them again)
    markers_mm: np.ndarray = field(default_factory=lambda: np.empty((0, 2)), repr=False)
    curve_mm: np.ndarray = field(default_factory=lambda: np.empty((0, 2)), repr=False)
    #: the camera's pose in the plane: (x, y, z) mm and the rotation (qx, qy, qz, qw) of its
    #: optical frame (x right, y down, z forward); () where unknown
    camera_in_plane: tuple[float, ...] = ()


@dataclass(frozen=True)
class Telemetry:
    t_ns: int
    board_us: int
    cycle: int
    phase_ms: int
    duty_left: int
    duty_right: int
    leds: int
    faults: int


@dataclass(frozen=True)
class LedEdge:
    t_ns: int
    board_us: int
    led: int                            # 0 left, 1 right
    level: int


@dataclass(frozen=True)
class Command:
    t_ns: int
    name: str
    args: dict[str, Any]


@dataclass(frozen=True)
class TwinState:
    t_ns: int
    a_left: float
    a_right: float
    foot_x_mm: float


@dataclass(frozen=True)
class CycleSummary:
    t_ns: int                           # when the cycle ended
    cycle: int                          # from 1
    start_ns: int
    end_ns: int
    measured_mm: float                  # foot displacement the camera measured
    predicted_open_loop_mm: float       # the model from the commanded gait, before the run
    predicted_measured_a_mm: float      # the model driven by the measured A(t)
    twin_mm: float = float("nan")       # the simulated rig's truth (NaN on a real rig)
    complete: bool = True               # False: the run ended inside this cycle


@dataclass(frozen=True)
class ControlStep:
    """A closed-loop controller's state after a cycle (experiment/ilc.py)."""

    t_ns: int
    cycle: int                          # the cycle it learned from (from 1)
    controller: str
    frozen: bool                        # the command was kept, without learning
    reason: str                         # why it was kept ("" when it learned)
    gain_left: float                    # the learning gain used (NaN: none)
    gain_right: float
    rms_error_left: float               # RMS of target - measured A over the cycle
    rms_error_right: float
    peak_error_left: float              # |measured peak - target peak| / target peak
    peak_error_right: float
    coil_left_gain: float               # the controller's model of each coil, refitted
    coil_left_tau_heat_s: float
    coil_left_tau_cool_s: float
    coil_right_gain: float
    coil_right_tau_heat_s: float
    coil_right_tau_cool_s: float
    #: the gait sent (GaitCommand.values(): period, then per side start, rise, on, fall,
    #: duty), or () when none was
    command: tuple[int, ...] = ()


#: LogMessage levels (foxglove.Log's)
DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5


@dataclass(frozen=True)
class LogMessage:
    """A line the run reported: a library warning during the run, a fault, how it ended."""

    t_ns: int
    level: int                          # INFO, WARNING, ERROR, ... (above)
    name: str                           # who said it (a logger's name, "run")
    message: str


@dataclass(frozen=True)
class SessionStop:
    t_ns: int
    exit_status: str                    # "ok", "interrupted", "error"
    message: str = ""
    #: what the run found out on the way, for the end record (every value a string): which
    #: side of the locomotion plane was up ("ground_json")
    metadata: dict[str, str] = field(default_factory=dict)


Event = SessionStart | Frame | Telemetry | LedEdge | Command | TwinState | CycleSummary | \
    ControlStep | LogMessage | SessionStop


class Sink(Protocol):
    """Receives every event of a run (or a replay), in time order of emission."""

    def handle(self, event: Event) -> None: ...

    def close(self) -> None:
        """The stream is over (called once, from a finally)."""
