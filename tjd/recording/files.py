"""One MCAP file being written: the stream, the ``mcap`` Writer, its channels, its size.

The :class:`~tjd.recording.writer.Recorder`'s writer thread owns at most one
:class:`McapFile` at a time; errors propagate to it (it decides what is lost
and when to retry). Also: the retention rule, :func:`enforce_size_cap`.
"""

from __future__ import annotations

import collections
import io
import logging
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from mcap.writer import CompressionType, Writer

from .records import (
    FILE_PREFIX,
    FILE_SUFFIX,
    METADATA_NAME,
    SCHEMA_TITLES,
    TOPICS,
    EncodedMessage,
    recording_files,
    utc_stamp,
)

__all__ = ["McapFile", "enforce_size_cap", "next_path"]

log = logging.getLogger("tjd.recording")

_PROFILE = ""  # no well-known MCAP profile fits JSON messages
#: Chunks smaller than this teach nothing about the compression ratio [bytes].
_RATIO_MIN_BYTES = 4096


def next_path(directory: Path, start_ns: int, index: int) -> tuple[Path, int]:
    """``tjd-<UTC start>-<index>.mcap`` not yet taken in ``directory``, and the next index."""
    stamp = utc_stamp(start_ns)
    while True:
        path = directory / f"{FILE_PREFIX}{stamp}-{index:03d}{FILE_SUFFIX}"
        index += 1
        if not path.exists():
            return path, index


class McapFile:
    """An open MCAP file with every topic's schema and channel registered up front."""

    def __init__(self, path: Path, stream: io.BufferedWriter, writer: Writer, start_ns: int):
        self.path = path
        self.stream = stream
        self.writer = writer
        self.start_ns = start_ns  # wall clock at opening [ns]: duration rotation
        self.channels: dict[str, int] = {}
        self.sequence: dict[int, int] = collections.defaultdict(int)
        self.messages = 0
        self.pending_bytes = 0  # uncompressed bytes in the chunk in progress
        # monotonic time of the first message since the last flush (None: all on disk);
        # not only the chunk in progress: chunks the Writer closed by itself sit in
        # the stream's buffer until flushed
        self.dirty_since: float | None = None
        self.last_tell = 0
        self.ratio = 1.0  # observed compressed/uncompressed size of chunks
        self.header_bytes = 0  # size after header + metadata: no message on disk yet

    @classmethod
    def create(
        cls,
        path: Path,
        *,
        start_ns: int,
        metadata: Mapping[str, str],
        schemas: Mapping[str, bytes],
        chunk_size: int,
        library: str,
    ) -> McapFile:
        """Create ``path`` (never overwriting one) and write header, metadata, schemas, channels."""
        # exclusive: never overwrite a recording; the McapFile owns the stream from here on
        stream = open(path, "xb")  # noqa: SIM115
        try:
            writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            writer.start(profile=_PROFILE, library=library)
            writer.add_metadata(METADATA_NAME, dict(metadata))
            f = cls(path, stream, writer, start_ns)
            for topic, kind in TOPICS.items():  # up front: Foxglove lists every topic
                schema_id = writer.register_schema(
                    name=SCHEMA_TITLES[kind], encoding="jsonschema", data=schemas[kind]
                )
                f.channels[topic] = writer.register_channel(
                    topic=topic, message_encoding="json", schema_id=schema_id
                )
            stream.flush()
        except BaseException:
            stream.close()
            raise
        f.last_tell = f.header_bytes = stream.tell()
        return f

    def write(self, message: EncodedMessage) -> None:
        """Hand one message to the Writer (durable after the next :meth:`flush`)."""
        channel = self.channels.get(message.topic)
        if channel is None:  # a topic beyond TOPICS: a channel without schema
            channel = self.writer.register_channel(
                topic=message.topic, message_encoding="json", schema_id=0
            )
            self.channels[message.topic] = channel
        seq = self.sequence[channel]
        self.sequence[channel] = seq + 1
        if self.dirty_since is None:
            self.dirty_since = time.monotonic()
        self.writer.add_message(
            channel_id=channel,
            log_time=message.log_time_ns,
            data=message.data,
            publish_time=message.publish_time_ns,
            sequence=seq,
        )
        self.messages += 1
        self.pending_bytes += len(message.data) + 32
        tell = self.stream.tell()
        if tell != self.last_tell:  # the Writer closed a chunk by itself (chunk_size)
            self.pending_bytes = 0
            self.last_tell = tell

    def flush(self) -> None:
        """Close the chunk in progress and fsync: everything written so far is durable."""
        before, pending = self.last_tell, self.pending_bytes
        self.writer.flush()
        os.fsync(self.stream.fileno())
        self.last_tell = self.stream.tell()
        if pending > _RATIO_MIN_BYTES:
            self.ratio = 0.5 * self.ratio + 0.5 * max((self.last_tell - before) / pending, 0.01)
        self.pending_bytes = 0
        self.dirty_since = None

    def finish(self) -> None:
        """Summary, indexes, footer, fsync: a finished file, read through its index."""
        self.writer.finish()
        self.stream.flush()
        os.fsync(self.stream.fileno())

    def close(self) -> None:
        self.stream.close()

    @property
    def estimated_size(self) -> float:
        """Bytes on disk plus the chunk in progress as it will compress [bytes]."""
        return self.last_tell + self.pending_bytes * self.ratio

    @property
    def has_messages_on_disk(self) -> bool:
        return self.last_tell > self.header_bytes


def enforce_size_cap(
    directory: Path,
    max_total_bytes: int,
    current: McapFile | None,
    on_error: Callable[[str], None],
) -> None:
    """Delete the oldest recordings until the directory holds at most ``max_total_bytes``.

    Never the file being written (``current``), nor, when none is open, the newest.
    """
    files = recording_files(directory)
    keep = current.path if current is not None else (files[-1] if files else None)
    sizes = []
    for p in files:
        try:
            sizes.append((p, p.stat().st_size))
        except OSError:
            pass
    total = sum(s for _, s in sizes)
    if current is not None:  # the chunk in progress is not on disk yet
        total += int(current.pending_bytes * current.ratio)
    for p, size in sizes:
        if total <= max_total_bytes:
            break
        if p == keep:
            continue
        try:
            p.unlink()
            total -= size
            log.info("recording cap %d bytes: deleted %s", max_total_bytes, p)
        except OSError as exc:
            on_error(f"{p}: cannot delete for the size cap: {exc}")
