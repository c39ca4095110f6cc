"""Rewrite a killed or damaged session file as a whole one (as `mcap recover` does).

A run killed mid-write leaves a file without its summary (no index, no statistics), which
`replay` reads but other MCAP tools may refuse; a file damaged in place has chunks that fail
their CRC. `repair` reads every record it can from the start (`reader.records`: each chunk's
CRC checked, a damaged chunk skipped), and writes them in order to a new file through the
MCAP writer, which adds the chunk indexes, the summary and the footer, with CRCs: the result
opens in Foxglove and passes `rerun mcap check`. What is lost is the damaged chunks and the
part of the last chunk a kill cut short (under a second: the writer closes a chunk every
0.5 s). The metadata the run wrote at its end is kept where it was written; a file cut
before it gets a "session_end" record saying it was repaired, and from what.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from .. import __version__
from .reader import records
from .writer import SessionFileError


@dataclass(frozen=True)
class RepairResult:
    source: Path
    out: Path
    messages: int
    frames: int
    complete_before: bool           # the source had its footer
    damaged: list[str] = field(default_factory=list)
    problem: str | None = None      # what ended the source's readable part
    #: the last message's log time kept (ns), and the source's "session_end" if it had one
    last_log_ns: int = 0
    ended: bool = False


def repair(source: str | Path, out: str | Path) -> RepairResult:
    """Write every readable record of `source` to a new, complete MCAP file `out`."""
    src, dst = Path(source), Path(out)
    if not src.is_file():
        raise SessionFileError(f"{src}: no such session file")
    if src.resolve() == dst.resolve():
        raise SessionFileError(f"{dst}: write the repaired file beside the damaged one, not "
                               "over it")
    damaged: list[str] = []
    complete, problem = False, None
    schemas: dict[int, int] = {}     # source schema id -> new
    channels: dict[int, int] = {}    # source channel id -> new
    pending_channels: dict[int, Channel] = {}
    messages = frames = 0
    last_log, ended, saw_any = 0, False, False
    try:
        fh = open(dst, "wb")
    except OSError as exc:
        raise SessionFileError(f"{dst}: cannot write: {exc}") from None
    with fh:
        w = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.NONE)
        w.start(profile="", library=f"inchworm-lab {__version__} (repaired)")
        try:
            for rec in records(src, damaged):
                saw_any = True
                if isinstance(rec, Schema):
                    if rec.id not in schemas:
                        schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    if rec.id not in channels:
                        pending_channels[rec.id] = rec
                elif isinstance(rec, Message):
                    cid = _channel(w, rec.channel_id, channels, pending_channels, schemas)
                    if cid is None:
                        continue  # its channel was in a damaged chunk: not decodable
                    w.add_message(cid, log_time=rec.log_time, data=rec.data,
                                  publish_time=rec.publish_time, sequence=rec.sequence)
                    messages += 1
                    last_log = max(last_log, rec.log_time)
                    frames += pending_channels[rec.channel_id].topic == "/fit"
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                    ended = ended or rec.name == "session_end"
                elif isinstance(rec, Footer):
                    complete = True
        except (McapError, EOFError, ValueError, OSError) as exc:
            problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        except Exception as exc:  # noqa: BLE001 - the mcap reader raises bare struct errors
            problem = f"{type(exc).__name__}: {exc}"
        if not saw_any:
            w.finish()
            dst.unlink(missing_ok=True)
            raise SessionFileError(f"{src}: not a session file (no MCAP records read: "
                                   f"{problem})")
        if not complete and problem is None:
            problem = "the file ends before its footer"
        if not ended:
            w.add_metadata("session_end", {
                "exit_status": "unknown (repaired: the run's end was not recorded)",
                "message": f"repaired from {src.name}: {problem or 'no end record'}",
                "stop_ns": str(last_log)})
        w.finish()
    return RepairResult(src, dst, messages, frames, complete, damaged, problem, last_log, ended)


def _channel(w: Writer, source_id: int, channels: dict[int, int],
             pending: dict[int, Channel], schemas: dict[int, int]) -> int | None:
    """The new channel id of a source channel, registered at its first message."""
    if source_id in channels:
        return channels[source_id]
    ch = pending.get(source_id)
    if ch is None or (ch.schema_id and ch.schema_id not in schemas):
        return None
    channels[source_id] = w.register_channel(ch.topic, ch.message_encoding,
                                             schemas.get(ch.schema_id, 0), dict(ch.metadata))
    return channels[source_id]
