"""Option types that check their range and paths when the command line is parsed (before
any work starts), with one-line messages."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import UsageError


def int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside {lo}..{hi}")
        return v
    parse.__name__ = f"integer in {lo}..{hi}"
    return parse


def float_in(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo) or (
                hi_open and v == hi):
            left, right = "(" if lo_open else "[", ")" if hi_open else "]"
            raise argparse.ArgumentTypeError(f"{text} is outside {left}{lo:g}, {hi:g}{right}")
        return v
    parse.__name__ = "number"
    return parse


def existing_file(text: str) -> Path:
    p = Path(text)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{text}: " + ("is a folder, not a file" if p.is_dir()
                                                        else "no such file"))
    return p


def output_file(text: str) -> Path:
    """A file to be written: not a folder, in a folder that exists, and writable there (tried
    now, so that an output that cannot be written fails before the work, not after it)."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder; give a file name")
    if not p.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: the folder {p.parent} does not exist")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{text}: cannot be written ({exc.strerror})") from None
    if not existed:
        p.unlink(missing_ok=True)
    return p


def output_folder(text: str) -> Path:
    """A folder to be written into (created, with its parents): not an existing file."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a file; give a folder")
    anc = next((a for a in p.absolute().parents if a.exists()), None)
    if anc is not None and not anc.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {anc} is a file, not a folder")
    return p


SECONDS = float_in(0.0, 3600.0, lo_open=True)
SECONDS_OR_ZERO = float_in(0.0, 3600.0)


FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def figure_file(text: str) -> Path:
    """An image file to be written, by a suffix matplotlib writes."""
    p = output_file(text)
    if p.suffix.lower() not in FIGURE_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text}: a figure needs one of the suffixes {', '.join(FIGURE_SUFFIXES)}")
    return p


def refuse_existing(path: Path | None, overwrite: bool, option: str) -> None:
    """A session or recording is not replaced by accident: an existing file needs
    --overwrite."""
    if path is not None and path.exists() and path.stat().st_size > 0 and not overwrite:
        raise UsageError(f"{path} exists: give --overwrite to replace it, or another {option}")
