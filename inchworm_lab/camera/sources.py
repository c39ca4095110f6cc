"""Frame sources by path or index: a video file, a folder of images, an OpenCV device."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import InchwormError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


class SourceError(InchwormError, ValueError):
    """A frame source that cannot be opened; says which and why."""


def frames(source: str | int, fps: float | None = None, grey: bool = True
           ) -> Iterator[tuple[float, np.ndarray]]:
    """Yield (t_s, frame). Folders are read in name order at `fps` (required); videos carry
    their own timestamps; an integer (or digit string) opens a camera device."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        cap = cv2.VideoCapture(int(source))
        if not cap.isOpened():
            raise SourceError(f"camera device {source} could not be opened")
        yield from _capture(cap, str(source), grey)
        return
    path = Path(source)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise SourceError(f"{path}: no images in this folder")
        if not fps:
            raise SourceError(f"{path}: an image folder needs --fps")
        for i, f in enumerate(files):
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
            if img is None:
                raise SourceError(f"{f}: not a readable image")
            yield i / fps, img
        return
    if not path.exists():
        raise SourceError(f"{path}: no such video or folder")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SourceError(f"{path}: OpenCV cannot decode this video")
    yield from _capture(cap, str(path), grey)


def _capture(cap, name: str, grey: bool):
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            yield t, (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey and img.ndim == 3 else img)
    finally:
        cap.release()


def count_frames(source: str | int) -> int:
    """Frames in a folder or video (0 when unknown, e.g. a live camera)."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        return 0
    path = Path(source)
    if path.is_dir():
        return sum(1 for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    cap = cv2.VideoCapture(str(path))
    try:
        return max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    finally:
        cap.release()
