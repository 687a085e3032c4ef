"""Reading tjd's MCAP recordings back.

:func:`read_recording` reads a finished file through its index, and a file cut
short by a crash with the streaming reader (everything up to the last complete
chunk), saying which it did.
"""

from __future__ import annotations

import collections
import io
import json
import logging
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import RecordingError
from .records import FILE_SUFFIX, MAGIC, METADATA_NAME, RecordedMessage, TimedMessage

__all__ = ["Recording", "read_recording", "read_recordings"]

log = logging.getLogger("tjd.recording")


@dataclass
class Recording:
    """The decoded content of one MCAP file.

    ``messages``: every decoded message in file order; ``metadata``: the ``tjd``
    metadata record (version, host, config…);
    ``recovered``: True when the file was cut short and read by the streaming
    reader (up to the last complete chunk); ``reader``: ``"indexed"`` or
    ``"streaming"``; ``stop_reason``: why streaming stopped, if it did early.
    """

    path: str
    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    recovered: bool = False
    reader: str = "indexed"
    schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    undecodable: int = 0
    stop_reason: str | None = None
    size_bytes: int = 0

    def topic_counts(self) -> dict[str, int]:
        """Message count per topic."""
        counts: dict[str, int] = collections.Counter(m.topic for m in self.messages)
        return dict(counts)

    def by_topic(self, topic: str) -> list[TimedMessage]:
        """The messages of one topic, in file order."""
        return [TimedMessage(*m[1:]) for m in self.messages if m.topic == topic]

    def describe(self) -> str:
        """One line: how the file was read and how much came out."""
        how = (
            "cut short, read with the streaming reader up to the last complete chunk"
            if self.recovered
            else "finished, read through its index"
        )
        return (
            f"{self.path}: {how}: {len(self.messages)} messages recovered"
            if self.recovered
            else f"{self.path}: {how}: {len(self.messages)} messages"
        )


def _decode(rec: Recording, topic: str, log_ns: int, pub_ns: int, data: bytes) -> None:
    try:
        value = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        rec.undecodable += 1
        return
    if not isinstance(value, dict):
        rec.undecodable += 1
        return
    rec.messages.append(RecordedMessage(topic, int(log_ns), int(pub_ns), value))


def _add_metadata(rec: Recording, name: str, data: Mapping[str, str]) -> None:
    if name == METADATA_NAME:
        rec.metadata.update(data)


def _read_indexed(stream: io.BufferedReader, rec: Recording) -> bool:
    """Read through the summary; False when the file has none usable (cut short)."""
    from mcap.reader import SeekingReader

    # a finished file ends with the magic; a torn one ends in the middle of a
    # record, whose bytes could pass for a footer by chance: do not trust it
    stream.seek(-8, io.SEEK_END)
    if stream.read(8) != MAGIC:
        return False
    stream.seek(0)
    reader = SeekingReader(stream, validate_crcs=True)
    try:
        summary = reader.get_summary()
    except Exception:
        return False
    if summary is None:
        return False
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        rec.schemas[channel.topic] = schema.name if schema is not None else ""
    for _schema, channel, message in reader.iter_messages(log_time_order=False):
        _decode(rec, channel.topic, message.log_time, message.publish_time, message.data)
    for meta in reader.iter_metadata():
        _add_metadata(rec, meta.name, meta.metadata)
    return True


def _read_streaming(stream: io.BufferedReader, rec: Recording) -> bool:
    """Read records in order until the footer or the first damaged record.

    Returns True when the footer was reached (the file is complete).
    """
    from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    reader = StreamReader(stream, emit_chunks=True, validate_crcs=False)

    def handle(record: Any) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            schema = schemas.get(record.schema_id)
            rec.schemas[record.topic] = schema.name if schema is not None else ""
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                rec.undecodable += 1
            else:
                _decode(rec, channel.topic, record.log_time, record.publish_time, record.data)

    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                # decode the whole chunk first (CRC checked): a torn chunk adds nothing
                for inner in breakup_chunk(record, validate_crc=True):
                    handle(inner)
            elif isinstance(record, Metadata):
                _add_metadata(rec, record.name, record.metadata)
            elif isinstance(record, Footer):
                return True
            else:
                handle(record)
    except Exception as exc:  # EndOfFile, struct.error, zstd or CRC errors: the torn tail
        rec.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        return False
    return True


def read_recording(path: str | Path) -> Recording:
    """Read one MCAP file written by tjd (or any JSON-encoded MCAP).

    A finished file is read through its index; a file cut short by a crash is
    read with the streaming reader up to its last complete chunk
    (``recovered=True``). Raises :class:`~tjd.errors.RecordingError` when the
    file cannot be opened or is not MCAP at all.
    """
    from mcap.exceptions import InvalidMagic

    p = Path(path)
    rec = Recording(path=str(p))
    try:
        rec.size_bytes = p.stat().st_size
        stream = open(p, "rb")  # noqa: SIM115 (closed by the `with` below; opened here to word an OSError)
    except OSError as exc:
        raise RecordingError(f"recording {p}: cannot open: {exc}") from exc
    with stream:
        if rec.size_bytes < 8:
            raise RecordingError(
                f"recording {p}: {rec.size_bytes} bytes, not an MCAP file "
                f"(the 8-byte magic is missing)"
            )
        head = stream.read(8)
        if head != MAGIC:
            raise RecordingError(
                f"recording {p}: not an MCAP file (starts with {head!r}, "
                f"expected the MCAP magic {MAGIC!r})"
            )
        stream.seek(0)
        try:
            if _read_indexed(stream, rec):
                return rec
        except InvalidMagic as exc:
            raise RecordingError(f"recording {p}: not an MCAP file ({exc})") from exc
        except Exception as exc:
            # an index that lies (e.g. damaged file): fall back to the linear read below
            log.warning("recording %s: indexed read failed (%s); reading linearly", p, exc)
        rec = Recording(path=str(p), size_bytes=rec.size_bytes)
        stream.seek(0)
        try:
            complete = _read_streaming(stream, rec)
        except InvalidMagic as exc:
            raise RecordingError(f"recording {p}: not an MCAP file ({exc})") from exc
        rec.reader = "streaming"
        # A footer with the closing magic cut off is still a file cut short.
        stream.seek(-8, io.SEEK_END)
        rec.recovered = not complete or stream.read(8) != MAGIC
        if complete and rec.recovered and rec.stop_reason is None:
            rec.stop_reason = "the closing magic after the footer is missing"
        if rec.recovered:
            log.info(
                "recording %s: cut short; recovered %d messages (%s)",
                p,
                len(rec.messages),
                rec.stop_reason,
            )
        return rec


def read_recordings(
    paths: Iterable[str | Path],
) -> Iterator[tuple[Path, Recording | RecordingError]]:
    """Read files and directories (their ``*.mcap``, sorted by name) one by one.

    Yields ``(path, Recording)`` per readable file, or ``(path,
    RecordingError)`` saying why a file (or a path) could not be read, so that
    callers can report and go on.
    """
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            try:
                files = sorted(q for q in p.iterdir() if q.suffix == FILE_SUFFIX and q.is_file())
            except OSError as exc:
                yield p, RecordingError(f"recording directory {p}: cannot list: {exc}")
                continue
            if not files:
                yield p, RecordingError(f"recording directory {p}: no *.mcap files")
            for q in files:
                try:
                    yield q, read_recording(q)
                except RecordingError as exc:
                    yield q, exc
        else:
            try:
                yield p, read_recording(p)
            except RecordingError as exc:
                yield p, exc
