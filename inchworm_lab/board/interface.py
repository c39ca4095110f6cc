"""The board as the experiment sees it: one interface, a real and a simulated implementation.

`driver.Board` implements it over any pyserial URL. The simulated board is not a second Python
class but the same driver over `sim://` (`protocol_sim`), so the bytes the experiment sends to
a simulated rig are the bytes a XIAO receives; the firmware-in-the-loop build of the C++ core
is reached the same way through a pseudo-terminal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

from ..progress import Progress
from .protocol import GaitCommand


@runtime_checkable
class BoardDevice(Protocol):
    @property
    def url(self) -> str: ...

    @property
    def info(self) -> dict[str, Any]:
        """Firmware, protocol, board id and capabilities from the handshake."""

    @property
    def telemetry(self) -> Sequence[Any]: ...

    @property
    def limits(self) -> dict[str, int]:
        """The limits the board holds, as this session set them (its defaults otherwise)."""

    @property
    def limits_log(self) -> list[dict]:
        """Every limit change this session made (time, limits, whether hotter)."""

    @property
    def reset_cause(self) -> str:
        """Why the board last reset, by name, as it said at the handshake."""

    @property
    def led_edges(self) -> Sequence[Any]: ...

    @property
    def listeners(self) -> list[Callable[[Any], None]]:
        """Called from the reader thread with every telemetry sample and LED edge."""

    @property
    def clock(self) -> Any:
        """Board µs -> host ns (`to_host_ns`), fitted live from the telemetry."""

    @property
    def failure(self) -> Exception | None:
        """The error that ended the connection (None while it is alive)."""

    def set_gait(self, gait: GaitCommand) -> None: ...

    def set_next_gait(self, gait: GaitCommand) -> None:
        """The gait of the next cycle while one runs (swapped in at the cycle boundary,
        checked against the board's limits first; refused with the reason otherwise)."""

    def start(self, cycles: int) -> None: ...

    def stop(self) -> None:
        """Outputs off (confirmed by the board's ACK)."""

    def estop(self) -> None: ...

    def heartbeat(self) -> None: ...

    def status(self) -> dict[str, Any]: ...

    def ping(self) -> float: ...

    def run_gait(self, gait: GaitCommand, cycles: int, progress: Progress = ...) -> Any: ...

    def close(self) -> None:
        """Coils off, threads stopped, port closed (idempotent)."""
