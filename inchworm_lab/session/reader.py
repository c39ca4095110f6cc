"""Read a session file back as the run's event stream, including a file a crash cut short or
damaged.

The file is read record by record from the start (not through its index), so a session whose
writer was killed is read up to its last complete chunk; every chunk's CRC is checked, and a
chunk that fails it is skipped (its messages lost, the rest read) and named in
`Session.damaged`; `Session.complete` and `Session.problem` say how the file ended.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .. import events as ev
from . import schemas
from .writer import SessionFileError

DECODERS = {
    "/camera/image": CompressedImage,
    "/camera/markers": schemas.Markers,
    "/fit": schemas.ShapeFit,
    "/board/telemetry": schemas.BoardTelemetry,
    "/board/led_edge": schemas.LedEdgeMsg,
    "/board/command": schemas.BoardCommand,
    "/twin": schemas.TwinStateMsg,
    "/cycle": schemas.CycleSummaryMsg,
    "/control": schemas.ControlStepMsg,
    "/log": Log,
}
# /scene, /tf and /camera/calibration are for viewers (session/scene3d.py): derived from the
# frames' fits and the session's calibration, they make no events


@dataclass
class Session:
    path: Path
    metadata: dict[str, dict[str, str]]
    events: list[ev.Event]
    complete: bool                  # the footer was reached (the run finished its file)
    problem: str | None = None      # what cut the file short
    messages: int = 0
    publish_ns: list[int] = field(default_factory=list)
    #: the chunks that failed their CRC (skipped: their messages are lost), one line each
    damaged: list[str] = field(default_factory=list)

    def of(self, kind: type) -> list:
        return [e for e in self.events if isinstance(e, kind)]

    @property
    def frames(self) -> list[ev.Frame]:
        return self.of(ev.Frame)

    @property
    def cycles(self) -> list[ev.CycleSummary]:
        return self.of(ev.CycleSummary)

    @property
    def exit_status(self) -> str:
        return self.metadata.get("session_end", {}).get("exit_status", "unknown (no end record)")

    @property
    def whole(self) -> bool:
        """Complete and undamaged."""
        return self.complete and not self.damaged

    def describe(self) -> str:
        """One line on what was read."""
        frames = len(self.frames)
        damage = (f"; {len(self.damaged)} damaged chunk(s) skipped: {'; '.join(self.damaged)}"
                  if self.damaged else "")
        if self.complete:
            return f"{self.path}: {frames} frames, {self.messages} messages, exit status " \
                   f"{self.exit_status}{damage}"
        return (f"{self.path}: truncated ({self.problem}); recovered {frames} frames and "
                f"{self.messages} messages{damage}")


def records(path: Path, damaged: list[str]) -> Iterator[object]:
    """The file's records in order, the chunks opened into theirs after their CRC is checked;
    a chunk that fails is skipped and described in `damaged` (its time span, its place)."""
    with open(path, "rb") as fh:
        k = 0
        for rec in StreamReader(fh, skip_magic=False, emit_chunks=True,
                                record_size_limit=1 << 28).records:
            if not isinstance(rec, Chunk):
                yield rec
                continue
            k += 1
            try:
                inner = breakup_chunk(rec, validate_crc=True)
            except Exception as exc:  # noqa: BLE001 - a CRC error, or bytes that do not parse
                damaged.append(f"chunk {k} ({rec.message_start_time / 1e9:.3f}-"
                               f"{rec.message_end_time / 1e9:.3f} s, {len(rec.data)} bytes): "
                               f"{type(exc).__name__}: {exc}")
                continue
            yield from inner


def read_session(path: str | Path) -> Session:
    """Every event in the file at `path`, in the order written."""
    p = Path(path)
    if not p.is_file():
        raise SessionFileError(f"{p}: no such session file")
    channels: dict[int, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    out: list[ev.Event] = []
    pending: dict[str, object] = {}
    publish: list[int] = []
    complete, problem, count = False, None, 0
    damaged: list[str] = []
    try:
        for rec in records(p, damaged):
            if isinstance(rec, Schema):
                continue
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Metadata):
                metadata[rec.name] = dict(rec.metadata)
                if rec.name == "session":
                    out.append(ev.SessionStart(int(rec.metadata.get("start_ns", 0)),
                                               dict(rec.metadata)))
                elif rec.name == "session_end":
                    rest = {k: v for k, v in rec.metadata.items()
                            if k not in ("stop_ns", "exit_status", "message")}
                    out.append(ev.SessionStop(int(rec.metadata.get("stop_ns", 0)),
                                              rec.metadata.get("exit_status", ""),
                                              rec.metadata.get("message", ""), rest))
            elif isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                cls = DECODERS.get(topic or "")
                if cls is None or topic is None:
                    continue
                msg = cls()
                msg.ParseFromString(rec.data)
                count += 1
                publish.append(rec.publish_time)
                e = _event(topic, msg, rec, pending)
                if e is not None:
                    out.append(e)
            elif isinstance(rec, Footer):
                complete = True
    except (McapError, EOFError, ValueError, OSError) as exc:
        problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    except Exception as exc:  # noqa: BLE001 - the mcap reader raises bare struct errors at EOF
        problem = f"{type(exc).__name__}: {exc}"
    if not complete and problem is None:
        problem = "the file ends before its footer"
    if not out and not channels and not metadata:
        raise SessionFileError(f"{p}: not a session file (no MCAP records read: {problem})")
    return Session(p, metadata, out, complete, problem, count, publish, damaged)


def _event(topic: str, msg, rec: Message, pending: dict) -> ev.Event | None:
    """Events from messages; a frame is complete at its /fit message (written last)."""
    t = rec.log_time
    if topic == "/camera/image":
        pending["image"] = msg
        return None
    if topic == "/camera/markers":
        pending["markers"] = msg
        return None
    if topic == "/fit":
        image, markers = pending.pop("image", None), pending.pop("markers", None)
        if image is None:
            return None
        k = np.column_stack([markers.x_px, markers.y_px]) if markers is not None else \
            np.empty((0, 2))
        curve = np.column_stack([markers.curve_x_px, markers.curve_y_px]) if \
            markers is not None else np.empty((0, 2))
        return ev.Frame(t, msg.frame_index, msg.width, msg.height, image.format, bytes(image.data),
                        k.reshape(-1, 2), curve.reshape(-1, 2), msg.ok, msg.a_left, msg.a_right,
                        msg.sigma_a_left, msg.sigma_a_right, msg.foot_x_mm, msg.foot_y_mm,
                        msg.theta_rad, msg.residual_rms_mm, msg.markers_seen,
                        msg.dropped_before, msg.publish_ns,
                        msg.sigma_foot_x_mm if msg.sigma_foot_x_mm > 0 else float("nan"))
    if topic == "/board/telemetry":
        return ev.Telemetry(t, msg.board_us, msg.cycle, msg.phase_ms, msg.duty_left,
                            msg.duty_right, msg.led_left | (msg.led_right << 1), msg.faults)
    if topic == "/board/led_edge":
        return ev.LedEdge(t, msg.board_us, msg.led, msg.level)
    if topic == "/board/command":
        return ev.Command(t, msg.name, json.loads(msg.args_json or "{}"))
    if topic == "/twin":
        return ev.TwinState(t, msg.a_left, msg.a_right, msg.foot_x_mm)
    if topic == "/cycle":
        return ev.CycleSummary(t, msg.cycle, msg.start_ns, msg.end_ns, msg.measured_mm,
                               msg.predicted_open_loop_mm, msg.predicted_measured_a_mm,
                               msg.twin_mm, msg.complete)
    if topic == "/log":
        return ev.LogMessage(t, int(msg.level), msg.name, msg.message)
    if topic == "/control":
        return ev.ControlStep(t, msg.cycle, msg.controller, msg.frozen, msg.reason,
                              msg.gain_left, msg.gain_right, msg.rms_error_left,
                              msg.rms_error_right, msg.peak_error_left, msg.peak_error_right,
                              msg.coil_left_gain, msg.coil_left_tau_heat_s,
                              msg.coil_left_tau_cool_s, msg.coil_right_gain,
                              msg.coil_right_tau_heat_s, msg.coil_right_tau_cool_s,
                              tuple(msg.command))
    return None

