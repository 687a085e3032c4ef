"""Planning off the setpoint clock: a pool of spawned worker processes.

The optimiser is CPU-bound Python/NumPy/SciPy; run in a thread beside a 1 kHz
setpoint loop it would hold the GIL for milliseconds. So planning runs in
``concurrent.futures.ProcessPoolExecutor`` workers started with the
``spawn`` method (never fork: the daemon has Zenoh threads), created and warmed
up *before* the Zenoh session is opened.

:class:`PlannerPool` adds what the executor lacks:

- a priority queue in front of the workers (execution tasks, and above all
  replace re-plans with a hand-over deadline, go before plan queries), with
  at most one job in flight per worker;
- a budget-overrun guard: a job still running ``guard_factor * budget +
  guard_s`` after it was handed to a worker gets an ``internal`` rejected
  Solution, and the pool is rebuilt (its processes terminated) so that a
  runaway solve cannot wedge the daemon;
- a heartbeat (``on_beat``) whenever a worker answers, with idle pings, for
  the systemd watchdog.

Callbacks run on the pool's dispatcher thread; they must be quick.
"""

from __future__ import annotations

import heapq
import itertools
import json
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from ..task import TaskDefaults

__all__ = ["PlannerPool", "PRIORITY_REPLACE", "PRIORITY_TASK", "PRIORITY_QUERY", "plan_job", "error_solution"]

log = logging.getLogger(__name__)

PRIORITY_REPLACE = 0
PRIORITY_TASK = 1
PRIORITY_QUERY = 2


# --------------------------------------------------------------------------- #
# functions run inside the worker processes (module level: picklable)


#: Niceness added to worker processes: when CPU is short the setpoint loop wins.
WORKER_NICE = 10


def _worker_init() -> None:
    # Import the planning stack and build the paper shape's solvers once per
    # worker so the first job is not slow; ignore SIGINT: the daemon stops
    # its workers itself on shutdown.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(WORKER_NICE)
    except OSError:  # pragma: no cover - not permitted: plan at normal priority
        pass
    from tjd.planner import warm_up

    warm_up()


def _ping() -> int:
    return os.getpid()


def plan_job(payload: bytes | str | Mapping[str, Any], defaults: TaskDefaults | None, received_ns: int | None) -> dict[str, Any]:
    """Worker entry point: ``tjd.planner.plan_payload`` -> the wire Solution dict.

    ``received_ns`` is the daemon's receive stamp (kept for logs; the planner
    does not need it).
    """
    from tjd.planner import plan_payload

    fault_id = os.environ.get("TJD_FAULT_CRASH_TASK_ID")
    if fault_id:
        # Fault injection for tests: a planner failure on one task id, so the
        # `internal` path can be provoked over Zenoh. Off unless set.
        try:
            task_id = json.loads(payload).get("id") if not isinstance(payload, Mapping) else payload.get("id")
        except (ValueError, AttributeError, TypeError, RecursionError):
            task_id = None
        if task_id == fault_id:
            raise RuntimeError(f"injected planner failure for task {fault_id!r}")
    return plan_payload(payload, defaults).to_dict()


def error_solution(task_id: str | None, code: str, message: str, path: str = "") -> dict[str, Any]:
    """A rejected (or, for ``infeasible``, infeasible) wire Solution made by the daemon itself."""
    from ..solution import Solution

    return Solution.rejected(task_id, {"code": code, "message": message, "path": path}).to_dict()


# --------------------------------------------------------------------------- #


@dataclass(order=True)
class _Job:
    priority: int
    seq: int
    payload: Any = field(compare=False)
    budget_ms: float = field(compare=False)
    received_ns: int | None = field(compare=False)
    task_id: str | None = field(compare=False)
    callback: Callable[[dict[str, Any]], None] = field(compare=False)
    future: Future | None = field(default=None, compare=False)
    started: float = field(default=0.0, compare=False)
    retried: bool = field(default=False, compare=False)


class PlannerPool:
    """Planner worker processes with priorities and a budget-overrun guard.

    ``workers`` processes; ``defaults`` the TaskDefaults passed to every job
    (replace with :meth:`set_defaults`, e.g. on SIGHUP). A job overruns when it
    has run longer than ``guard_factor * budget_ms + guard_s`` (budget in
    [ms], guard in [s]). ``on_beat()`` is called whenever a worker answers.
    ``job`` is the function the workers run (``plan_job``; tests may inject another
    picklable one with the same signature).
    """

    def __init__(
        self,
        workers: int,
        defaults: TaskDefaults | None,
        *,
        guard_factor: float = 2.0,
        guard_s: float = 1.0,
        ping_s: float = 1.0,
        on_beat: Callable[[], None] | None = None,
        job: Callable[..., dict[str, Any]] = plan_job,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.defaults = defaults
        self.guard_factor = guard_factor
        self.guard_s = guard_s
        self.ping_s = ping_s
        self.on_beat = on_beat
        self._job_fn = job
        self._ctx = multiprocessing.get_context("spawn")
        self._pool: ProcessPoolExecutor | None = None
        self._heap: list[_Job] = []
        self._running: list[_Job] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._ping: Future | None = None
        self._last_answer = time.monotonic()
        self.restarts = 0
        self.overruns = 0
        self.completed = 0

    # ------------------------------------------------------------ lifecycle

    def start(self, timeout_s: float = 60.0) -> None:
        """Spawn and warm up all workers (blocking), then start the dispatcher."""
        self._pool = self._new_pool(timeout_s)
        self._thread = threading.Thread(target=self._run, name="tjd-planner-dispatch", daemon=True)
        self._thread.start()

    def _new_pool(self, timeout_s: float) -> ProcessPoolExecutor:
        # One BLAS thread per worker: OpenBLAS threads busy-wait, and on a small
        # machine they would compete with the setpoint loop. Spawned children
        # inherit the environment; users may still override these variables.
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx, initializer=_worker_init)
        # One ping per worker at once makes the executor spawn all of them now.
        pings = [pool.submit(_ping) for _ in range(self.workers)]
        for f in pings:
            f.result(timeout=timeout_s)
        return pool

    def close(self) -> None:
        """Stop the dispatcher and the workers. Jobs still waiting or running are
        answered (``busy``: the daemon is shutting down), never dropped. Safe twice."""
        with self._cond:
            if self._stop:
                return
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._cond:
            outstanding = sorted(self._heap) + self._running
            self._heap, self._running = [], []
        pool, self._pool = self._pool, None
        if pool is not None:
            _terminate(pool)
        for job in outstanding:
            self._deliver(job, error_solution(job.task_id, "busy", "the daemon is shutting down; not planned"))

    def __enter__(self) -> "PlannerPool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_defaults(self, defaults: TaskDefaults | None) -> None:
        self.defaults = defaults

    # --------------------------------------------------------------- submit

    def submit(
        self,
        payload: bytes | str | Mapping[str, Any],
        *,
        budget_ms: float,
        callback: Callable[[dict[str, Any]], None],
        priority: int = PRIORITY_QUERY,
        received_ns: int | None = None,
        task_id: str | None = None,
    ) -> None:
        """Queue a planning job; ``callback(solution_dict)`` is called exactly once."""
        job = _Job(priority, next(self._seq), payload, float(budget_ms), received_ns, task_id, callback)
        with self._cond:
            if self._stop:
                stopped = True
            else:
                stopped = False
                heapq.heappush(self._heap, job)
                self._cond.notify_all()
        if stopped:
            callback(error_solution(task_id, "busy", "the daemon is shutting down; not planned"))

    @property
    def backlog(self) -> int:
        """Jobs waiting or running."""
        with self._cond:
            return len(self._heap) + len(self._running)

    @property
    def last_answer_s(self) -> float:
        """``time.monotonic()`` of the last answer from a worker, in [s]."""
        return self._last_answer

    # ----------------------------------------------------------- dispatcher

    def _guard(self, job: _Job) -> float:
        return job.started + self.guard_factor * job.budget_ms / 1000.0 + self.guard_s

    def _run(self) -> None:
        while True:
            finished: list[tuple[_Job, dict[str, Any]]] = []
            overrun: _Job | None = None
            with self._cond:
                if self._stop:
                    break
                now = time.monotonic()
                # Collect finished jobs and detect overruns.
                still = []
                for job in self._running:
                    fut = job.future
                    assert fut is not None
                    if fut.done():
                        finished.append((job, self._result(job)))
                    elif now > self._guard(job) and overrun is None:
                        overrun = job
                    else:
                        still.append(job)
                self._running = still
                if self._ping is not None and self._ping.done():
                    self._ping = None
                    self._beat()
                # Hand waiting jobs to free workers (one in flight per worker).
                if overrun is None and self._pool is not None:
                    while self._heap and len(self._running) < self.workers:
                        job = heapq.heappop(self._heap)
                        try:
                            job.future = self._pool.submit(self._job_fn, job.payload, self.defaults, job.received_ns)
                        except Exception as exc:  # broken pool: rebuilt below
                            finished.append((job, error_solution(job.task_id, "internal", f"planner pool failed: {exc}")))
                            continue
                        job.started = time.monotonic()
                        job.future.add_done_callback(self._wake)
                        self._running.append(job)
                    if not self._running and not self._heap and self._ping is None and now - self._last_answer > self.ping_s:
                        try:
                            self._ping = self._pool.submit(_ping)
                            self._ping.add_done_callback(self._wake)
                        except Exception:
                            self._ping = None
                if not finished and overrun is None:
                    timeout = self.ping_s
                    if self._running:
                        timeout = min(timeout, max(0.001, min(self._guard(j) for j in self._running) - now))
                    self._cond.wait(timeout)
                    continue
            for job, solution in finished:
                self._deliver(job, solution)
            if overrun is not None:
                self._handle_overrun(overrun)

    def _wake(self, _fut: Future) -> None:
        with self._cond:
            self._cond.notify_all()

    def _beat(self) -> None:
        self._last_answer = time.monotonic()
        if self.on_beat is not None:
            try:
                self.on_beat()
            except Exception:  # pragma: no cover - a broken beat must not stop planning
                log.exception("planner heartbeat callback failed")

    def _result(self, job: _Job) -> dict[str, Any]:
        fut = job.future
        assert fut is not None
        exc = fut.exception()
        if exc is None:
            self.completed += 1
            self._beat()
            return fut.result()
        log.error("planner worker failed on task %r: %r", job.task_id, exc)
        return error_solution(job.task_id, "internal", f"planner worker failed: {type(exc).__name__}: {exc}")

    def _deliver(self, job: _Job, solution: dict[str, Any]) -> None:
        try:
            job.callback(solution)
        except Exception:
            log.exception("solution callback failed for task %r", job.task_id)

    def _handle_overrun(self, job: _Job) -> None:
        self.overruns += 1
        limit = self.guard_factor * job.budget_ms / 1000.0 + self.guard_s
        log.error("planner exceeded its budget on task %r (%.0f ms budget, killed after %.2f s); restarting workers", job.task_id, job.budget_ms, limit)
        self._deliver(job, error_solution(job.task_id, "internal", f"planner overran its budget of {job.budget_ms:g} ms (stopped after {limit:.2f} s)"))
        with self._cond:
            others, self._running = self._running, []
            old, self._pool = self._pool, None
            self._ping = None
        if old is not None:
            _terminate(old)
        try:
            pool = self._new_pool(30.0)
        except Exception as exc:  # pragma: no cover - cannot spawn at all
            log.critical("cannot restart planner workers: %s", exc)
            pool = None
        self.restarts += 1
        with self._cond:
            self._pool = pool
            # Jobs that shared the killed pool are re-run once, then failed.
            for other in others:
                if other is job:
                    continue
                if other.retried:
                    self._deliver(other, error_solution(other.task_id, "internal", "planner workers were restarted twice during this task"))
                else:
                    other.retried = True
                    other.future = None
                    heapq.heappush(self._heap, other)
            self._cond.notify_all()


def _terminate(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor cannot cancel a running call: terminate its processes.
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        try:
            proc.terminate()
        except Exception:
            pass
    try:
        pool.shutdown(wait=False, cancel_futures=True)
    except Exception:
        pass
    for proc in procs:
        try:
            proc.join(timeout=1.0)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=1.0)
        except Exception:
            pass
