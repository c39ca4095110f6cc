"""The one progress interface of the library.

Long library calls take a `progress: Progress` argument (default `SILENT`) and report through it;
they never draw anything themselves. The CLI passes a drawn implementation (tqdm, on stderr,
silent under --json/--quiet); tests can pass a recorder.

    task = progress.task("frames", total=240)
    for frame in ...:
        task.advance()
        task.describe("cycle 2 | 58 fps | 7/7 markers")
    task.close()
    progress.note("building the shape surrogate (first run for this robot, ~20 s)")
"""

from __future__ import annotations

from typing import Protocol


class Task(Protocol):
    def advance(self, n: int = 1) -> None:
        """n more units done."""

    def update(self, done: int, total: int | None = None) -> None:
        """Set the count done (and the total, when it changes, e.g. a refining build)."""

    def describe(self, text: str) -> None:
        """A live status text shown beside the bar."""

    def close(self) -> None:
        """The task is over (finished or abandoned)."""


class Progress(Protocol):
    def task(self, label: str, total: int | None = None, unit: str = "it") -> Task:
        """Start a task of `total` units (None: unknown, e.g. a live camera)."""

    def note(self, text: str) -> None:
        """A one-off line, e.g. that a first run compiles kernels."""


class _SilentTask:
    def advance(self, n: int = 1) -> None:
        pass

    def update(self, done: int, total: int | None = None) -> None:
        pass

    def describe(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


class Silent:
    """Reports nothing (the default of every library call)."""

    def task(self, label: str, total: int | None = None, unit: str = "it") -> Task:
        return _SilentTask()

    def note(self, text: str) -> None:
        pass


SILENT: Progress = Silent()
