"""The board's LED edges as a file: what `board run-gait --edges` writes and `track
--board-edges` reads to map video time to board time.

Format: JSON, either a list of the left LED's rising edges in board µs (the original form), or
{"rising_edges_us": [...], "edges": [{"board_us", "led", "level"}, ...], ...}.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from ..errors import InchwormError


class EdgesFileError(InchwormError, ValueError):
    """A board-edges file that is missing or not in the format above."""


def read_rising_edges_us(path: str | Path) -> list[int]:
    """The left LED's rising edges (board µs, ascending) from an edges file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise EdgesFileError(f"{p}: no such board-edges file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EdgesFileError(f"{p}: not a board-edges JSON file ({exc})") from None
    if isinstance(data, dict):
        data = data.get("rising_edges_us")
    if not isinstance(data, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in data):
        raise EdgesFileError(f"{p}: expected a list of board µs (or an object with "
                             "'rising_edges_us')")
    if len(data) < 2:
        raise EdgesFileError(f"{p}: needs at least 2 rising edges, has {len(data)}")
    return sorted(int(v) for v in data)


def read_edges(path: str | Path) -> list[tuple[int, int, int]]:
    """Every edge (board µs, led, level) of an edges file written by `write_edges`."""
    p = Path(path)
    read_rising_edges_us(p)  # the same checks and messages
    data = json.loads(p.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or not isinstance(data.get("edges"), list):
        raise EdgesFileError(f"{p}: has rising edges only; `board run-gait --edges` writes "
                             "every edge")
    try:
        return [(int(e["board_us"]), int(e["led"]), int(e["level"])) for e in data["edges"]]
    except (KeyError, TypeError, ValueError):
        raise EdgesFileError(f"{p}: an edge needs board_us, led and level") from None


def write_edges(path: str | Path, edges: Iterable, port: str = "") -> Path:
    """Write LED edges (objects with board_us, led, level) as an edges file."""
    rows = [{"board_us": int(e.board_us), "led": int(e.led), "level": int(e.level)}
            for e in edges]
    data = {"port": port,
            "rising_edges_us": [r["board_us"] for r in rows if r["led"] == 0 and r["level"]],
            "edges": rows}
    p = Path(path)
    p.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return p
