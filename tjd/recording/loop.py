"""The writer thread's half of the :class:`~tjd.recording.writer.Recorder`.

The callers' half (``record*()``, counters, ``close()``) only appends to a
queue; everything here runs in the one writer thread: encoding, writing,
flushing every ``flush_seconds``, rotation, retention, and what an I/O error
costs (messages not yet durable wait in a backlog for the next file).
"""

from __future__ import annotations

import collections
import enum
import logging
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from ..errors import ErrorCode, InputError
from .files import McapFile, enforce_size_cap, next_path
from .records import EncodedMessage, encode_message, rejected_message, utc_stamp

__all__ = ["WriterLoop"]

log = logging.getLogger("tjd.recording")

_BATCH = 1000  # messages written between two flush checks


class Kind(enum.Enum):
    """What a queued item is."""

    MESSAGE = enum.auto()  # a Mapping, encoded in the writer thread
    ENCODED = enum.auto()  # JSON already (str or bytes): the setpoint thread encoded it once
    REJECTED = enum.auto()  # a RejectedPayload
    ROTATE = enum.auto()  # start a new file; the item's message is metadata to merge


class Queued(NamedTuple):
    """An item of the recorder's queue, as handed over by ``record*()``."""

    kind: Kind
    topic: str
    message: Any
    log_time_ns: int
    publish_time_ns: int | None


class WriterLoop:
    """The writer thread's state and work; :class:`Recorder` sets the attributes."""

    retry_seconds: float
    _dir: Path
    _rotate_bytes: int
    _rotate_ns: int
    _max_total: int
    _flush_s: float
    _poll_s: float
    _chunk_size: int
    _clock: Callable[[], int]
    _queue_max: int
    _queue: collections.deque
    _retained: collections.deque
    _backlog: collections.deque
    _written: int
    _synced_ns: int | None
    _error: str | None
    _stop: threading.Event
    _file: McapFile | None
    _index: int
    _retry_at: float
    _metadata: dict[str, str]
    _schemas: dict[str, bytes]

    def _count_drop(self, lost: bool = False, topic: Any = "?", n: int = 1) -> None:
        raise NotImplementedError

    def _keep(self, encoded: EncodedMessage) -> None:
        """No writable file: keep an encoded message for the next one, up to queue_max."""
        if len(self._backlog) >= self._queue_max:
            self._count_drop(lost=True, topic=encoded.topic)
            return
        self._backlog.append(encoded)

    def _requeue_retained(self) -> None:
        """A write error: what the file had not made durable goes back, oldest first."""
        self._backlog.extendleft(reversed(self._retained))
        self._retained.clear()
        while len(self._backlog) > self._queue_max:  # the newest beyond the bound are lost
            self._count_drop(lost=True, topic=self._backlog.pop().topic)

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            try:
                before_ns = time.time_ns()  # the clock of log_time_ns, not the injected one
                self._drain()
                drained = not self._queue and not self._backlog and self._file is not None
                self._maintain(before_ns if drained else None)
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
                    self._count_drop(lost=True, topic=item.topic)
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
                self._write(self._backlog.popleft())  # older than anything queued
                continue
            if not queue:
                break
            item: Queued = queue.popleft()
            if item.kind is Kind.ROTATE:
                self._metadata.update({str(k): str(v) for k, v in item.message.items()})
                if self._file is not None:
                    self._rotate()
                continue
            if self._file is not None and self._should_rotate(self._file):
                self._rotate()  # before writing: a message belongs to the file of its time
            encoded = self._encoded(item)
            if encoded is None:
                continue
            if self._file is None and not self._try_reopen():
                self._keep(encoded)
                continue
            self._write(encoded)

    def _encoded(self, item: Queued) -> EncodedMessage | None:
        """The item serialised, or None (counted lost) when it cannot be recorded."""
        topic, message = item.topic, item.message
        try:
            if item.kind is Kind.REJECTED:
                message = rejected_message(int(item.log_time_ns), message)
            if item.kind is Kind.ENCODED:
                data = message.encode("utf-8") if isinstance(message, str) else bytes(message)
            else:
                data = encode_message(message)
            log_ns, pub_ns = item.log_time_ns, item.publish_time_ns
            if pub_ns is None:
                stamp = message.get("stamp_ns") if isinstance(message, Mapping) else None
                pub_ns = stamp if isinstance(stamp, int) and not isinstance(stamp, bool) else log_ns
            log_ns, pub_ns = int(log_ns), int(pub_ns)
            # bad arguments cost one message, not the file (MCAP times are uint64)
            if not isinstance(topic, str) or not topic:
                raise InputError(
                    ErrorCode.INVALID_VALUE, f"topic must be a non-empty string, got {topic!r}"
                )
            if not (0 <= log_ns < 1 << 64 and 0 <= pub_ns < 1 << 64):
                raise InputError(
                    ErrorCode.INVALID_VALUE,
                    f"times must be in [0, 2**64) ns, got log_time_ns={log_ns}, "
                    f"publish_time_ns={pub_ns}",
                )
        except Exception as exc:
            self._count_drop(lost=True, topic=topic)
            log.warning("recorder: %s message not recordable: %s", topic, exc)
            return None
        return EncodedMessage(topic, data, log_ns, pub_ns)

    def _write(self, message: EncodedMessage) -> None:
        f = self._file
        assert f is not None
        self._retained.append(message)
        try:
            f.write(message)
            self._written += 1
        except Exception as exc:  # this message and the file's undurable ones go back
            self._fail(f"{f.path}: {exc}")

    def _should_rotate(self, f: McapFile) -> bool:
        if f.messages == 0:
            return False
        if f.estimated_size >= self._rotate_bytes:
            return True
        return self._clock() - f.start_ns >= self._rotate_ns

    def _maintain(self, drained_ns: int | None) -> None:
        """Periodic work: flush the chunk in progress, retry a new file after errors.

        ``drained_ns``: every message queued before this wall-clock time [ns] is
        in the file now (None: not so).
        """
        f = self._file
        if f is None:
            self._try_reopen()
            return
        if f.dirty_since is None:
            if drained_ns is not None:  # nothing waits: all of it is on disk already
                self._synced_ns = drained_ns
        elif time.monotonic() - f.dirty_since >= max(self._flush_s - 2 * self._poll_s, 0.0):
            self._flush(f, drained_ns)
        # rotation is decided when the next message comes (in _drain): an idle
        # recorder keeps its file instead of leaving empty ones behind

    def _flush(self, f: McapFile, drained_ns: int | None) -> None:
        try:
            f.flush()
        except Exception as exc:
            self._fail(f"{f.path}: {exc}")
            return
        self._retained.clear()  # on disk now
        if drained_ns is not None:
            self._synced_ns = drained_ns
        if self._error is not None:
            log.info("recording: writing again to %s", f.path)
            self._error = None
        self._enforce_cap()

    def _rotate(self) -> None:
        self._close_file(finish=True)
        self._open_next()

    def _try_reopen(self) -> bool:
        if self._file is not None:
            return True
        if time.monotonic() < self._retry_at:
            return False
        return self._open_next()

    def _open_next(self) -> bool:
        start_ns = self._clock()
        path: Path | None = None
        try:
            self._dir.mkdir(parents=True, exist_ok=True)
            path, self._index = next_path(self._dir, start_ns, self._index)
            meta = dict(self._metadata)
            meta["file_index"] = str(self._index - 1)
            meta["file_start"] = utc_stamp(start_ns)
            f = McapFile.create(
                path,
                start_ns=start_ns,
                metadata=meta,
                schemas=self._schemas,
                chunk_size=self._chunk_size,
                library=f"tjd/{self._metadata['version']}",
            )
        except Exception as exc:
            if path is not None:  # a full disk would otherwise collect one empty file per retry
                try:
                    path.unlink()
                except OSError:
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
                f.finish()
                self._retained.clear()
        except Exception as exc:
            self._fail_message(f"{f.path}: {exc}")
            self._requeue_retained()
            self._retry_at = time.monotonic() + self.retry_seconds
        finally:
            try:
                f.close()
            except Exception as exc:
                self._fail_message(f"{f.path}: {exc}")

    def _enforce_cap(self) -> None:
        enforce_size_cap(self._dir, self._max_total, self._file, self._fail_message)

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
        if f is not None and not f.has_messages_on_disk:
            try:  # nothing recoverable in it: do not leave it behind
                f.path.unlink()
            except OSError:
                pass
        self._retry_at = time.monotonic() + self.retry_seconds
