"""Planning off the setpoint clock: spawned planner worker processes.

The optimiser is CPU-bound Python/NumPy/SciPy; run in a thread beside a 1 kHz
setpoint loop it would hold the GIL for milliseconds. So planning runs in
worker processes started with the ``spawn`` method (never fork: the daemon
has Zenoh threads), the first ones created and warmed up *before* the Zenoh
session is opened.

Each worker is its own :class:`multiprocessing.Process` with its own pipe,
one job in flight at most, so the pool always knows which job a worker holds.
:class:`PlannerPool` adds:

- a priority queue in front of the workers (execution tasks, and above all
  replace re-plans with a hand-over deadline, go before plan queries);
- healing: a worker that dies (kill -9, OOM killer, a crash in a native
  library) is seen at once through its process sentinel; the job it held is
  answered ``internal`` (once) and a new worker is spawned in its place
  (:attr:`PlannerPool.restarts` counts every replacement);
- a budget-overrun guard: a job whose worker has used more than
  ``guard_factor * budget + guard_s`` of CPU time on it (or, where the CPU
  time cannot be read or the worker hangs without using any, that long times
  :data:`~tjd.daemon.pool_timing.HANG_FACTOR` of wall time) gets an
  ``internal`` rejected Solution, and that worker is killed and replaced, so
  that a runaway solve cannot wedge the daemon; the other workers keep
  their jobs. CPU time, not wall time: on a starved machine a planner keeps
  its wall-clock budget by answering early, and must not be shot for the
  machine's slowness;
- a build watchdog: a worker that builds solvers between jobs (it says
  ``building`` with the estimated build time, tjd.daemon.worker_main) gets no
  job meanwhile; one still building after ``max(build_timeout_s,``
  :data:`~tjd.daemon.pool_timing.BUILD_TIMEOUT_FACTOR` ``x`` its estimate) of
  wall time is killed and replaced (:attr:`PlannerPool.build_timeouts`);
- a heartbeat (``on_beat``) whenever a worker answers, with idle pings, and
  while a worker builds within its limit, for the systemd watchdog;
- :meth:`PlannerPool.expected_wait_ms`, the queue wait a new job can expect
  (builds counted by their estimated time left), and
  :meth:`PlannerPool.wait_refusal`, for admission.

The time arithmetic (guards, build limits, the expected wait) is
:mod:`tjd.daemon.pool_timing`; ending and replacing workers, :mod:`tjd.daemon.pool_healing`.

Every job is answered with one :class:`~tjd.core.solution.Solution`: a worker
sends it as its wire dict, turned into a Solution here, once, as it arrives;
the pool's own answers (``internal``, ``busy``) are Solutions from the start.
Callbacks run on the pool's dispatcher thread; they must be quick.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_ready
from typing import Any

from ..core.solution import Solution
from ..core.task import TaskDefaults
from ..errors import ErrorCode, InputError
from .pool_healing import PoolHealing
from .pool_timing import BUILD_TIMEOUT_S, Build, Guards, expected_wait_ms
from .support import error_solution
from .worker_handle import WorkerHandle
from .worker_main import BuildNotice, plan_job

__all__ = ["PRIORITY_QUERY", "PRIORITY_REPLACE", "PRIORITY_TASK", "PlannerPool"]

log = logging.getLogger(__name__)

PRIORITY_REPLACE = 0
PRIORITY_TASK = 1
PRIORITY_QUERY = 2

#: How often a running job's CPU time is read [s].
GUARD_POLL_S = 0.25
#: The answer to a job still waiting or running when the pool closes.
_NOT_PLANNED = "the daemon is shutting down; not planned"


# --------------------------------------------------------------------------- #


@dataclass(order=True)
class _Job:
    priority: int
    seq: int
    payload: Any = field(compare=False)
    budget_ms: float = field(compare=False)
    task_id: str | None = field(compare=False)
    callback: Callable[[Solution], None] = field(compare=False)
    started: float = field(default=0.0, compare=False)
    started_cpu_s: float | None = field(default=None, compare=False)  # the worker's, at hand-over


class PlannerPool(PoolHealing):
    """Planner worker processes with priorities, healing and a budget-overrun guard.

    ``workers`` processes; ``defaults`` the TaskDefaults passed to every job
    (replace with :meth:`set_defaults`, e.g. on SIGHUP). A job overruns when it
    has run longer than ``guard_factor * budget_ms + guard_s`` (budget in
    [ms], guard in [s]); a build when longer than ``max(build_timeout_s,``
    ``BUILD_TIMEOUT_FACTOR x`` its estimate) [s] (``planner.build_timeout_s``,
    :meth:`set_build_timeout`). ``on_beat()`` is called whenever a worker
    answers, and while one builds within its limit.
    ``job`` is the function the workers run (``plan_job``; tests may inject another
    picklable one with the same signature, returning a wire Solution dict).
    """

    def __init__(
        self,
        workers: int,
        defaults: TaskDefaults | None,
        *,
        guard_factor: float = 2.0,
        guard_s: float = 1.0,
        ping_s: float = 1.0,
        build_timeout_s: float = BUILD_TIMEOUT_S,
        on_beat: Callable[[], None] | None = None,
        job: Callable[[Any, TaskDefaults | None], dict[str, Any]] = plan_job,
    ) -> None:
        if workers < 1:
            raise InputError(ErrorCode.INVALID_VALUE, f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.defaults = defaults
        self.guards = Guards(guard_factor, guard_s, build_timeout_s)
        self.ping_s = ping_s
        self.on_beat = on_beat
        self._job_fn = job
        self._ctx = multiprocessing.get_context("spawn")
        self._slots: list[WorkerHandle | None] = [None] * workers
        self._respawn_at: list[float] = [0.0] * workers
        self._heap: list[_Job] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        os.set_blocking(self._wake_r, False)
        self._last_answer = time.monotonic()
        self.restarts = 0
        self.overruns = 0
        self.build_timeouts = 0

    # ------------------------------------------------------------ lifecycle

    def start(self, timeout_s: float = 60.0) -> None:
        """Spawn and warm up all workers (blocking), then start the dispatcher."""
        for i in range(self.workers):
            self._slots[i] = self._spawn()
        deadline = time.monotonic() + timeout_s
        for w in self._slots:
            assert w is not None
            if not w.conn.poll(max(0.0, deadline - time.monotonic())):
                raise RuntimeError(f"planner worker did not start within {timeout_s:g} s")
            kind, pid = w.conn.recv()
            w.ready, w.pid = kind == "ready", pid
        self._thread = threading.Thread(target=self._run, name="tjd-planner-dispatch", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the dispatcher and the workers. Jobs still waiting or running are
        answered (``busy``: the daemon is shutting down), never dropped. Safe twice."""
        with self._cond:
            if self._stop:
                return
            self._stop = True
            self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._cond:
            outstanding = sorted(self._heap)
            self._heap = []
            workers, self._slots = [w for w in self._slots if w is not None], [None] * self.workers
        outstanding += [w.job for w in workers if w.job is not None]
        for w in workers:
            w.job = None
            w.stop(graceful=True)
        with self._cond:
            fds, self._wake_r, self._wake_w = (self._wake_r, self._wake_w), -1, -1
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass
        for job in outstanding:
            self._deliver(job, error_solution(job.task_id, ErrorCode.BUSY, _NOT_PLANNED))

    def __enter__(self) -> PlannerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_defaults(self, defaults: TaskDefaults | None) -> None:
        self.defaults = defaults

    def set_build_timeout(self, build_timeout_s: float) -> None:
        """A new ``planner.build_timeout_s`` [s] (SIGHUP), for builds running now too."""
        self.guards = dataclasses.replace(self.guards, build_timeout_s=build_timeout_s)

    # --------------------------------------------------------------- submit

    def submit(
        self,
        payload: bytes | str | Mapping[str, Any],
        *,
        budget_ms: float,
        callback: Callable[[Solution], None],
        priority: int = PRIORITY_QUERY,
        task_id: str | None = None,
    ) -> None:
        """Queue a planning job; ``callback(solution)`` is called exactly once."""
        job = _Job(priority, next(self._seq), payload, float(budget_ms), task_id, callback)
        with self._cond:
            stopped = self._stop
            if not stopped:
                heapq.heappush(self._heap, job)
                self._wake()  # under the lock: close() cannot have closed the pipe
        if stopped:
            callback(error_solution(task_id, ErrorCode.BUSY, _NOT_PLANNED))

    @property
    def worker_pids(self) -> list[int]:
        """Pids of the worker processes alive now (ready or starting)."""
        with self._cond:
            return [w.proc.pid for w in self._slots if w is not None and w.proc.pid is not None]

    @property
    def building(self) -> int:
        """How many workers are building solvers now (no job for them meanwhile)."""
        with self._cond:
            return sum(1 for w in self._slots if w is not None and w.build is not None)

    def expected_wait_ms(self, priority: int) -> float:
        """Queue wait [ms] a job submitted now at ``priority`` can expect.

        Every job ahead of it (running: its budget left; waiting at the same or
        a higher priority: its whole budget) is assumed to use its budget, the
        upper bound the planner keeps, and every build its estimate (what is
        left of it), shared out over the workers (:func:`.pool_timing.expected_wait_ms`).
        """
        with self._cond:
            workers = [w for w in self._slots if w is not None]
            jobs = [w.job for w in workers if w.job is not None]
            builds = [w.build for w in workers if w.build is not None]
            busy = sum(1 for w in workers if w.job is not None or w.build is not None)
            idle = self.workers - busy
            ahead = [j.budget_ms for j in self._heap if j.priority <= priority]
        return expected_wait_ms(self.workers, jobs, builds, ahead, idle, time.monotonic())

    def wait_refusal(self, priority: int, budget_ms: float, max_wait_ms: float) -> str | None:
        """Admission: why a job would wait too long (answered ``busy``), None when it may be queued.

        Too long: the expected queue wait plus the job's own budget exceed
        ``max_wait_ms`` (``planner.max_wait_ms``).
        """
        wait_ms = self.expected_wait_ms(priority)
        if wait_ms + budget_ms <= max_wait_ms:
            return None
        building = self.building
        builds = f" ({building} of {self.workers} workers building solvers)" if building else ""
        return (
            f"expected queue wait {wait_ms:.0f} ms{builds} + budget {budget_ms:g} ms exceeds "
            f"planner.max_wait_ms {max_wait_ms:g}; try again later"
        )

    # ----------------------------------------------------------- dispatcher

    def _wake(self) -> None:
        if self._wake_w < 0:
            return
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass  # already awake (pipe full) or closed

    def _run(self) -> None:
        while True:
            with self._cond:
                if self._stop:
                    return
                self._dispatch()
                workers = [w for w in self._slots if w is not None]
                timeout = self._next_timeout(workers)
                wake_r = self._wake_r
            objs: list[Any] = [wake_r]
            for w in workers:
                objs += [w.conn, w.proc.sentinel]
            try:
                ready = wait_ready(objs, timeout)
            except (
                OSError,
                ValueError,
            ):  # a descriptor closed under us (close()): next loop decides
                ready = []
            if wake_r in ready:
                try:
                    os.read(wake_r, 4096)
                except OSError:
                    pass
            for w in workers:
                if w.conn in ready:
                    self._receive(w)
            for w in workers:
                if w.proc.sentinel in ready:  # the process has ended
                    self._died(w)
            self._check_overruns()
            self._check_builds()
            self._respawn_due()

    def _next_timeout(self, workers: list[WorkerHandle]) -> float:
        now = time.monotonic()
        timeout = self.ping_s
        for w in workers:
            if w.job is not None:  # CPU time is polled: at least every GUARD_POLL_S
                timeout = min(timeout, GUARD_POLL_S, self.guards.job_hung_at(w.job) - now)
            if w.build is not None:
                timeout = min(timeout, self.guards.build_ends_at(w.build) - now)
        for i, w in enumerate(self._slots):
            if w is None:
                timeout = min(timeout, self._respawn_at[i] - now)
        return max(0.001, timeout)

    def _dispatch(self) -> None:
        """Under the lock: hand waiting jobs to idle ready workers; ping when idle too long."""
        idle = [w for w in self._slots if w is not None and w.available]
        while self._heap and idle:
            w = idle.pop(0)
            job = heapq.heappop(self._heap)
            job.started = time.monotonic()
            job.started_cpu_s = w.cpu_seconds()
            w.job = job
            try:
                w.conn.send(("job", job.payload, self.defaults))
            except Exception as exc:  # a dead pipe: the sentinel answers the job as a death
                log.warning("cannot hand task %r to planner worker %s: %s", job.task_id, w.pid, exc)
        busy = any(w is not None and w.ready and not w.available for w in self._slots)
        if (
            idle
            and not self._heap
            and not busy
            and time.monotonic() - self._last_answer > self.ping_s
        ):
            w = idle[0]
            try:
                w.conn.send(("ping",))
                w.pinged = True
            except Exception:
                pass

    def _receive(self, w: WorkerHandle) -> None:
        try:
            kind, value = w.conn.recv()
        except (EOFError, OSError):
            return  # it died: the sentinel reports it
        except Exception as exc:  # an unreadable answer
            kind, value = "error", f"unreadable answer from the worker: {type(exc).__name__}: {exc}"
        if kind == "ready":
            w.ready, w.pid = True, value
            log.info(
                "planner worker %s ready, %.0f ms after it was started",
                value,
                1000 * (time.monotonic() - w.spawned_s),
            )
            self._beat()
            return
        if kind in ("pong", "building", "built"):
            with self._cond:
                if kind == "pong":
                    w.pinged = False
                else:  # no job for it while it builds solvers (tjd.daemon.worker_main)
                    w.build = _build(value) if kind == "building" else None
            self._beat()
            return
        with self._cond:
            job, w.job = w.job, None
        if job is None:
            return
        self._beat()
        if kind == "ok":
            try:
                answer = Solution.from_dict(value)  # the one conversion, at the process edge
            except Exception as exc:
                kind, value = (
                    "error",
                    f"unreadable answer from the worker: {type(exc).__name__}: {exc}",
                )
            else:
                self._deliver(job, answer)
                return
        log.error("planner worker failed on task %r: %s", job.task_id, value)
        self._deliver(
            job, error_solution(job.task_id, ErrorCode.INTERNAL, f"planner worker failed: {value}")
        )

    def _beat(self) -> None:
        self._last_answer = time.monotonic()
        self._alive()


def _build(notice: Any) -> Build:
    """A worker's ``building`` notice (:class:`BuildNotice`) as the pool keeps it."""
    if isinstance(notice, BuildNotice):
        return Build(time.monotonic(), notice.estimate_s, notice.shapes)
    return Build(time.monotonic(), 0.0, "an unknown shape")  # a worker of another version
