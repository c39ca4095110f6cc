"""The project's error base class.

Every error that a user can cause (a bad file, an option out of range, an unreachable board, an
infeasible shape) is an `InchwormError`: the CLI prints its message on one line and exits 2.
Anything else is a bug and shows its traceback (exit 1).
"""

from __future__ import annotations


class InchwormError(Exception):
    """A user-facing error: what was wrong, where, and what to do."""


class UsageError(InchwormError, ValueError):
    """An option or argument that cannot work (checked before any work starts)."""
