"""Healing the planner pool: a worker that died, overran its job's budget or hangs in a
solver build is answered for (its job, once) and replaced (:class:`PoolHealing`, the
part of :class:`tjd.daemon.workers.PlannerPool` that ends and respawns workers).

Runs on the pool's dispatcher thread; the pool's lock guards the slots.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from ..core.solution import Solution
from ..core.task import TaskDefaults
from ..errors import ErrorCode
from .pool_timing import Guards
from .support import error_solution
from .worker_handle import WorkerHandle

__all__ = ["RESPAWN_BACKOFF_S", "PoolHealing"]

log = logging.getLogger("tjd.daemon.workers")  # the pool's: one logger for its story

#: A worker that died before it was ready is respawned after this long [s]
#: (a broken install must not spin); one that died while serving, at once.
RESPAWN_BACKOFF_S = 1.0


class PoolHealing:
    """Ending and replacing workers, answering the jobs they held; the heartbeat."""

    _slots: list[WorkerHandle | None]
    _respawn_at: list[float]
    _cond: threading.Condition
    _stop: bool
    _ctx: Any
    _job_fn: Callable[..., Any]
    defaults: TaskDefaults | None
    guards: Guards
    on_beat: Callable[[], None] | None
    restarts: int
    overruns: int
    build_timeouts: int

    def _spawn(self) -> WorkerHandle:
        """A new worker, warmed up for the free knots the defaults plan with."""
        free_knots = self.defaults.free_knots if self.defaults is not None else 0
        return WorkerHandle.spawn(self._ctx, self._job_fn, free_knots)

    def _receive(self, w: WorkerHandle) -> None:  # pragma: no cover - the pool's
        raise NotImplementedError

    def _replace(self, w: WorkerHandle, *, backoff: bool) -> None:
        """End ``w`` and spawn a new worker in its slot (after RESPAWN_BACKOFF_S when
        ``backoff``)."""
        with self._cond:
            i = self._slots.index(w)
            self._slots[i] = None  # first: nobody reads the old one once it is closed
            self._respawn_at[i] = time.monotonic() + (RESPAWN_BACKOFF_S if backoff else 0.0)
            self.restarts += 1
        w.stop(graceful=False)
        self._respawn_due()

    def _respawn_due(self) -> None:
        now = time.monotonic()
        for i, w in enumerate(self._slots):
            if w is None and now >= self._respawn_at[i] and not self._stop:
                try:
                    new = self._spawn()
                except Exception as exc:  # pragma: no cover - cannot spawn at all
                    log.critical("cannot start a planner worker: %s", exc)
                    self._respawn_at[i] = now + RESPAWN_BACKOFF_S
                    continue
                with self._cond:
                    self._slots[i] = new

    def _died(self, w: WorkerHandle) -> None:
        if w.conn.poll(0):  # an answer sent just before the end still counts
            self._receive(w)
        w.proc.join(timeout=1.0)
        how = w.how_it_ended()
        with self._cond:
            job, w.job = w.job, None
        if job is not None:
            log.error(
                "planner worker %s died (%s) on task %r; answering internal and starting a new "
                "worker",
                w.pid,
                how,
                job.task_id,
            )
            self._deliver(
                job,
                error_solution(
                    job.task_id,
                    ErrorCode.INTERNAL,
                    f"the planner worker died ({how}) while planning this task; a new worker was "
                    "started",
                ),
            )
        else:
            log.error("planner worker %s died (%s) while idle; starting a new worker", w.pid, how)
        self._replace(w, backoff=not w.ready)

    def _check_overruns(self) -> None:
        now = time.monotonic()
        for w in [w for w in self._slots if w is not None]:
            job = w.job
            if job is None or not self.guards.job_overran(job, w.cpu_seconds(), now):
                continue
            self.overruns += 1
            limit = self.guards.job_cpu_s(job)
            log.error(
                "planner exceeded its budget on task %r (%.0f ms budget, killed after %.2f s of "
                "CPU, or of wall time where that is not known or it hung); "
                "restarting worker %s",
                job.task_id,
                job.budget_ms,
                limit,
                w.pid,
            )
            with self._cond:
                w.job = None
            self._deliver(
                job,
                error_solution(
                    job.task_id,
                    ErrorCode.INTERNAL,
                    f"planner overran its budget of {job.budget_ms:g} ms (stopped after "
                    f"{limit:.2f} s)",
                ),
            )
            self._replace(w, backoff=False)

    def _check_builds(self) -> None:
        """Kill and replace every worker building solvers past its limit; while within it,
        a build counts as a heartbeat (a build of a large shape may outlast a beat's age)."""
        now = time.monotonic()
        for w in [w for w in self._slots if w is not None and w.build is not None]:
            build = w.build
            assert build is not None
            if now <= self.guards.build_ends_at(build):
                self._alive()
                continue
            self.build_timeouts += 1
            log.error(
                "planner worker %s still building solvers for %s after %.1f s (estimated "
                "%.2f s, limit %.1f s of wall time); killing it and starting a new worker",
                w.pid,
                build.shapes,
                now - build.started_s,
                build.estimate_s,
                self.guards.build_limit_s(build),
            )
            with self._cond:
                job, w.job = w.job, None
            if job is not None:  # (its answer comes before the build: not expected)
                why = f"the planner worker was killed: its solver build for {build.shapes} hung"
                self._deliver(job, error_solution(job.task_id, ErrorCode.INTERNAL, why))
            self._replace(w, backoff=False)

    def _alive(self) -> None:
        """The planner heartbeat (``on_beat``), for the systemd watchdog."""
        if self.on_beat is not None:
            try:
                self.on_beat()
            except Exception:  # pragma: no cover - a broken beat must not stop planning
                log.exception("planner heartbeat callback failed")

    def _deliver(self, job: Any, solution: Solution) -> None:
        try:
            job.callback(solution)
        except Exception:
            log.exception("solution callback failed for task %r", job.task_id)
