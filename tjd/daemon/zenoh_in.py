"""The daemon's Zenoh callbacks: ``<prefix>/task`` samples and ``<prefix>/plan`` queries.

Zenoh callback threads only admit and enqueue (tasks: :class:`~tjd.daemon.pipeline.TaskPipeline`)
or hand over (plan queries: straight to the worker pool, answered from its
dispatcher thread): size and encoding first (:mod:`tjd.daemon.intake`), then
the queue bounds and the honest-wait admission (``planner.max_wait_ms``).
They never plan and never undeclare anything.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from typing import Any

from ..core.decode import task_id_of
from ..core.solution import Solution
from ..core.task import TaskDefaults
from ..errors import ErrorCode
from .intake import Refused, read_payload
from .journal import Journal
from .pipeline import TaskPipeline
from .support import LiveConfig, dumps, error_solution, peek_json, quiet
from .transport import JSON, is_delete
from .workers import PRIORITY_QUERY, PlannerPool

__all__ = ["ZenohIntake"]

log = logging.getLogger("tjd.daemon")


class ZenohIntake:
    """The callbacks of one daemon on ``prefix``; counts plan queries (``queries_received``)."""

    def __init__(
        self,
        live: LiveConfig,
        pipeline: TaskPipeline,
        pool: PlannerPool,
        journal: Journal,
        prefix: str,
    ) -> None:
        self.live, self.pipeline, self.pool, self.journal = live, pipeline, pool, journal
        self.task_key, self.plan_key = f"{prefix}/task", f"{prefix}/plan"
        self._lock = threading.Lock()
        self.queries_received = 0
        self._queries_inflight = 0

    def on_task(self, sample: Any) -> None:
        """A ``<prefix>/task`` sample (Zenoh callback thread): admit and enqueue only."""
        if is_delete(sample):
            return  # a DELETE on <prefix>/task carries no task
        now = time.time_ns()
        # Size and encoding before work: an oversized payload is not copied for intake.
        max_bytes = self.live.config.planner.max_payload_bytes
        payload = read_payload(sample.payload, sample.encoding, max_bytes, key=self.task_key)
        self.pipeline.receive(payload, now)

    def on_query(self, query: Any) -> None:
        """A ``<prefix>/plan`` query (Zenoh callback thread): hand it to a worker, return at
        once."""
        now = time.time_ns()
        config = self.live.config
        payload = read_payload(
            query.payload, query.encoding, config.planner.max_payload_bytes, key=self.plan_key
        )
        if isinstance(payload, Refused):
            with self._lock:
                self.queries_received += 1
            sol = Solution.from_error(None, payload.error())
            self.journal.refused(payload, self.plan_key, now)
            message = sol.to_dict()
            self.journal.solution(message)
            self._reply(query, sol, message)
            return
        # Decode once here (size-capped): for the recording and the overrun guard's budget.
        value = peek_json(payload)
        budget = _budget_of(value, self.live.defaults)
        queue_max = config.stream.queue_max
        with self._lock:
            self.queries_received += 1
            if self._queries_inflight >= queue_max:
                busy = f"{queue_max} plan queries are already being solved (stream.queue_max)"
            else:
                busy = self.pool.wait_refusal(PRIORITY_QUERY, budget, config.planner.max_wait_ms)
            if busy is None:
                self._queries_inflight += 1
        self.journal.query(value, now)
        if busy is not None:
            sol = error_solution(task_id_of(value), ErrorCode.BUSY, busy)
            self._answer(query, value, payload, now, sol)
            return
        self.pool.submit(
            payload,
            budget_ms=budget,
            callback=functools.partial(self._planned, query, value, payload, now),
            priority=PRIORITY_QUERY,
            task_id=task_id_of(value),
        )

    def _planned(
        self, query: Any, value: Any, payload: bytes, received_ns: int, solution: Solution
    ) -> None:
        """The pool's answer to a query (its dispatcher thread)."""
        with self._lock:
            self._queries_inflight -= 1
        self._answer(query, value, payload, received_ns, solution)

    def _answer(
        self, query: Any, value: Any, payload: bytes, received_ns: int, solution: Solution
    ) -> None:
        """Record and send a query's one answer (recorded like a task: see journal.py)."""
        message = solution.to_dict()
        self.journal.query_answered(value, payload, solution, message, received_ns)
        self._reply(query, solution, message)

    def _reply(self, query: Any, solution: Solution, message: dict[str, Any]) -> None:
        try:
            body = dumps(message)
            if solution.ok:
                query.reply(self.plan_key, body, encoding=JSON)
            else:
                query.reply_err(body, encoding=JSON)
        except Exception as exc:
            log.warning("cannot reply to a plan query: %s", exc)
        finally:
            # Zenoh 1.x: the querier waits until every Query instance is finalized.
            quiet(query.drop)


def _budget_of(value: Any, defaults: TaskDefaults) -> float:
    """The budget [ms] a plan query asks for, for the overrun guard and admission
    (no validation: the worker validates); the largest allowed when it says none usable."""
    if isinstance(value, dict):
        b = value.get("budget_ms", defaults.budget_ms)
        if (
            isinstance(b, (int, float))
            and not isinstance(b, bool)
            and 0 < b <= defaults.max_budget_ms
        ):
            return float(b)
    return float(defaults.max_budget_ms)
