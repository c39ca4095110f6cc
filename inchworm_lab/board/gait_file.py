"""A gait as a file: what the board runs, per side, in its own units (ms, permille).

    [gait]
    period_ms = 12000
    [gait.left]
    start_ms = 0
    rise_ms = 2000
    on_ms = 4000
    fall_ms = 0
    duty_permille = 750
    [gait.right]
    start_ms = 2000
    ...

`board run-gait --gait FILE` and `run --gait FILE` read it; the two sides may differ in every
field (the paper's do).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from ..errors import InchwormError
from .protocol import GaitCommand, SideGait


class GaitFileError(InchwormError, ValueError):
    """A gait file that is missing, malformed or not a gait the board would run."""


SIDE_FIELDS = tuple(f.name for f in dataclasses.fields(SideGait))


def read_gait(path: str | Path) -> GaitCommand:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GaitFileError(f"{p}: no such gait file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GaitFileError(f"{p}: not a gait file: {exc}") from None
    table = data.get("gait")
    if not isinstance(table, dict):
        raise GaitFileError(f"{p}: no [gait] table")
    unknown = sorted(set(table) - {"period_ms", "left", "right"})
    if unknown:
        raise GaitFileError(f"{p}: unknown key(s) {unknown} in [gait]")
    sides = []
    for name in ("left", "right"):
        side = table.get(name)
        if not isinstance(side, dict):
            raise GaitFileError(f"{p}: no [gait.{name}] table")
        bad = sorted(set(side) - set(SIDE_FIELDS))
        missing = [k for k in SIDE_FIELDS if k not in side]
        if bad or missing:
            raise GaitFileError(f"{p}: [gait.{name}] " + (f"has unknown {bad}" if bad else
                                                           f"lacks {missing}"))
        if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**32
                   for v in side.values()):
            raise GaitFileError(f"{p}: [gait.{name}] takes whole numbers of ms and permille")
        sides.append(SideGait(**side))
    period = table.get("period_ms")
    if not isinstance(period, int) or isinstance(period, bool) or not 0 < period < 2**32:
        raise GaitFileError(f"{p}: period_ms must be a positive whole number of ms")
    gait = GaitCommand(period, *sides)
    for name, s in zip(("left", "right"), gait.sides, strict=True):
        if not s.valid(period):
            raise GaitFileError(
                f"{p}: the {name} side is not a gait the board runs: it needs 0 < rise_ms <= "
                f"on_ms, start_ms + on_ms + fall_ms <= period_ms ({period}) and duty_permille "
                "<= 1000")
    return gait


def gait_toml_text(g: GaitCommand, comment: str = "") -> str:
    """The gait file read_gait reads back (the comment's lines prefixed with #)."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines += ["[gait]", f"period_ms = {g.period_ms}"]
    for name, s in zip(("left", "right"), g.sides, strict=True):
        lines.append(f"[gait.{name}]")
        lines += [f"{k} = {getattr(s, k)}" for k in SIDE_FIELDS]
    return "\n".join(lines) + "\n"
