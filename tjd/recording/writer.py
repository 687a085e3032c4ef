"""MCAP recording of everything tjd receives and publishes.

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

:attr:`Recorder.synced_ns` says up to when everything received is on disk.
"""

from __future__ import annotations

import collections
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

from .. import __version__
from ..errors import RecordingError
from .files import McapFile
from .loop import Kind, Queued, WriterLoop
from .records import (
    SCHEMA_TITLES,
    TOPICS,
    RejectedPayload,
    schema_text,
    utc_stamp,
)

__all__ = ["Recorder"]

log = logging.getLogger("tjd.recording")

_RETRY_SECONDS = 0.5  # after an I/O error, try a new file this often [s]
_BATCH = 1000  # messages written between two flush checks


class Recorder(WriterLoop):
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
        self._synced_ns: int | None = None
        self._error: str | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        self._count_lock = threading.Lock()
        self._stop = threading.Event()
        self._file: McapFile | None = None
        self._index = 0
        self._retry_at = 0.0
        self._session_ns = clock_ns()
        self._metadata = {
            "version": __version__,
            "host": socket.gethostname(),
            "pid": str(os.getpid()),
            "session_start": utc_stamp(self._session_ns),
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
                    {"title": SCHEMA_TITLES[kind], "type": "object"}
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
            self._put(Queued(Kind.MESSAGE, topic, message, log_time_ns, publish_time_ns))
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
                stamp_ns = message["stamp_ns"]
                self._put(Queued(Kind.ENCODED, "/tjd/setpoint", encoded, log_time_ns, stamp_ns))
            else:
                self._put(Queued(Kind.MESSAGE, "/tjd/setpoint", message, log_time_ns, None))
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
            rejected = RejectedPayload(bytes(payload), error, key, size_bytes, sha256, encoding)
            self._put(Queued(Kind.REJECTED, "/tjd/rejected", rejected, log_time_ns, None))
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
            self._put(Queued(Kind.ROTATE, "", dict(metadata or {}), 0, None))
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
    def synced_ns(self) -> int | None:
        """Wall-clock time [ns] before which every message handed to ``record*()`` is on
        disk (fsync'ed) or counted lost: a crash now loses nothing received before it.
        None until the writer thread first ran."""
        return self._synced_ns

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

    def _put(self, item: Queued) -> None:
        if self._closed:
            self._count_drop(lost=True, topic=item.topic)
            return
        # deque.append is atomic under the GIL: no lock on the caller's path
        if len(self._queue) >= self._queue_max:
            self._count_drop(topic=item.topic)
            return
        self._queue.append(item)
