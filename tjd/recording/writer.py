"""MCAP recording of everything tjd receives and publishes, and reading it back.

:class:`Recorder` is fed by the daemon from any thread (the setpoint clock
among them): ``record*()`` only appends to a bounded in-memory queue and never
blocks or raises. One writer thread serialises the messages to JSON and writes
them with the ``mcap`` library's Writer into zstd chunks (docs/contracts.md):

- files ``tjd-<UTC start>-<index>.mcap`` under the directory, rotated by size
  and by duration, the oldest deleted once the directory holds more than
  ``max_total_bytes``;
- every ``flush_seconds`` the chunk in progress is closed and written out
  (``Writer.flush()``) and the file fsync'ed, so that a crash (kill -9, power
  loss) loses at most the last ``flush_seconds`` of messages;
- a clean ``finish()`` (summary, indexes, footer) on rotation and on close;
- an I/O problem (full disk, unwritable directory) is logged and kept in
  :attr:`Recorder.error`; the writer retries a new file later and the caller
  never notices.

:func:`read_recording` reads a finished file through its index, and a file cut
short by a crash with the streaming reader (everything up to the last complete
chunk), saying which it did.
"""

from __future__ import annotations

import collections
import io
import json
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..errors import RecordingError
from .reader import FILE_SUFFIX, METADATA_NAME, Recording, read_recording, read_recordings
from .records import (
    FILE_PREFIX,
    _encode,
    _tjd_version,
    _utc_stamp,
    _writer_flush,
    recording_files,
    rejected_message,
    schema_text,
)

__all__ = [
    "FILE_PREFIX",
    "METADATA_NAME",
    "SCHEMA_NAMES",
    "TOPICS",
    "Recorder",
    "Recording",
    "read_recording",
    "read_recordings",
    "recording_files",
    "schema_text",
]

log = logging.getLogger(__name__)

#: Recorded topics and the schema file (``schemas/<name>.schema.json``) of each.
TOPICS: dict[str, str] = {
    "/tjd/task": "task",
    "/tjd/solution": "solution",
    "/tjd/setpoint": "setpoint",
    "/tjd/status": "status",
    "/tjd/rejected": "rejected",
}
#: MCAP schema names (the ``title`` of each schema file).
SCHEMA_NAMES: dict[str, str] = {
    "task": "tjd.Task",
    "solution": "tjd.Solution",
    "setpoint": "tjd.Setpoint",
    "status": "tjd.Status",
    "rejected": "tjd.Rejected",
}
_PROFILE = ""  # no well-known MCAP profile fits JSON messages
_RETRY_SECONDS = 0.5  # after an I/O error, try a new file this often [s]
_BATCH = 1000  # messages written between two flush checks


# --------------------------------------------------------------------------- recorder

_KIND_MESSAGE = 0
_KIND_REJECTED = 1
_KIND_ROTATE = 2
_KIND_ENCODED = (
    3  # message already JSON (str or bytes): the setpoint thread encoded it once for Zenoh
)


class _File:
    """One open MCAP file: the stream, the Writer and its channel ids."""

    def __init__(
        self, path: Path, stream: io.BufferedWriter, writer: Any, start_ns: int, start_mono: float
    ) -> None:
        self.path = path
        self.stream = stream
        self.writer = writer
        self.channels: dict[str, int] = {}
        self.sequence: dict[int, int] = collections.defaultdict(int)
        self.start_ns = start_ns
        self.start_mono = start_mono
        self.messages = 0
        self.pending_bytes = 0  # uncompressed bytes in the chunk in progress
        # monotonic time of the first message since the last flush (None: all on disk);
        # not only the chunk in progress: chunks the Writer closed by itself sit in
        # the stream's buffer until flushed
        self.dirty_since: float | None = None
        self.last_tell = 0
        self.ratio = 1.0  # observed compressed/uncompressed size of chunks
        self.header_bytes = 0  # size after header + metadata: no message on disk yet


class Recorder:
    """Thread-safe, non-blocking MCAP recorder (one writer thread fed by a queue).

    Parameters: ``directory`` for the files; ``rotate_bytes`` [bytes] and
    ``rotate_seconds`` [s] start a new file; ``max_total_bytes`` [bytes] caps
    the recorder's files in the directory (oldest deleted first, never the
    current one); ``flush_seconds`` [s] bounds what a crash can lose;
    ``setpoint_every`` records every n-th setpoint (0 = none); ``queue_max``
    messages may wait for the writer, beyond that they are dropped and counted
    (:attr:`dropped`); ``metadata`` is added to the ``tjd`` metadata record of
    every file (the daemon passes ``config``); ``chunk_size`` [bytes,
    uncompressed] closes a chunk early; ``clock_ns`` gives wall-clock [ns] for
    file names and duration rotation (tests inject a fake one).

    Messages handed to ``record*()`` belong to the recorder from then on: they
    are serialised later, in the writer thread, so the caller must not mutate
    them afterwards.
    """

    #: After an I/O error, a new file is tried this often [s].
    retry_seconds: float = _RETRY_SECONDS

    def __init__(
        self,
        directory: str | Path,
        *,
        rotate_bytes: int = 64 << 20,
        rotate_seconds: float = 3600.0,
        max_total_bytes: int = 1 << 30,
        flush_seconds: float = 1.0,
        setpoint_every: int = 1,
        queue_max: int = 100_000,
        metadata: Mapping[str, str] | None = None,
        chunk_size: int = 1 << 20,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        for key, value, low in (
            ("rotate_bytes", rotate_bytes, 1),
            ("max_total_bytes", max_total_bytes, 1),
            ("queue_max", queue_max, 1),
            ("chunk_size", chunk_size, 1),
        ):
            if not isinstance(value, int) or value < low:
                raise RecordingError(f"recording {key}: {value!r} must be an integer >= {low}")
        for key, fvalue in (("rotate_seconds", rotate_seconds), ("flush_seconds", flush_seconds)):
            if not isinstance(fvalue, (int, float)) or not math.isfinite(fvalue) or fvalue <= 0:
                raise RecordingError(f"recording {key}: {fvalue!r} must be a finite number > 0 [s]")
        self._check_every(setpoint_every)
        self._dir = Path(directory)
        self._rotate_bytes = rotate_bytes
        self._rotate_ns = int(rotate_seconds * 1e9)
        self._max_total = max_total_bytes
        self._flush_s = float(flush_seconds)
        # writer-thread wake-up period: small against flush_seconds so the flush bound holds
        self._poll_s = min(0.05, self._flush_s / 10.0)
        self._chunk_size = chunk_size
        self._clock = clock_ns
        self._queue_max = queue_max
        self._queue: collections.deque = collections.deque()
        self._setpoint_every = setpoint_every
        self._setpoint_count = 0
        self._dropped = 0
        self._lost = 0
        self._loss_by_topic: dict[str, int] = collections.Counter()
        # Encoded messages handed to the current file since its last fsync (a
        # write error would lose them), and those waiting for a writable file.
        self._retained: collections.deque = collections.deque()
        self._backlog: collections.deque = collections.deque()
        self._written = 0
        self._error: str | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        self._count_lock = threading.Lock()
        self._stop = threading.Event()
        self._file: _File | None = None
        self._index = 0
        self._retry_at = 0.0
        self._session_ns = clock_ns()
        self._metadata = {
            "version": _tjd_version(),
            "host": socket.gethostname(),
            "pid": str(os.getpid()),
            "session_start": _utc_stamp(self._session_ns),
        }
        if metadata:
            self._metadata.update({str(k): str(v) for k, v in metadata.items()})
        self._schemas: dict[str, bytes] = {}
        for kind in TOPICS.values():
            try:
                self._schemas[kind] = schema_text(kind).encode("utf-8")
            except RecordingError as exc:
                # a broken install must not stop the daemon; Foxglove still opens the file
                log.warning("recording without schema: %s", exc)
                self._schemas[kind] = json.dumps(
                    {"title": SCHEMA_NAMES[kind], "type": "object"}
                ).encode("utf-8")
        # open the first file now so that current_file / error are meaningful at once
        self._open_next()
        self._thread = threading.Thread(target=self._run, name="tjd-recorder", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public API

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def record(
        self, topic: str, message: Mapping, *, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Queue ``message`` for ``topic``; non-blocking, never raises.

        ``log_time_ns`` [ns] is when tjd received or published it;
        ``publish_time_ns`` [ns] the sender's stamp when known (default: the
        message's ``stamp_ns`` if it has one, else ``log_time_ns``).
        """
        try:
            self._put((_KIND_MESSAGE, topic, message, log_time_ns, publish_time_ns))
        except Exception:  # never let recording disturb the caller
            self._count_drop(topic=topic)

    def record_setpoint(
        self, message: Mapping, *, log_time_ns: int, encoded: str | bytes | None = None
    ) -> None:
        """Queue a setpoint, keeping only every n-th (``setpoint_every``; 0 = none).

        ``encoded``: ``message`` as compact JSON already (what was published);
        recorded as is instead of being encoded a second time.
        """
        try:
            every = self._setpoint_every
            if every <= 0:
                return
            count = self._setpoint_count
            self._setpoint_count = count + 1
            if count % every:
                return
            if encoded is not None:
                self._put(
                    (_KIND_ENCODED, "/tjd/setpoint", encoded, log_time_ns, message["stamp_ns"])
                )
            else:
                self._put((_KIND_MESSAGE, "/tjd/setpoint", message, log_time_ns, None))
        except Exception:
            self._count_drop(topic="/tjd/setpoint")

    def record_rejected(
        self,
        payload: bytes,
        error: Mapping,
        *,
        key: str,
        log_time_ns: int,
        size_bytes: int | None = None,
        sha256: str | None = None,
        encoding: str | None = None,
    ) -> None:
        """Queue an unreadable payload with its ``error`` {code, message, path}.

        ``payload`` is all of it, or (``size_bytes`` larger) only its first
        bytes with ``sha256`` the digest of all of it. The record keeps a
        payload of up to ``REJECTED_FULL_BYTES`` whole, of a longer one its
        first ``HEAD_BYTES``, its size and digest: a rejection costs the
        recording little however big it was.
        """
        try:
            self._put(
                (
                    _KIND_REJECTED,
                    "/tjd/rejected",
                    (bytes(payload), error, key, size_bytes, sha256, encoding),
                    log_time_ns,
                    None,
                )
            )
        except Exception:
            self._count_drop(topic="/tjd/rejected")

    def rotate(self, metadata: Mapping[str, str] | None = None) -> None:
        """Finish the current file and start a new one, with ``metadata`` merged in.

        Queued in order with the messages: everything recorded before this
        call lands in the old file, everything after in the new one. The
        daemon calls it after a config reload, so that each file's metadata
        holds the config its tasks were planned with (replay relies on it).
        """
        try:
            self._put((_KIND_ROTATE, "", dict(metadata or {}), 0, None))
        except Exception:
            pass

    def set_setpoint_every(self, n: int) -> None:
        """Change the setpoint decimation live (0 = record no setpoints)."""
        self._check_every(n)
        self._setpoint_every = n
        self._setpoint_count = 0

    @property
    def current_file(self) -> str | None:
        """Path of the file being written, None when none is open (error or closed)."""
        f = self._file
        return str(f.path) if f is not None else None

    @property
    def error(self) -> str | None:
        """The last I/O problem, None while writing works."""
        return self._error

    @property
    def dropped(self) -> int:
        """Messages dropped because the queue was full (``queue_max``)."""
        return self._dropped

    @property
    def lost(self) -> int:
        """Messages that could not be written (unserialisable, after close, or an I/O
        error lasting so long that the backlog overflowed)."""
        return self._lost

    @property
    def loss_by_topic(self) -> dict[str, int]:
        """Messages not recorded (dropped or lost), per topic."""
        with self._count_lock:
            return dict(self._loss_by_topic)

    @property
    def backlog(self) -> int:
        """Messages kept in memory while no file is writable (written when one is)."""
        return len(self._backlog)

    @property
    def written(self) -> int:
        """Messages handed to the MCAP writer so far (all files)."""
        return self._written

    @property
    def directory(self) -> Path:
        return self._dir

    def close(self, timeout: float | None = None) -> None:
        """Write what is queued, finish the file, join the writer thread. Safe to call twice."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            log.error("recorder: writer thread did not finish within %s s", timeout)

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _check_every(n: Any) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise RecordingError(f"recording setpoint_every: {n!r} must be an integer >= 0")

    def _count_drop(self, lost: bool = False, topic: Any = "?", n: int = 1) -> None:
        with self._count_lock:  # callers on several threads: += is not atomic
            if lost:
                self._lost += n
            else:
                self._dropped += n
            self._loss_by_topic[str(topic)] += n

    def _put(self, item: tuple) -> None:
        if self._closed:
            self._count_drop(lost=True, topic=item[1])
            return
        # deque.append is atomic under the GIL: no lock on the caller's path
        if len(self._queue) >= self._queue_max:
            self._count_drop(topic=item[1])
            return
        self._queue.append(item)

    def _keep(self, encoded: tuple) -> None:
        """No writable file: keep an encoded message for the next one, up to queue_max."""
        if len(self._backlog) >= self._queue_max:
            self._count_drop(lost=True, topic=encoded[0])
            return
        self._backlog.append(encoded)

    def _requeue_retained(self) -> None:
        """A write error: what the file had not made durable goes back, oldest first."""
        self._backlog.extendleft(reversed(self._retained))
        self._retained.clear()
        while len(self._backlog) > self._queue_max:  # the newest beyond the bound are lost
            self._count_drop(lost=True, topic=self._backlog.pop()[0])

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            try:
                self._drain()
                self._maintain()
            except Exception as exc:  # a bug here must not kill recording silently
                log.exception("recorder: unexpected error")
                self._fail(f"internal: {type(exc).__name__}: {exc}")
            if stopping and not self._queue and not self._flush_backlog_on_stop():
                break
            if not self._queue and not (self._backlog and self._file is not None):
                self._stop.wait(self._poll_s)
        self._close_file(finish=True)
        self._enforce_cap()  # the summary written by finish() counts too

    def _flush_backlog_on_stop(self) -> bool:
        """On close: True while the backlog can still go to a file; else it is counted lost."""
        if not self._backlog:
            return False
        if self._file is None:
            self._retry_at = 0.0
            if not self._try_reopen():
                for item in self._backlog:
                    self._count_drop(lost=True, topic=item[0])
                self._backlog.clear()
                return False
        return True

    def _drain(self) -> None:
        queue = self._queue
        # a bounded batch: under sustained load the flush in _maintain still runs
        for _ in range(_BATCH):
            if self._file is None and self._backlog:
                self._try_reopen()
            if self._file is not None and self._backlog:
                self._write(*self._backlog.popleft())  # older than anything queued
                continue
            if not queue:
                break
            kind, topic, message, log_ns, pub_ns = queue.popleft()
            if kind == _KIND_ROTATE:
                self._metadata.update({str(k): str(v) for k, v in message.items()})
                if self._file is not None:
                    self._rotate()
                continue
            if self._file is not None and self._should_rotate(self._file):
                self._rotate()  # before writing: a message belongs to the file of its time
            encoded = self._encoded(kind, topic, message, log_ns, pub_ns)
            if encoded is None:
                continue
            if self._file is None and not self._try_reopen():
                self._keep(encoded)
                continue
            self._write(*encoded)

    def _encoded(
        self, kind: int, topic: Any, message: Any, log_ns: Any, pub_ns: Any
    ) -> tuple[str, bytes, int, int] | None:
        """(topic, JSON bytes, log_ns, pub_ns), or None (counted lost) when it cannot be recorded."""
        try:
            if kind == _KIND_REJECTED:
                message = rejected_message(int(log_ns), *message)
            if kind == _KIND_ENCODED:
                data = message.encode("utf-8") if isinstance(message, str) else bytes(message)
            else:
                data = _encode(message)
            if pub_ns is None:
                stamp = message.get("stamp_ns") if isinstance(message, Mapping) else None
                pub_ns = stamp if isinstance(stamp, int) and not isinstance(stamp, bool) else log_ns
            log_ns = int(log_ns)
            pub_ns = int(pub_ns)
            # bad arguments cost one message, not the file (MCAP times are uint64)
            if not isinstance(topic, str) or not topic:
                raise ValueError(f"topic must be a non-empty string, got {topic!r}")
            if not (0 <= log_ns < 1 << 64 and 0 <= pub_ns < 1 << 64):
                raise ValueError(
                    f"times must be in [0, 2**64) ns, got log_time_ns={log_ns}, "
                    f"publish_time_ns={pub_ns}"
                )
        except Exception as exc:
            self._count_drop(lost=True, topic=topic)
            log.warning("recorder: %s message not recordable: %s", topic, exc)
            return None
        return topic, data, log_ns, pub_ns

    def _write(self, topic: str, data: bytes, log_ns: int, pub_ns: int) -> None:
        f = self._file
        assert f is not None
        try:
            channel = f.channels.get(topic)
            if channel is None:
                channel = self._register(f, topic)
            seq = f.sequence[channel]
            f.sequence[channel] = seq + 1
            if f.dirty_since is None:
                f.dirty_since = time.monotonic()
            self._retained.append((topic, data, log_ns, pub_ns))
            f.writer.add_message(
                channel_id=channel, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq
            )
            f.messages += 1
            self._written += 1
            f.pending_bytes += len(data) + 32
            tell = f.stream.tell()
            if tell != f.last_tell:  # the Writer closed a chunk by itself (chunk_size)
                f.pending_bytes = 0
                f.last_tell = tell
        except Exception as exc:  # this message and the file's undurable ones go back
            self._fail(f"{f.path}: {exc}")

    def _register(self, f: _File, topic: str) -> int:
        kind = TOPICS.get(topic)
        schema_id = 0
        if kind is not None:
            schema_id = f.writer.register_schema(
                name=SCHEMA_NAMES[kind], encoding="jsonschema", data=self._schemas[kind]
            )
        channel = f.writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        f.channels[topic] = channel
        return channel

    def _estimated_size(self, f: _File) -> float:
        return f.last_tell + f.pending_bytes * f.ratio

    def _should_rotate(self, f: _File) -> bool:
        if f.messages == 0:
            return False
        if self._estimated_size(f) >= self._rotate_bytes:
            return True
        return self._clock() - f.start_ns >= self._rotate_ns

    def _maintain(self) -> None:
        """Periodic work: flush the chunk in progress, retry a new file after errors."""
        f = self._file
        if f is None:
            self._try_reopen()
            return
        if f.dirty_since is not None and time.monotonic() - f.dirty_since >= max(
            self._flush_s - 2 * self._poll_s, 0.0
        ):
            self._flush(f)
        # rotation is decided when the next message comes (in _drain): an idle
        # recorder keeps its file instead of leaving empty ones behind

    def _flush(self, f: _File) -> None:
        try:
            before = f.last_tell
            pending = f.pending_bytes
            _writer_flush(f.writer, f.stream)
            os.fsync(f.stream.fileno())
            f.last_tell = f.stream.tell()
            if pending > 4096:  # learn the compression ratio from chunks big enough to tell
                f.ratio = 0.5 * f.ratio + 0.5 * max((f.last_tell - before) / pending, 0.01)
            f.pending_bytes = 0
            f.dirty_since = None
            self._retained.clear()  # on disk now
            if self._error is not None:
                log.info("recording: writing again to %s", f.path)
                self._error = None
            self._enforce_cap()
        except Exception as exc:
            self._fail(f"{f.path}: {exc}")

    def _rotate(self) -> None:
        self._close_file(finish=True)
        self._open_next()

    def _try_reopen(self) -> bool:
        if self._file is not None:
            return True
        if time.monotonic() < self._retry_at:
            return False
        return self._open_next()

    def _next_path(self, start_ns: int) -> Path:
        stamp = _utc_stamp(start_ns)
        while True:
            path = self._dir / f"{FILE_PREFIX}{stamp}-{self._index:03d}{FILE_SUFFIX}"
            self._index += 1
            if not path.exists():
                return path

    def _open_next(self) -> bool:
        start_ns = self._clock()
        path: Path | None = None
        stream = None
        try:
            from mcap.writer import CompressionType, Writer

            self._dir.mkdir(parents=True, exist_ok=True)
            path = self._next_path(start_ns)
            stream = open(path, "xb")  # exclusive: never overwrite a recording
            writer = Writer(stream, chunk_size=self._chunk_size, compression=CompressionType.ZSTD)
            writer.start(profile=_PROFILE, library=f"tjd/{self._metadata['version']}")
            meta = dict(self._metadata)
            meta["file_index"] = str(self._index - 1)
            meta["file_start"] = _utc_stamp(start_ns)
            writer.add_metadata(METADATA_NAME, meta)
            f = _File(path, stream, writer, start_ns, time.monotonic())
            for topic in TOPICS:  # schemas and channels up front: Foxglove lists every topic
                self._register(f, topic)
            stream.flush()
            f.last_tell = f.header_bytes = stream.tell()
        except Exception as exc:
            if stream is not None:
                try:
                    stream.close()
                except Exception:
                    pass
                # a full disk would otherwise collect one empty file per retry
                try:
                    assert path is not None
                    path.unlink()
                except Exception:
                    pass
            self._fail(f"{path or self._dir}: {exc}")
            return False
        self._file = f
        log.info("recording to %s", path)
        self._enforce_cap()
        return True

    def _close_file(self, finish: bool) -> None:
        f = self._file
        if f is None:
            return
        self._file = None
        try:
            if finish:
                f.writer.finish()
                f.stream.flush()
                os.fsync(f.stream.fileno())
                self._retained.clear()
        except Exception as exc:
            self._fail_message(f"{f.path}: {exc}")
            self._requeue_retained()
            self._retry_at = time.monotonic() + self.retry_seconds
        finally:
            try:
                f.stream.close()
            except Exception as exc:
                self._fail_message(f"{f.path}: {exc}")

    def _enforce_cap(self) -> None:
        files = recording_files(self._dir)
        # never delete the file being written, nor (when none is open) the newest
        current = self._file.path if self._file is not None else (files[-1] if files else None)
        sizes = []
        for p in files:
            try:
                sizes.append((p, p.stat().st_size))
            except OSError:
                pass
        total = sum(s for _, s in sizes)
        if current is not None and self._file is not None:
            # the chunk in progress is not on disk yet
            total += int(self._file.pending_bytes * self._file.ratio)
        for p, size in sizes:
            if total <= self._max_total:
                break
            if p == current:
                continue
            try:
                p.unlink()
                total -= size
                log.info("recording cap %d bytes: deleted %s", self._max_total, p)
            except OSError as exc:
                self._fail_message(f"{p}: cannot delete for the size cap: {exc}")

    def _fail_message(self, message: str) -> None:
        if message != self._error:
            log.error("recording: %s", message)
        self._error = message

    def _fail(self, message: str) -> None:
        """An I/O error: report it, abandon the file (a crash-style file stays readable);
        its messages not yet on disk wait in the backlog for the next file."""
        self._fail_message(message)
        self._requeue_retained()
        f = self._file
        self._close_file(finish=False)
        if f is not None and f.last_tell <= f.header_bytes:
            try:  # nothing recoverable in it: do not leave it behind
                f.path.unlink()
            except OSError:
                pass
        self._retry_at = time.monotonic() + self.retry_seconds
