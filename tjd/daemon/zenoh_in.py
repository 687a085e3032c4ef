"""The daemon's Zenoh callbacks and what they record (a part of :class:`tjd.daemon.service.Daemon`).

Zenoh callback threads only admit and enqueue (tasks) or hand over (plan
queries): size and encoding first (:mod:`tjd.daemon.intake`), then the queue
bounds and the honest-wait admission (``planner.max_wait_ms``).
"""

from __future__ import annotations

import logging
import time
from typing import Any

from .intake import Refused, read_payload
from .support import _budget_of, _is_delete, _quiet, _task_id_of, _try_decode, dumps
from .workers import PRIORITY_QUERY, error_solution

__all__ = ["ZenohIntake"]

log = logging.getLogger("tjd.daemon")


class ZenohIntake:
    """Mixin of :class:`~tjd.daemon.service.Daemon`: ``<prefix>/task`` and ``<prefix>/plan`` in,
    their records out. Uses the Daemon's config, locks, pool and recorder."""

    config: Any
    defaults: Any
    prefix: str
    recorder: Any
    pool: Any
    executor: Any
    _cond: Any  # threading.Condition over _lock
    _lock: Any
    _intake: Any
    _encoding: Any
    tasks_received: int
    queries_received: int
    _inflight: int
    _queries_inflight: int

    def _on_task(self, sample: Any) -> None:
        # Zenoh callback thread: admit and enqueue only.
        if _is_delete(sample):
            return  # a DELETE on <prefix>/task carries no task
        now = time.time_ns()
        # Size and encoding before work: an oversized payload is not copied for intake.
        payload = read_payload(
            sample.payload,
            sample.encoding,
            self.config.planner.max_payload_bytes,
            key=f"{self.prefix}/task",
        )
        with self._cond:
            self.tasks_received += 1
            queued = self.executor.queued_count if self.executor is not None else 0
            admitted = (
                isinstance(payload, bytes)
                and self._inflight + queued < self.config.stream.queue_max
            )
            if admitted:
                self._inflight += 1
            self._intake.append((payload, now, admitted))
            self._cond.notify_all()

    def _on_query(self, query: Any) -> None:
        # Zenoh callback thread: hand the query to a worker and return at once.
        now = time.time_ns()
        payload = read_payload(
            query.payload,
            query.encoding,
            self.config.planner.max_payload_bytes,
            key=f"{self.prefix}/plan",
        )
        if isinstance(payload, Refused):
            with self._lock:
                self.queries_received += 1
            sol = error_solution(None, payload.code.value, payload.message)
            self._record_refused(payload, f"{self.prefix}/plan", now)
            if self.recorder is not None:
                self.recorder.record("/tjd/solution", sol, log_time_ns=time.time_ns())
            self._reply(query, sol)
            return
        # Decode once here (size-capped): for the recording and the overrun guard's budget.
        decoded = _try_decode(payload)
        budget = _budget_of(decoded, self.defaults)
        with self._lock:
            self.queries_received += 1
            busy: str | None = None
            if self._queries_inflight >= self.config.stream.queue_max:
                busy = f"{self.config.stream.queue_max} plan queries are already being solved (stream.queue_max)"
            else:
                busy = self._wait_refusal(PRIORITY_QUERY, budget)
            if busy is None:
                self._queries_inflight += 1
        if self.recorder is not None:
            if isinstance(decoded, dict):
                self.recorder.record("/tjd/task", decoded, log_time_ns=now)
        if busy is not None:
            sol = error_solution(_task_id_of(decoded), "busy", busy)
            self._record_query(decoded, payload, sol, now)
            self._reply(query, sol)
            return

        def done(solution: dict[str, Any]) -> None:
            with self._lock:
                self._queries_inflight -= 1
            self._record_query(decoded, payload, solution, now)
            self._reply(query, solution)

        assert self.pool is not None
        self.pool.submit(
            payload,
            budget_ms=budget,
            callback=done,
            priority=PRIORITY_QUERY,
            received_ns=now,
            task_id=_task_id_of(decoded),
        )

    def _record_query(
        self, decoded: Any, payload: bytes, solution: dict[str, Any], received_ns: int
    ) -> None:
        """Plan queries are recorded like tasks: the task as received (above), then its Solution."""
        if self.recorder is None:
            return
        if not isinstance(decoded, dict):
            err = solution.get("error") or {
                "code": "invalid_task",
                "message": "not a JSON object",
                "path": "",
            }
            self.recorder.record_rejected(
                payload, err, key=f"{self.prefix}/plan", log_time_ns=received_ns
            )
        self.recorder.record("/tjd/solution", solution, log_time_ns=time.time_ns())

    def _reply(self, query: Any, solution: dict[str, Any]) -> None:
        try:
            body = dumps(solution)
            if solution.get("status") in ("optimal", "feasible"):
                query.reply(f"{self.prefix}/plan", body, encoding=self._encoding)
            else:
                query.reply_err(body, encoding=self._encoding)
        except Exception as exc:
            log.warning("cannot reply to a plan query: %s", exc)
        finally:
            # Zenoh 1.x: the querier waits until every Query instance is finalized.
            _quiet(query.drop)

    def _record_refused(self, ref: Refused, key: str, received_ns: int) -> None:
        """A payload refused before decoding: its size, digest and first bytes only."""
        if self.recorder is not None:
            self.recorder.record_rejected(
                ref.head,
                ref.error(),
                key=key,
                log_time_ns=received_ns,
                size_bytes=ref.size_bytes,
                sha256=ref.sha256,
                encoding=ref.encoding or None,
            )

    def _record_task(
        self, decoded: Any, payload: bytes, rejected: dict[str, Any] | None, received_ns: int
    ) -> None:
        if self.recorder is None:
            return
        if isinstance(decoded, dict):
            self.recorder.record("/tjd/task", decoded, log_time_ns=received_ns)
        else:
            err = (rejected or {}).get("error") or {
                "code": "invalid_task",
                "message": "not a JSON object",
                "path": "",
            }
            self.recorder.record_rejected(
                payload, err, key=f"{self.prefix}/task", log_time_ns=received_ns
            )

    def _wait_refusal(self, priority: int, budget_ms: float) -> str | None:
        """Admission: why a job would wait too long (``busy``), None when it may be queued."""
        assert self.pool is not None
        wait_ms = self.pool.expected_wait_ms(priority)
        bound = self.config.planner.max_wait_ms
        if wait_ms + budget_ms <= bound:
            return None
        return (
            f"expected queue wait {wait_ms:.0f} ms + budget {budget_ms:g} ms exceeds planner.max_wait_ms "
            f"{bound:g}; try again later"
        )
