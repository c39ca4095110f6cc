"""Write a run's events to an MCAP session file as they happen.

Channels (protobuf; Foxglove well-known schemas where one fits):

    /camera/image        foxglove.CompressedImage   the frame as the camera encoded it
    /camera/annotations  foxglove.ImageAnnotations  markers (points) and fitted body (line)
    /camera/markers      inchworm.Markers           marker px (NaN: not seen), fitted curve px
    /fit                 inchworm.ShapeFit          A(t), its uncertainty, pose, residual
    /board/telemetry     inchworm.BoardTelemetry    duty, LEDs, cycle, faults
    /board/led_edge      inchworm.LedEdge           the sync marks, board µs
    /board/command       inchworm.BoardCommand      what the host sent
    /twin                inchworm.TwinState         the simulated rig's truth
    /cycle               inchworm.CycleSummary      measured displacement beside the predictions
    /control             inchworm.ControlStep       a closed-loop controller's state per cycle
    /scene               foxglove.SceneUpdate       ground, fitted body and markers in 3D (m)
    /tf                  foxglove.FrameTransforms   world -> plane -> body, plane -> camera
    /camera/calibration  foxglove.CameraCalibration the camera's intrinsics (images' frame)
    /log                 foxglove.Log               warnings, faults, how the run ended

(session/scene3d.py states the 3D frames: world, plane, body, camera.)

Metadata records: "session" (calibrations, gait, versions, host, start time) at the start,
"session_end" (exit status, message) at the end. Log times are the events' capture times in
integer ns; publish times the wall clock when the event was made.

Crash safety: events are written by a writer thread and the chunk in progress is closed and
the file flushed at least every `flush_s` (0.5 s), so a killed process loses at most the last
second; `finish` writes the index, and always runs (call it from a finally).

Disk space: the file is not started with less than `min_free_bytes` free on its disk, and the
writer looks again at every flush: below the margin it stops writing and the next event the
run hands it raises (the run then ends as on any error: coils off, the file finalised, its
index written in the margin left), instead of filling the disk mid-chunk (1080p JPEG frames
come at ~12 MB/s).
"""

from __future__ import annotations

import json
import logging
import queue
import shutil
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from .. import __version__
from .. import events as ev
from ..errors import InchwormError
from . import schemas
from .scene3d import SceneState, log_message

log = logging.getLogger(__name__)

FRAME_ID = "camera"  # the images' frame: scene3d.CAMERA
_STOP = object()
#: the free space a session file keeps on its disk (the index and footer need far less)
MIN_FREE_BYTES = 256 * 1024 * 1024


class SessionFileError(InchwormError):
    """A session file that cannot be written or read."""


def _stamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def _color(r: float, g: float, b: float, a: float = 1.0):
    from foxglove_schemas_protobuf.Color_pb2 import Color
    return Color(r=r, g=g, b=b, a=a)


class SessionWriter:
    """A Sink that records every event to `path` (MCAP)."""

    def __init__(self, path: str | Path, flush_s: float = 0.5, chunk_size: int = 256 * 1024,
                 queue_frames: int = 256, min_free_bytes: int = MIN_FREE_BYTES):
        self.path = Path(path)
        self.min_free_bytes = min_free_bytes
        low = self._low_disk()
        if low:
            raise SessionFileError(f"{self.path}: {low}; free some space or write elsewhere")
        try:
            self._fh = open(self.path, "wb")
        except OSError as exc:
            raise SessionFileError(f"{self.path}: cannot write the session file: {exc}") from None
        # JPEG frames do not compress: chunks uncompressed, small, flushed often
        self._mcap = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._mcap.start(profile="", library=f"inchworm-lab {__version__}")
        self._channels: dict[str, int] = {}
        self.flush_s = flush_s
        self._queue: queue.Queue = queue.Queue(maxsize=queue_frames)
        self._failure: BaseException | None = None
        self._end: ev.SessionStop | None = None
        self._scene = SceneState()
        self.messages = 0
        self._thread = threading.Thread(target=self._loop, name="session-writer", daemon=True)
        self._thread.start()

    # -- the sink ------------------------------------------------------------------------------
    def handle(self, event: ev.Event) -> None:
        """Queue an event (blocks when the writer is behind: the file never drops data; raises
        once the writer has stopped, as on a full disk, instead of waiting on a queue nobody
        drains)."""
        while True:
            if self._failure is not None:
                raise SessionFileError(f"{self.path}: writing failed: {self._failure}")
            if not self._thread.is_alive():
                raise SessionFileError(f"{self.path}: the session writer has stopped")
            try:
                self._queue.put(event, timeout=0.1)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        """Write what is queued, the index and the footer; idempotent."""
        while self._thread.is_alive():
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join()
        try:
            if not self._fh.closed:
                self._mcap.finish()
                self._fh.close()
        except (OSError, ValueError) as exc:
            raise SessionFileError(f"{self.path}: finishing the file failed: {exc}") from None
        if self._failure is not None:
            raise SessionFileError(f"{self.path}: writing failed: {self._failure}")

    def _low_disk(self) -> str | None:
        """Why the disk is too full to go on writing (None: enough space)."""
        try:
            free = shutil.disk_usage(self.path.parent if str(self.path.parent) else ".").free
        except OSError:
            return None  # cannot tell (a special file system): let the writes say
        if free >= self.min_free_bytes:
            return None
        return (f"the disk is nearly full ({free / 2**20:.0f} MB free, the session keeps "
                f"{self.min_free_bytes / 2**20:.0f} MB)")

    # -- the writer thread ---------------------------------------------------------------------
    def _loop(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self.flush_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            try:
                if item is not None:
                    self._write(item)
                if time.monotonic() - last_flush >= self.flush_s:
                    self._mcap.flush()  # close the chunk in progress, flush the stream
                    last_flush = time.monotonic()
                    low = self._low_disk()
                    if low:
                        log.error("%s: %s: stopped writing", self.path, low)
                        self._failure = SessionFileError(f"{low}: the session was stopped "
                                                         "and finalised up to here")
                        return
            except Exception as exc:  # noqa: BLE001 - reported to the producer, never lost
                log.error("%s: session writer failed: %s", self.path, exc)
                self._failure = exc
                return

    def _put(self, topic: str, msg, t_ns: int, publish_ns: int | None = None) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema = register_schema(self._mcap, type(msg))
            channel = self._mcap.register_channel(topic, MessageEncoding.Protobuf, schema)
            self._channels[topic] = channel
        self._mcap.add_message(channel, log_time=t_ns, data=msg.SerializeToString(),
                               publish_time=publish_ns or time.time_ns())
        self.messages += 1

    def _write(self, e: ev.Event) -> None:  # noqa: C901 - one branch per event type
        if isinstance(e, ev.SessionStart):
            self._mcap.add_metadata("session", dict(e.metadata))
            self._scene.start(e.metadata)
        elif isinstance(e, ev.Frame):
            self._frame(e)
        elif isinstance(e, ev.Telemetry):
            self._put("/board/telemetry", schemas.BoardTelemetry(
                timestamp_ns=e.t_ns, board_us=e.board_us, cycle=e.cycle, phase_ms=e.phase_ms,
                duty_left=e.duty_left, duty_right=e.duty_right, led_left=e.leds & 1,
                led_right=(e.leds >> 1) & 1, faults=e.faults), e.t_ns)
        elif isinstance(e, ev.LedEdge):
            self._put("/board/led_edge", schemas.LedEdgeMsg(
                timestamp_ns=e.t_ns, board_us=e.board_us, led=e.led, level=e.level), e.t_ns)
        elif isinstance(e, ev.Command):
            self._put("/board/command", schemas.BoardCommand(
                timestamp_ns=e.t_ns, name=e.name, args_json=json.dumps(e.args)), e.t_ns)
        elif isinstance(e, ev.TwinState):
            self._put("/twin", schemas.TwinStateMsg(
                timestamp_ns=e.t_ns, a_left=e.a_left, a_right=e.a_right,
                foot_x_mm=e.foot_x_mm), e.t_ns)
        elif isinstance(e, ev.CycleSummary):
            self._put("/cycle", schemas.CycleSummaryMsg(
                timestamp_ns=e.t_ns, cycle=e.cycle, start_ns=e.start_ns, end_ns=e.end_ns,
                measured_mm=e.measured_mm, predicted_open_loop_mm=e.predicted_open_loop_mm,
                predicted_measured_a_mm=e.predicted_measured_a_mm, twin_mm=e.twin_mm,
                complete=e.complete), e.t_ns)
        elif isinstance(e, ev.ControlStep):
            d = asdict(e)
            d["timestamp_ns"] = d.pop("t_ns")
            self._put("/control", schemas.ControlStepMsg(**d), e.t_ns)
        elif isinstance(e, ev.LogMessage):
            self._put("/log", log_message(e), e.t_ns)
        elif isinstance(e, ev.SessionStop):
            self._end = e
            self._mcap.add_metadata("session_end", {
                **e.metadata, "exit_status": e.exit_status, "message": e.message,
                "stop_ns": str(e.t_ns)})

    def _frame(self, e: ev.Frame) -> None:
        t = e.t_ns
        self._put("/camera/image", CompressedImage(
            timestamp=_stamp(t), frame_id=FRAME_ID, data=e.data, format=e.image_format),
            t, e.publish_ns)
        seen = e.markers_px[np.isfinite(e.markers_px[:, 0])] if e.markers_px.size else \
            e.markers_px
        from foxglove_schemas_protobuf.Point2_pb2 import Point2
        ann = ImageAnnotations()
        ann.points.append(PointsAnnotation(
            timestamp=_stamp(t), type=PointsAnnotation.Type.POINTS, thickness=6.0,
            points=[Point2(x=float(x), y=float(y)) for x, y in seen],
            outline_color=_color(1.0, 0.8, 0.1)))
        if len(e.curve_px):
            ann.points.append(PointsAnnotation(
                timestamp=_stamp(t), type=PointsAnnotation.Type.LINE_STRIP, thickness=2.0,
                points=[Point2(x=float(x), y=float(y)) for x, y in e.curve_px],
                outline_color=_color(0.2, 0.9, 0.3)))
        self._put("/camera/annotations", ann, t, e.publish_ns)
        self._put("/camera/markers", schemas.Markers(
            timestamp_ns=t, frame_index=e.index, x_px=e.markers_px[:, 0].tolist(),
            y_px=e.markers_px[:, 1].tolist(), curve_x_px=e.curve_px[:, 0].tolist(),
            curve_y_px=e.curve_px[:, 1].tolist()), t, e.publish_ns)
        self._put("/fit", schemas.ShapeFit(
            timestamp_ns=t, frame_index=e.index, ok=e.fit_ok, a_left=e.a_left,
            a_right=e.a_right, sigma_a_left=e.sigma_a_left, sigma_a_right=e.sigma_a_right,
            foot_x_mm=e.foot_x_mm, foot_y_mm=e.foot_y_mm, theta_rad=e.theta_rad,
            residual_rms_mm=e.residual_rms_mm, markers_seen=e.markers_seen,
            dropped_before=e.dropped_before, publish_ns=e.publish_ns, width=e.width,
            height=e.height, sigma_foot_x_mm=e.sigma_foot_x_mm), t, e.publish_ns)
        # the 3D channels after /fit, which ends a frame for the reader (it reads these not)
        self._put("/tf", self._scene.transforms(e), t, e.publish_ns)
        self._put("/scene", self._scene.scene(e), t, e.publish_ns)
        calibration = self._scene.calibration(e)
        if calibration is not None:
            self._put("/camera/calibration", calibration, t, e.publish_ns)
