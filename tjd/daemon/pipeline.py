"""The task pipeline: tasks from ``<prefix>/task`` in arrival order, one Solution each.

Two threads:

- ``tjd-intake`` decodes and validates each task (:func:`tjd.core.decode.decode_task`)
  in arrival order, checks a ``queue`` task's start, computes a ``replace``
  task's hand-over and submits the planning job to the worker pool;
- ``tjd-commit`` commits planned tasks to the execution timeline in arrival
  order and answers each with its one Solution (:meth:`TaskPipeline.finish`:
  published on ``<prefix>/solution``, recorded, logged, counted).

A task is *admitted* when it arrives (:meth:`TaskPipeline.receive`, from a
Zenoh callback thread) if fewer than ``stream.queue_max`` tasks are admitted
and not yet executing; the others are answered ``busy`` unvalidated.
"""

from __future__ import annotations

import collections
import functools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..core.decode import DecodedTask, decode_task, task_id_of
from ..core.solution import Solution, SolutionStatus
from ..core.task import BoundaryState, Task
from ..errors import ErrorCode, InputError
from .executor import Executor, HandOver, start_mismatch
from .intake import Refused
from .journal import Journal
from .support import SHUTTING_DOWN, LiveConfig, dumps, error_solution, peek_json
from .transport import Outlets
from .workers import PRIORITY_REPLACE, PRIORITY_TASK, PlannerPool

__all__ = ["REPLACE_MARGIN_MS", "REPLACE_MIN_BUDGET_MS", "PipelineCounts", "TaskPipeline"]

log = logging.getLogger("tjd.daemon")

#: Time kept free between the end of a replace re-plan and its hand-over [ms]:
#: result transfer from the worker and the commit.
REPLACE_MARGIN_MS = 5.0
#: Smallest budget worth trying for a replace re-plan [ms].
REPLACE_MIN_BUDGET_MS = 2.0


class PipelineCounts(NamedTuple):
    """Tasks waiting (admitted and not answered, or on the timeline and not started: each
    counted once, the number admission holds to ``stream.queue_max``); received and
    rejected since start."""

    queued: int
    received: int
    rejected: int


@dataclass(frozen=True)
class _Received:
    """A payload from ``<prefix>/task`` (or why it was refused), waiting for the intake thread."""

    payload: bytes | Refused
    received_ns: int
    admitted: bool


@dataclass
class _Pending:
    """A task accepted from ``<prefix>/task``, waiting for its plan to be committed."""

    task: Task
    received_ns: int
    hand_over: HandOver | None = None  # replace mode
    as_planned: Task | None = None
    result: Solution | None = None
    done: threading.Event = field(default_factory=threading.Event)
    placed: bool = False  # on the timeline (no longer counted in flight)


class TaskPipeline:
    """Intake and commit of one daemon's tasks (see the module docstring).

    ``state_changed()`` is called whenever Status changes (a task answered or
    committed); ``stop`` ends both threads.
    """

    def __init__(
        self,
        live: LiveConfig,
        executor: Executor,
        pool: PlannerPool,
        journal: Journal,
        outlets: Outlets,
        stop: threading.Event,
        state_changed: Callable[[], None],
    ) -> None:
        self.live, self.executor, self.pool = live, executor, pool
        self.journal, self.outlets = journal, outlets
        self._stop, self._state_changed = stop, state_changed
        self._cond = threading.Condition()  # counters, the intake and the pending tasks
        self.tasks_received = 0
        self.tasks_rejected = 0
        self._inflight = 0  # tasks admitted, not yet committed or rejected
        self._intake: collections.deque[_Received] = collections.deque()
        self._pending: collections.deque[_Pending] = collections.deque()

    # ------------------------------------------------------------- accounting

    def receive(self, payload: bytes | Refused, received_ns: int) -> None:
        """Count, admit and queue one payload for the intake thread (a Zenoh callback thread)."""
        queue_max = self.live.config.stream.queue_max
        with self._cond:
            self.tasks_received += 1
            admitted = (
                isinstance(payload, bytes)
                and self._inflight + self.executor.queued_count < queue_max
            )
            if admitted:
                self._inflight += 1
            self._intake.append(_Received(payload, received_ns, admitted))
            self._cond.notify_all()

    def counts(self) -> PipelineCounts:
        """The tasks waiting and the counters, taken together (under the lock that admits
        and commits: a task moving onto the timeline is counted once, never twice)."""
        with self._cond:
            queued = self._inflight + self.executor.queued_count
            return PipelineCounts(queued, self.tasks_received, self.tasks_rejected)

    def wake(self) -> None:
        """Wake both threads (after ``stop`` was set)."""
        with self._cond:
            self._cond.notify_all()

    # ----------------------------------------------------------------- intake

    def intake_loop(self) -> None:
        while True:
            with self._cond:
                while not self._intake and not self._stop.is_set():
                    self._cond.wait(0.5)
                if self._stop.is_set():
                    return
                item = self._intake.popleft()
            try:
                self._handle(item)
            except Exception as exc:  # keep serving whatever happens
                log.exception("internal error handling a task")
                if item.admitted:
                    with self._cond:
                        self._inflight -= 1
                self.finish(
                    error_solution(None, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
                )

    def _handle(self, item: _Received) -> None:
        payload, received_ns = item.payload, item.received_ns
        if isinstance(payload, Refused):
            self.journal.refused(payload, self.journal.task_key, received_ns)
            self.finish(Solution.from_error(None, payload.error()))
            return
        if not item.admitted:
            # Busy beats every other verdict: the task is not validated (cheap under a flood).
            value = peek_json(payload)
            qm = self.live.config.stream.queue_max
            busy = error_solution(
                task_id_of(value),
                ErrorCode.BUSY,
                f"the queue is full ({qm} tasks waiting, stream.queue_max); try again later",
            )
            self.journal.task(value, payload, busy, received_ns)
            self.finish(busy)
            return
        decoded = decode_task(payload, self.live.defaults)
        if decoded.task is None:
            assert decoded.rejection is not None
            if decoded.failure is not None:
                log.error("task validation failed", exc_info=decoded.failure)
            self.journal.task(decoded.value, payload, decoded.rejection, received_ns)
            self.finish(decoded.rejection, admitted=True)
        elif decoded.task.mode == "queue":
            self._queue_task(decoded.task, decoded, payload, received_ns)
        else:
            self._replace_task(decoded.task, decoded, payload, received_ns)

    def _queue_task(
        self, task: Task, decoded: DecodedTask, payload: bytes, received_ns: int
    ) -> None:
        self.journal.task(decoded.value, payload, None, received_ns)
        err = self._precheck_queue(task)
        if err is not None:
            self.finish(Solution.from_error(task.id, err), admitted=True)
            return
        self._submit(_Pending(task, received_ns), task, PRIORITY_TASK)

    def _precheck_queue(self, task: Task) -> InputError | None:
        """Fast start_mismatch check; the exact one happens at commit.

        Where the robot will be depends on tasks still being planned: a task
        that starts at the pipeline's tail is right if they succeed, one that
        starts at the executor's end is right if they fail. Only a task that
        matches neither is rejected here; the rest are planned and checked
        against the outcome at commit.
        """
        with self._cond:
            tail = self._pending[-1].as_planned if self._pending else None
        now_err = self.executor.check_start(task.joints, task.waypoints[0])
        if tail is None or now_err is None:
            return now_err
        return start_mismatch(
            tail.joints,
            tail.waypoints[-1],
            task.joints,
            task.waypoints[0],
            self.executor.start_tolerance,
        )

    def _submit(self, pend: _Pending, planned: Task, priority: int) -> None:
        max_wait_ms = self.live.config.planner.max_wait_ms
        refusal = self.pool.wait_refusal(priority, planned.budget_ms, max_wait_ms)
        if refusal is not None:
            self.finish(error_solution(planned.id, ErrorCode.BUSY, refusal), admitted=True)
            return
        pend.as_planned = planned
        with self._cond:
            self._pending.append(pend)
            self._cond.notify_all()
        self.pool.submit(
            planned.to_dict(),
            budget_ms=planned.budget_ms,
            callback=functools.partial(self._planned, pend),
            priority=priority,
            task_id=planned.id,
        )

    def _planned(self, pend: _Pending, solution: Solution) -> None:
        """The pool's answer for ``pend`` (its dispatcher thread): the commit thread takes it."""
        pend.result = solution
        pend.done.set()
        with self._cond:
            self._cond.notify_all()

    # ---------------------------------------------------------------- replace

    def _replace_task(
        self, task: Task, decoded: DecodedTask, payload: bytes, received_ns: int
    ) -> None:
        def record_as_received() -> None:
            self.journal.task(decoded.value, payload, None, received_ns)

        if not self._wait_for_commits():
            record_as_received()
            self.finish(error_solution(task.id, ErrorCode.BUSY, SHUTTING_DOWN), admitted=True)
            return
        handover_s = self.live.config.stream.handover_s
        ho = self.executor.hand_over(time.time_ns() + int(handover_s * 1e9))
        if ho.position is None:
            # Nothing known about the robot yet: the task's own first waypoint defines it.
            record_as_received()
            self._submit(_Pending(task, received_ns), task, PRIORITY_REPLACE)
            return
        mismatch = _hand_over_mismatch(task, ho)
        if mismatch is not None:
            record_as_received()
            self.finish(mismatch, admitted=True)
            return
        # A dedicated publisher takes samples lead_ns early: the commit must beat that.
        remaining_ms = (
            ho.stamp_ns - time.time_ns() - self.executor.lead_ns
        ) / 1e6 - REPLACE_MARGIN_MS
        budget = min(task.budget_ms, remaining_ms)
        planned = _from_hand_over(task, ho, max(budget, REPLACE_MIN_BUDGET_MS))
        # Replay must re-plan what was planned: record the as-planned task.
        self.journal.planned(planned, received_ns)
        if budget < REPLACE_MIN_BUDGET_MS:
            message = (
                f"only {remaining_ms:.1f} ms left before the hand-over (stream.handover_s "
                f"{handover_s:g} s); the current motion continues"
            )
            self.finish(error_solution(task.id, ErrorCode.BUSY, message), admitted=True)
            return
        self._submit(_Pending(task, received_ns, hand_over=ho), planned, PRIORITY_REPLACE)

    def _wait_for_commits(self) -> bool:
        """Wait until every earlier task is committed: the hand-over state must come from
        the final timeline (arrival order is the contract). False when stopping instead."""
        with self._cond:
            while self._pending and not self._stop.is_set():
                self._cond.wait(0.05)
        return not self._stop.is_set()

    # ----------------------------------------------------------------- commit

    def commit_loop(self) -> None:
        while True:
            with self._cond:
                while (
                    not (self._pending and self._pending[0].done.is_set())
                    and not self._stop.is_set()
                ):
                    self._cond.wait(0.5)
                if self._stop.is_set():
                    return
                pend = self._pending[0]
            try:
                solution = self._commit(pend)
            except Exception as exc:
                log.exception("internal error committing task %r", pend.task.id)
                solution = error_solution(
                    pend.task.id, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}"
                )
            with self._cond:
                self._pending.popleft()
                self._cond.notify_all()
            self.finish(solution, admitted=not pend.placed)

    def _commit(self, pend: _Pending) -> Solution:
        result = pend.result
        assert result is not None
        if not result.ok:
            if pend.hand_over is not None and result.error:
                err = dict(result.error)
                err["message"] = (
                    f"{err.get('message', '')} (re-plan from the state at the hand-over; "
                    "the current motion continues)"
                )
                return replace(result, error=err)
            return result
        traj = result.trajectory()
        task = pend.task
        try:
            # Placed and no longer in flight at once, under the lock that admits and
            # counts (:meth:`counts`): Status never counts the task twice.
            with self._cond:
                if pend.hand_over is None:
                    seg = self.executor.enqueue(
                        task.id, task.joints, traj, first_waypoint=task.waypoints[0]
                    )
                    dropped = []
                else:
                    ho = pend.hand_over
                    seg, dropped = self.executor.replace(
                        task.id, task.joints, traj, ho.k, version=ho.version
                    )
                self._inflight -= 1
                pend.placed = True
        except InputError as exc:
            return result.with_error(SolutionStatus.REJECTED, exc.to_dict())
        if dropped:
            log.info("task %r replaced queued task(s) %s", task.id, dropped)
        self._state_changed()
        return result.with_start_stamp(seg.start_stamp_ns)

    # ----------------------------------------------------------------- answer

    def finish(self, solution: Solution, *, admitted: bool = False) -> None:
        """Answer a task: record and publish its one Solution; update the counters.

        ``admitted``: the task counted as admitted (it no longer does).
        """
        with self._cond:
            if admitted:
                self._inflight -= 1
            if not solution.ok:
                self.tasks_rejected += 1
            self._cond.notify_all()
        message = solution.to_dict()
        # Recorded before it is published: a client that has its answer once the
        # recording synced past then knows it is recorded (Status recording_synced_ns).
        self.journal.solution(message)
        self.outlets.put_solution(dumps(message))
        status = solution.status.value
        if solution.error:
            err = solution.error
            log.info(
                "task %r %s: %s %s %s",
                solution.task_id,
                status,
                err.get("code"),
                err.get("path"),
                err.get("message"),
            )
        else:
            log.info(
                "task %r %s, duration %.4g s, start %s",
                solution.task_id,
                status,
                solution.duration or 0.0,
                solution.start_stamp_ns,
            )
        self._state_changed()

    def answer_unfinished(self) -> None:
        """On shutdown: a ``busy`` Solution for every received task not yet answered."""
        with self._cond:
            intake, self._intake = list(self._intake), collections.deque()
            pending, self._pending = list(self._pending), collections.deque()
        for item in intake:
            if isinstance(item.payload, Refused):
                self.journal.refused(item.payload, self.journal.task_key, item.received_ns)
                sol = error_solution(None, ErrorCode.BUSY, SHUTTING_DOWN)
            else:
                value = peek_json(item.payload)
                sol = error_solution(task_id_of(value), ErrorCode.BUSY, SHUTTING_DOWN)
                self.journal.task(value, item.payload, sol, item.received_ns)
            self.finish(sol, admitted=item.admitted)
        for pend in pending:
            self.finish(error_solution(pend.task.id, ErrorCode.BUSY, SHUTTING_DOWN), admitted=True)
        if intake or pending:
            log.info(
                "answered %d unfinished task(s) with busy on shutdown", len(intake) + len(pending)
            )


def _hand_over_mismatch(task: Task, ho: HandOver) -> Solution | None:
    """``start_mismatch`` for a replace task whose joints are not those executing at the hand-
    over."""
    assert ho.position is not None
    if ho.joints is not None and tuple(task.joints) != tuple(ho.joints):
        message = f"joints {list(task.joints)} differ from the executing joints {list(ho.joints)}"
    elif ho.position.shape[0] != task.n_joints:
        message = f"task has {task.n_joints} joints, the robot has {ho.position.shape[0]}"
    else:
        return None
    return error_solution(task.id, ErrorCode.START_MISMATCH, message, "/joints")


def _from_hand_over(task: Task, ho: HandOver, budget_ms: float) -> Task:
    """``task`` re-planned from the commanded state at the hand-over, with ``budget_ms``."""
    assert ho.position is not None
    waypoints = task.waypoints.copy()
    waypoints[0] = ho.position
    return task.with_changes(
        waypoints=waypoints,
        start=BoundaryState(
            np.asarray(ho.velocity, dtype=float).copy(),
            np.asarray(ho.acceleration, dtype=float).copy(),
        ),
        budget_ms=budget_ms,
    )
