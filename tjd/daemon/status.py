"""Status (schemas/status.schema.json): built from every part of the daemon, published
at 1 Hz and on every state change (``tjd-status``), and the stream's health.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from typing import Any

from .. import __version__
from ..recording.writer import TOPICS, Recorder
from .executor import Executor
from .health import LateWindow, StreamHealth
from .journal import Journal
from .pipeline import TaskPipeline
from .schedule import LatenessStats
from .sdnotify import Notifier
from .stream import Streamer
from .support import dumps
from .transport import Outlets
from .workers import PlannerPool
from .zenoh_in import ZenohIntake

__all__ = ["StatusReporter", "StreamHealthWatch"]

log = logging.getLogger("tjd.daemon")

#: Topics whose recording losses Status reports (``recording_lost``).
_RECORDED_TOPICS = tuple(TOPICS)
#: At most ~20 Status messages per second even under a task storm [s].
_MIN_STATUS_GAP_S = 0.05


class StreamHealthWatch:
    """Setpoint lateness over the last 5 s (:class:`LateWindow`); logs when the stream
    turns unhealthy and when it recovers. ``cause``: why it is unhealthy now, or None."""

    def __init__(self, stats: LatenessStats, max_late_fraction: float) -> None:
        self.stats = stats
        self.window = LateWindow(max_late_fraction)
        self.cause: str | None = None

    def update(self, lat: Mapping[str, Any] | None = None) -> StreamHealth:
        """Health now (``lat``: a :meth:`LatenessStats.snapshot` already taken)."""
        lat = self.stats.snapshot() if lat is None else lat
        health = self.window.update(
            time.monotonic(), int(lat["samples"]), int(lat["deadline_misses"])
        )
        cause = health.cause
        if (cause is None) != (self.cause is None):
            if cause is not None:
                log.error(
                    "unhealthy: %s (max lateness %.0f us since start)",
                    cause,
                    lat["max_lateness_us"],
                )
            else:
                log.warning(
                    "setpoint stream on time again (%.2f %% late over the last %.1f s)",
                    100 * health.late_fraction,
                    health.window_s,
                )
        self.cause = cause
        return health


class StatusReporter:
    """Builds and publishes one daemon's Status; :meth:`loop` is the ``tjd-status`` thread.

    ``recording_error``: why recording is off (the recorder could not start), or None.
    """

    def __init__(
        self,
        *,
        executor: Executor,
        pipeline: TaskPipeline,
        intake: ZenohIntake,
        pool: PlannerPool,
        streamer: Streamer,
        health: StreamHealthWatch,
        recorder: Recorder | None,
        recording_error: str | None,
        outlets: Outlets,
        journal: Journal,
    ) -> None:
        self.executor, self.pipeline, self.intake = executor, pipeline, intake
        self.pool, self.streamer, self.health = pool, streamer, health
        self.recorder, self.recording_error = recorder, recording_error
        self.outlets, self.journal = outlets, journal

    def status(self) -> dict[str, Any]:
        """The current Status message."""
        snap = self.executor.snapshot()
        lat = self.health.stats.snapshot()
        health = self.health.update(lat)
        queued, received, rejected = self.pipeline.counts()
        stream = self.streamer.status_fields()
        return {
            "stamp_ns": time.time_ns(),
            "state": snap["state"],
            "active_task": snap["active_task"],
            "queued": queued,
            "tasks_received": received,
            "tasks_rejected": rejected,
            "tasks_completed": snap["tasks_completed"],
            "setpoints_published": self.streamer.published,
            "deadline_misses": lat["deadline_misses"],
            "max_lateness_us": lat["max_lateness_us"],
            **stream,
            **self._recording(),
            "version": __version__,
            "queries_received": self.intake.queries_received,
            "planner_restarts": self.pool.restarts,
            "planner_building": self.pool.building,
            "planner_build_timeouts": self.pool.build_timeouts,
            **self._recording_loss(),
            "stream_late_fraction": round(health.late_fraction, 6),
            "stream_unhealthy": health.cause,
        }

    def recording_file(self) -> str | None:
        """The recording file being written, None when none (off, failed, closed)."""
        return self.recorder.current_file if self.recorder is not None else None

    def _recording(self) -> dict[str, Any]:
        rec = self.recorder
        error = (rec.error if rec is not None else None) or self.recording_error
        return {"recording": self.recording_file(), "recording_error": error}

    def _recording_loss(self) -> dict[str, Any]:
        """Messages not recorded (in all, per topic) and held for a writable file."""
        rec = self.recorder
        by_topic = rec.loss_by_topic if rec is not None else {}
        return {
            "recording_dropped": rec.dropped + rec.lost if rec is not None else 0,
            "recording_lost": {t: by_topic.get(t, 0) for t in _RECORDED_TOPICS},
            "recording_backlog": rec.backlog if rec is not None else 0,
            "recording_synced_ns": rec.synced_ns if rec is not None else None,
        }

    def publish(self) -> dict[str, Any]:
        """Publish (and record) the current Status; returns it."""
        st = self.status()
        self.outlets.put_status(dumps(st))
        self.journal.status(st)
        return st

    def line(self) -> str:
        """Status in one line, for systemd (``STATUS=``)."""
        return status_line(self.status())

    def loop(self, changed: threading.Event, stop: threading.Event, notifier: Notifier) -> None:
        """Publish Status every second and whenever ``changed`` is set, until ``stop``."""
        last_line = ""
        while not stop.is_set():
            changed.wait(1.0)
            changed.clear()
            if stop.is_set():
                return
            try:
                line = status_line(self.publish())
                if line != last_line and notifier.enabled:
                    notifier.status(line)
                    last_line = line
            except Exception:
                log.exception("cannot publish status")
            stop.wait(_MIN_STATUS_GAP_S)


def status_line(st: Mapping[str, Any]) -> str:
    """One line of a Status: state, active task, queue, tasks, lateness."""
    return (
        f"{st['state']} {st['active_task'] or '-'}; queued {st['queued']}; "
        f"tasks {st['tasks_received']} ({st['tasks_rejected']} rejected); "
        f"misses {st['deadline_misses']}, max lateness {st['max_lateness_us']:.0f} us"
    )
