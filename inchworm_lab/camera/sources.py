"""Frame sources: one interface, several devices.

A `FrameSource` yields `Frame`s stamped with integer nanoseconds and is closed when done; the
experiment and the offline tracker cannot tell the implementations apart:

* `ImageFolderSource`: a folder of stills in name order at a given frame rate;
* `VideoFileSource`: a video file, with its own timestamps (offline), or played at its own
  frame rate on the host clock (`realtime=True`: it stands in for a camera);
* `CaptureSource`: an OpenCV capture (device index, device path or stream URL), stamped with
  the host's monotonic clock; where the camera delivers MJPEG the encoded bytes come with
  each frame, so a recorder can keep them without re-encoding.

`open_source(text)` picks one by what the text names. Two more wrap a source or a renderer:

* `ThreadedSource`: a live source read by a capture thread, the oldest frame dropped (and
  counted) when the consumer falls behind;
* `RenderedSource`: frames drawn on demand at virtual frame times (the simulated camera of
  the simulated rig, `scene://`), delivered as an MJPEG webcam delivers them.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from ..errors import InchwormError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


class SourceError(InchwormError, ValueError):
    """A frame source that cannot be opened or read; says which and why."""


@dataclass(frozen=True)
class Frame:
    index: int                  # position in the stream, from 0
    t_ns: int                   # capture time: host monotonic ns (live), video time (files)
    image: np.ndarray           # BGR (H, W, 3) or grey (H, W), uint8
    jpeg: bytes | None = field(default=None, repr=False)  # the device's own encoding

    @property
    def t_s(self) -> float:
        return self.t_ns / 1e9


@runtime_checkable
class FrameSource(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def fps(self) -> float | None:
        """Nominal frames per second (None when unknown)."""

    @property
    def frame_count(self) -> int | None:
        """Frames in the source (None for a live camera)."""

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, *exc: object) -> None: ...

    def frames(self) -> Iterator[Frame]:
        """The frames, in order; ends at the end of a file, raises SourceError on a device
        that stops delivering."""

    def close(self) -> None:
        """Release the device (idempotent)."""


def _to_grey(img: np.ndarray, grey: bool) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey and img.ndim == 3 else img


class _Closing:
    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        pass


class ImageFolderSource(_Closing):
    """Stills in name order, `fps` apart."""

    def __init__(self, folder: str | Path, fps: float | None, grey: bool = True):
        self.path = Path(folder)
        self.name = str(folder)
        self.files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise SourceError(f"{self.path}: no images in this folder")
        if not fps or fps <= 0:
            raise SourceError(f"{self.path}: an image folder needs a frame rate (--fps)")
        self.fps, self.grey = float(fps), grey
        self.frame_count: int | None = len(self.files)

    def frames(self) -> Iterator[Frame]:
        flag = cv2.IMREAD_GRAYSCALE if self.grey else cv2.IMREAD_COLOR
        for i, f in enumerate(self.files):
            img = cv2.imread(str(f), flag)
            if img is None:
                raise SourceError(f"{f}: not a readable image")
            yield Frame(i, round(i * 1e9 / self.fps), img)


class VideoFileSource(_Closing):
    """A video file. Offline it yields as fast as it decodes, stamped with the video's own
    time; with `realtime` it plays at its frame rate, stamped with the host clock (frames the
    consumer is too slow for are still delivered: a recorder sees late frames as such)."""

    def __init__(self, path: str | Path, grey: bool = True, realtime: bool = False):
        self.path = Path(path)
        self.name = str(path)
        if not self.path.exists():
            raise SourceError(f"{self.path}: no such video or folder")
        self.cap = cv2.VideoCapture(str(self.path))
        if not self.cap.isOpened():
            raise SourceError(f"{self.path}: OpenCV cannot decode this video")
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps: float | None = float(fps) if fps and fps > 0 else None
        n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count: int | None = n if n > 0 else None
        self.grey, self.realtime = grey, realtime
        self._used = False

    def frames(self) -> Iterator[Frame]:
        """The frames from the first, each call (a second pass reopens the file: seeking
        back is not exact in every container)."""
        if self._used:
            self.cap.release()
            self.cap = cv2.VideoCapture(str(self.path))
        self._used = True
        start = time.monotonic_ns()
        i = 0
        while True:
            ok, img = self.cap.read()
            if not ok:
                return
            video_ns = round(self.cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6)
            if self.realtime:
                due = start + video_ns
                wait = due - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait / 1e9)
                t_ns = max(due, time.monotonic_ns()) if wait > 0 else time.monotonic_ns()
            else:
                t_ns = video_ns
            yield Frame(i, t_ns, _to_grey(img, self.grey))
            i += 1

    def close(self) -> None:
        self.cap.release()


class CaptureSource(_Closing):
    """A live OpenCV capture; asks for MJPEG and, where the backend passes the encoded frames
    through, keeps each frame's JPEG bytes beside the decoded image."""

    def __init__(self, device: int | str, grey: bool = True, size: tuple[int, int] | None = None,
                 fps: float | None = None, timeout_s: float = 2.0):
        self.name = f"camera {device}"
        try:
            self.cap = cv2.VideoCapture(device)
        except (cv2.error, OverflowError, TypeError) as exc:
            raise SourceError(f"{self.name} could not be opened: {exc}") from None
        if not self.cap.isOpened():
            raise SourceError(f"{self.name} could not be opened")
        self.cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*"MJPG"))
        if size:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
        if fps:
            self.cap.set(cv2.CAP_PROP_FPS, fps)
        got = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps: float | None = float(got) if got and got > 0 else fps
        self.frame_count: int | None = None
        self.grey, self.timeout_s = grey, timeout_s
        # raw MJPEG pass-through (V4L2 and some other backends): read() returns the bytes
        self.passthrough = bool(self.cap.set(cv2.CAP_PROP_CONVERT_RGB, 0))

    def frames(self) -> Iterator[Frame]:
        i = 0
        last_ok = time.monotonic()
        while True:
            ok, img = self.cap.read()
            t_ns = time.monotonic_ns()
            if not ok or img is None:
                if time.monotonic() - last_ok > self.timeout_s:
                    raise SourceError(f"{self.name}: no frame for {self.timeout_s:g} s "
                                      "(camera unplugged?)")
                time.sleep(0.005)
                continue
            last_ok = time.monotonic()
            jpeg = None
            if img.ndim == 2 and img.shape[0] == 1 or img.ndim == 1:
                jpeg = img.tobytes()
                decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
                if decoded is None:
                    continue  # a corrupt frame from the device: skip it, keep the stream
                img = decoded
            yield Frame(i, t_ns, _to_grey(np.asarray(img), self.grey), jpeg)
            i += 1

    def close(self) -> None:
        self.cap.release()


def open_source(text: str | int, fps: float | None = None, grey: bool = True,
                realtime: bool = False) -> FrameSource:
    """A device index ("0") or capture URL (rtsp://, http://), an image folder, or a video
    file; `fps` is needed for a folder, `realtime` plays a file at its own rate."""
    if isinstance(text, int) or str(text).isdigit():
        return CaptureSource(int(text), grey, fps=fps)
    s = str(text)
    if "://" in s:
        return CaptureSource(s, grey, fps=fps)
    path = Path(s)
    if path.is_dir():
        return ImageFolderSource(path, fps, grey)
    if s.startswith("/dev/"):
        return CaptureSource(s, grey, fps=fps)
    return VideoFileSource(path, grey, realtime)


class ThreadedSource:
    """Reads a live source in a capture thread; when the consumer falls behind the oldest
    queued frame is dropped (and counted), so the newest is always processed. Frames are
    restamped from host monotonic ns to session time (+ offset_ns)."""

    def __init__(self, source: FrameSource, offset_ns: int, depth: int = 4):
        self.source, self.offset_ns = source, offset_ns
        self.name, self.fps, self.frame_count = source.name, source.fps, source.frame_count
        self.dropped = 0
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._capture, name="capture", daemon=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _capture(self) -> None:
        try:
            for f in self.source.frames():
                if self._stop.is_set():
                    return
                f = Frame(f.index, f.t_ns + self.offset_ns, f.image, f.jpeg)
                while True:
                    try:
                        self._queue.put_nowait(f)
                        break
                    except queue.Full:
                        try:
                            self._queue.get_nowait()
                            self.dropped += 1
                        except queue.Empty:
                            pass
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self._error = exc
        finally:
            while True:  # the end mark, never blocking on a consumer that has gone
                try:
                    self._queue.put_nowait(None)
                    break
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                    except queue.Empty:
                        pass

    def frames(self) -> Iterator[Frame]:
        if not self._thread.is_alive():
            self._thread.start()
        while True:
            f = self._queue.get()
            if f is None:
                if self._error is not None:
                    raise SourceError(f"{self.name}: camera lost: {self._error}")
                return
            yield f

    def close(self) -> None:
        """Stop the capture thread, then release the source: releasing a capture while its
        thread is inside a read frees what the read is using (OpenCV aborted the process
        so). A thread still reading after 5 s keeps its source (leaked, not crashed)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():
                return
        self.source.close()


class RenderedSource:
    """Frames drawn on demand: frame i at virtual time i / fps (µs) by `render(t_us)`, which
    returns the image (uint8) and the frame's session time (ns); JPEG-encoded at `quality`
    and decoded again, the image and the bytes delivered as an MJPEG webcam delivers them.
    `lose_at_s` > 0: no frame from then on (a camera unplugged)."""

    def __init__(self, name: str, fps: float, render: Callable[[int], tuple[np.ndarray, int]],
                 quality: int = 90, lose_at_s: float = 0.0):
        self.name, self.fps, self.frame_count = name, fps, None
        self._render, self.quality, self.lose_at_s = render, quality, lose_at_s

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frames(self) -> Iterator[Frame]:
        params = [cv2.IMWRITE_JPEG_QUALITY, self.quality]
        i = 0
        while True:
            t_us = int(round(i * 1e6 / self.fps))
            if self.lose_at_s > 0 and t_us >= self.lose_at_s * 1e6:
                raise SourceError(f"{self.name}: no frame after {self.lose_at_s:g} s "
                                  "(simulated camera loss)")
            img, t_ns = self._render(t_us)
            ok, jpeg = cv2.imencode(".jpg", img, params)
            if not ok:
                raise SourceError(f"{self.name}: JPEG encoding failed")
            decoded = cv2.imdecode(jpeg, cv2.IMREAD_GRAYSCALE if img.ndim == 2
                                   else cv2.IMREAD_COLOR)
            if decoded is None:
                raise SourceError(f"{self.name}: JPEG decoding failed")
            yield Frame(i, t_ns, decoded, jpeg.tobytes())
            i += 1

    def close(self) -> None:
        pass
