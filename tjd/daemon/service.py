"""The tjd daemon: Zenoh intake, planning in workers, fixed-rate setpoints.

Threads (one process, plus spawned planner workers):

- Zenoh callback threads: only enqueue (tasks) or hand over (plan queries);
  never plan, never undeclare anything;
- ``tjd-setpoint``: the absolute-deadline setpoint loop (stream.py over
  schedule.py) reading the execution timeline (executor.py), SCHED_FIFO when
  allowed (realtime.py); it hands each encoded setpoint to the spawned
  publisher process (publisher.py), which puts it at its deadline, or puts
  it itself (``stream.publisher: thread``); ``tjd-stream-monitor`` logs
  congested links and a late stream;
- ``tjd-intake``: decodes and validates tasks from ``<prefix>/task`` in
  arrival order, computes replace hand-overs, submits planning jobs;
- ``tjd-commit``: commits planned tasks to the timeline in arrival order and
  publishes one Solution per task;
- ``tjd-planner-dispatch`` (workers.py): feeds the worker processes;
- ``tjd-status``: Status at 1 Hz and on every state change;
- ``tjd-health``: systemd watchdog pings while the loops beat.

Shutdown order (SIGTERM/SIGINT): intake entities undeclared, loops stopped
(the setpoint loop finishes its current sample), workers stopped (plan queries
in flight answered ``busy``), every task received but not answered gets a
``busy`` Solution, final Status, publishers and the liveliness token
undeclared, session closed, recording closed last.
"""

from __future__ import annotations

import collections
import gc
import logging
import signal
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config.loader import Config, load_config
from ..core.task import BoundaryState, Task
from ..endpoints import open_failure_text
from ..errors import ConfigError, InputError, TjdError
from .executor import Executor, HandOver
from .health import LateWindow, StreamHealth
from .intake import Refused
from .realtime import RealtimeMode
from .schedule import LatenessStats, SystemClock, Ticker
from .stream import Streamer, StreamHooks, publisher_plan, tune_zenoh_config
from .support import (
    _env_seconds,
    _make_gate,
    _make_notifier,
    _quiet,
    _task_id_of,
    _try_decode,
    decode_task,
    dumps,
    tjd_version,
)
from .workers import PRIORITY_REPLACE, PRIORITY_TASK, PlannerPool, error_solution
from .zenoh_in import ZenohIntake

__all__ = ["Daemon", "decode_task", "dumps", "tjd_version"]

log = logging.getLogger("tjd.daemon")

#: Time kept free between the end of a replace re-plan and its hand-over [ms]:
#: result transfer from the worker and the commit.
REPLACE_MARGIN_MS = 5.0
#: Smallest budget worth trying for a replace re-plan [ms].
REPLACE_MIN_BUDGET_MS = 2.0
#: Topics whose recording losses Status reports (tjd.recording.TOPICS).
_RECORDED_TOPICS = ("/tjd/task", "/tjd/solution", "/tjd/setpoint", "/tjd/status", "/tjd/rejected")


@dataclass
class _Pending:
    """A task accepted from ``<prefix>/task``, waiting for its plan to be committed."""

    task: Task
    received_ns: int
    hand_over: HandOver | None = None  # replace mode
    as_planned: Task | None = None
    result: dict[str, Any] | None = None
    done: threading.Event = field(default_factory=threading.Event)


class Daemon(ZenohIntake):
    """One running tjd daemon. Use :meth:`run` (blocking, handles signals) or
    :meth:`start` / :meth:`stop` (tests, embedding). A context manager."""

    def __init__(
        self,
        config: Config,
        *,
        config_path: str | Path | None = None,
        overrides: Sequence[str] = (),
    ) -> None:
        self.config = config
        self.config_path = config_path
        self.overrides = list(overrides)
        self.prefix = config.prefix
        self.defaults = config.task_defaults()
        s = config.stream
        self.period_ns = s.period_ns
        self.stats = LatenessStats(self.period_ns)
        self.late_window = LateWindow(s.max_late_fraction)
        self._late_cause: str | None = None
        self._stop = threading.Event()
        self._stopped = False
        self._started = False
        self._lock = threading.Lock()  # counters + admission
        self._cond = threading.Condition(self._lock)
        self.tasks_received = 0
        self.tasks_rejected = 0
        self.queries_received = 0
        self.streamer: Streamer | None = None
        self._inflight = 0  # tasks admitted, not yet committed or rejected
        self._queries_inflight = 0
        self._intake: collections.deque[tuple[bytes | Refused, int, bool]] = collections.deque()
        self._pending: collections.deque[_Pending] = collections.deque()
        self._status_event = threading.Event()
        self._threads: list[threading.Thread] = []
        self.executor: Executor | None = None
        self.pool: PlannerPool | None = None
        self.recorder: Any = None
        self.recording_error: str | None = None
        self.session: Any = None
        self._entities: dict[str, Any] = {}
        # Liveness of the setpoint loop and the planner workers, for WATCHDOG=1.
        self.gate = _make_gate()
        self._beat_every = max(1, int(1e9 / self.period_ns) // 50)
        now_s = time.monotonic()
        self.gate.register("setpoint", now_s)
        self.gate.register("planner", now_s)
        self._ready = threading.Event()
        # Fault injection for the watchdog test (tests/integration/test_systemd_notify.py):
        # with TJD_FAULT_STALL_S set, SIGUSR1 stalls the setpoint loop that long.
        self._fault_stall_s = _env_seconds("TJD_FAULT_STALL_S")
        self._stall_requested = threading.Event()
        self._reload_requested = threading.Event()
        self.notifier = _make_notifier()

    # ================================================================ lifecycle

    def start(self) -> None:
        """Start workers, recorder, Zenoh entities and threads; returns once serving."""
        import zenoh

        if self._started:
            return
        self._started = True
        cfg = self.config
        # Workers first: spawned before any Zenoh thread exists.
        self.pool = PlannerPool(cfg.planner.workers, self.defaults, on_beat=self._planner_beat)
        self.pool.start()
        # Zenoh before the recorder: a daemon that cannot open its endpoints leaves no recording.
        self.session = self._open_session()
        if self.session is None:
            return  # stop requested while waiting for a router
        self._open_recorder()
        enc = zenoh.Encoding.APPLICATION_JSON
        p = self.prefix
        self._entities["solution"] = self.session.declare_publisher(
            f"{p}/solution", encoding=enc, congestion_control=zenoh.CongestionControl.BLOCK
        )
        # DROP: a subscriber that does not read loses its own setpoints (and
        # Status, sent again within a second) instead of stalling the stream.
        self._entities["setpoint"] = self.session.declare_publisher(
            f"{p}/setpoint",
            encoding=enc,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self._entities["status"] = self.session.declare_publisher(
            f"{p}/status", encoding=enc, congestion_control=zenoh.CongestionControl.DROP
        )
        self._encoding = enc

        # The setpoint loop owns the schedule; the executor shares its grid.
        clock = SystemClock(wake=self._stop)
        self._ticker = Ticker(self.period_ns, clock)
        self.executor = Executor(
            self.period_ns,
            self._ticker.start_real_ns,
            idle=cfg.stream.idle,
            start_tolerance=cfg.stream.start_tolerance,
            initial_position=cfg.stream.initial_position,
        )
        # Before the loops start: a full collection of everything imported so far (NumPy, SciPy, Zenoh)
        # takes ~15 ms: far more than a period. Import what tasks need, then
        # freeze it all out of the collector.
        from ..core import planner, solution  # noqa: F401

        gc.collect()
        gc.freeze()
        self._start_stream()
        for name, target in (
            ("tjd-intake", self._intake_loop),
            ("tjd-commit", self._commit_loop),
            ("tjd-status", self._status_loop),
            ("tjd-health", self._health_loop),
        ):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        # Intake last: everything it feeds exists now.
        self._entities["task"] = self.session.declare_subscriber(f"{p}/task", self._on_task)
        self._entities["plan"] = self.session.declare_queryable(f"{p}/plan", self._on_query)
        # The token last: a client that sees <prefix>/alive finds the
        # queryable and subscriber declared (declarations travel in order).
        self._entities["alive"] = self.session.liveliness().declare_token(f"{p}/alive")
        self._ready.set()
        self.notifier.ready(status=self._status_line())
        log.info(
            "tjd %s serving %s (zenoh %s, listen %s, connect %s) at %.6g Hz, %d planner worker(s), recording %s",
            tjd_version(),
            p,
            cfg.zenoh.mode,
            list(cfg.zenoh.listen),
            list(cfg.zenoh.connect),
            1e9 / self.period_ns,
            cfg.planner.workers,
            self._recording_file() or "off",
        )
        self._status_event.set()

    def _open_session(self) -> Any:
        """Open the Zenoh session. A ``client`` waits for its router (retrying
        every second until it answers or a stop is requested: returns None);
        every other failure (port in use, bad endpoint) raises TjdError."""
        import zenoh

        z = self.config.zenoh
        waited = 0
        while True:
            try:
                conf = z.to_zenoh()
                tune_zenoh_config(conf, self.period_ns)
                return zenoh.open(conf)
            except ConfigError:
                raise
            except Exception as exc:  # zenoh.ZError
                if z.mode != "client" or "connect" not in str(exc).lower():
                    raise TjdError(
                        f"cannot open the Zenoh session (mode {z.mode}, listen {list(z.listen)}, connect {list(z.connect)}): {open_failure_text(exc)}"
                    ) from exc
                if waited % 10 == 0:
                    log.warning(
                        "no Zenoh router reachable at %s yet; retrying every second",
                        list(z.connect),
                    )
                waited += 1
                self.notifier.status(f"waiting for a Zenoh router at {', '.join(z.connect)}")
            if self._stop.wait(1.0):
                return None

    def _open_recorder(self) -> None:
        rc = self.config.recording
        if not rc.enabled:
            return
        try:
            from ..recording.writer import Recorder

            self.recorder = Recorder(
                rc.dir,
                rotate_bytes=rc.rotate_bytes,
                rotate_seconds=rc.rotate_seconds,
                max_total_bytes=rc.max_total_bytes,
                flush_seconds=rc.flush_seconds,
                setpoint_every=rc.setpoint_every,
                queue_max=rc.queue_max,
                metadata={"config": dumps(self.config.to_dict()), "robot": self.config.robot},
            )
        except Exception as exc:  # recording must never stop the daemon
            self.recording_error = f"{type(exc).__name__}: {exc}"
            log.error("recording disabled: %s", self.recording_error)
            self.recorder = None

    def stop(self) -> None:
        """Clean shutdown (idempotent); the order matters, see the module docstring."""
        if self._stopped:
            return
        self._stopped = True
        self.notifier.stopping()
        log.info("stopping")
        # 1. stop intake
        for name in ("task", "plan"):
            ent = self._entities.pop(name, None)
            if ent is not None:
                _quiet(ent.undeclare)
        # 2. stop the loops (the setpoint loop finishes the sample it is on)
        self._stop.set()
        self._status_event.set()
        with self._cond:
            self._cond.notify_all()
        for th in self._threads:
            th.join(timeout=1.0)
        if self.streamer is not None:
            self.streamer.join(1.0)
        # 3. workers: plan queries still in flight are answered (session still open)
        if self.pool is not None:
            _quiet(self.pool.close)
        # 4. every task received but not answered yet gets its one Solution
        _quiet(self._answer_unfinished)
        # final status while the publisher still exists
        _quiet(self._publish_status)
        # 5. Zenoh entities, then the session
        for name in ("setpoint", "solution", "status", "alive"):
            ent = self._entities.pop(name, None)
            if ent is not None:
                _quiet(ent.undeclare)
        if self.session is not None:
            _quiet(self.session.close)
            self.session = None
        # 6. recording last: it holds everything published above
        if self.recorder is not None:
            _quiet(self.recorder.close)
        _quiet(self.notifier.close)
        log.info("stopped")

    def _answer_unfinished(self) -> None:
        """On shutdown: a ``busy`` Solution for every received task not yet answered."""
        with self._cond:
            intake, self._intake = list(self._intake), collections.deque()
            pending, self._pending = list(self._pending), collections.deque()
        msg = "the daemon is shutting down; the task was not executed"
        for payload, received_ns, admitted in intake:
            decoded = _try_decode(payload) if isinstance(payload, bytes) else None
            sol = error_solution(_task_id_of(decoded), "busy", msg)
            self._record_task(decoded, payload, sol, received_ns)
            self._finish(sol, None, received_ns, admitted=admitted)
        for pend in pending:
            self._finish(
                error_solution(pend.task.id, "busy", msg), pend, pend.received_ns, admitted=True
            )
        if intake or pending:
            log.info(
                "answered %d unfinished task(s) with busy on shutdown", len(intake) + len(pending)
            )

    def __enter__(self) -> Daemon:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def request_stop(self) -> None:
        """Ask :meth:`run` to shut down (signal-safe)."""
        self._stop.set()

    def request_reload(self) -> None:
        """Ask :meth:`run` to reload the config (signal-safe)."""
        self._reload_requested.set()
        self._stop_wake()

    def _stop_wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def run(self) -> int:
        """Serve until SIGTERM/SIGINT; SIGHUP reloads. Returns the exit code (0)."""
        signal.signal(signal.SIGTERM, lambda *_: self.request_stop())
        signal.signal(signal.SIGINT, lambda *_: self.request_stop())
        if hasattr(signal, "SIGHUP"):
            signal.signal(signal.SIGHUP, lambda *_: self._reload_requested.set())
        if self._fault_stall_s > 0 and hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, lambda *_: self._stall_requested.set())
        try:
            self.start()
            while not self._stop.is_set():
                self._stop.wait(0.1)
                if self._reload_requested.is_set():
                    self._reload_requested.clear()
                    self.reload()
        finally:
            self.stop()
        return 0

    # ================================================================= reload

    def reload(self) -> bool:
        """Re-read the config; apply what can change live. Returns False if rejected."""
        self.notifier.reloading()
        try:
            new = load_config(self.config_path, self.overrides)
        except ConfigError as exc:
            log.error("SIGHUP: new config rejected, keeping the old one: %s", exc)
            self.notifier.ready(status=self._status_line())
            return False
        restart = self.config.restart_changes(new)
        if restart:
            log.warning(
                "SIGHUP: these changes need a restart and are NOT applied: %s", ", ".join(restart)
            )
        old = self.config
        self.config = old.with_live(new)
        self.defaults = self.config.task_defaults()
        if self.pool is not None:
            self.pool.set_defaults(self.defaults)
        if self.config.log.level != old.log.level:
            try:
                from .logsetup import configure_logging

                configure_logging(self.config.log.level)
            except Exception as exc:
                log.error("SIGHUP: cannot apply log.level: %s", exc)
        if (
            self.recorder is not None
            and self.config.recording.setpoint_every != old.recording.setpoint_every
        ):
            _quiet(lambda: self.recorder.set_setpoint_every(self.config.recording.setpoint_every))
        if (
            self.recorder is not None
            and self.config.to_dict()["planner"] != old.to_dict()["planner"]
        ):
            # Replay reads each file's config for the task defaults: start a
            # new file whose metadata is the config tasks are now planned with
            # (only then: log.level or setpoint_every do not change a plan).
            _quiet(lambda: self.recorder.rotate({"config": dumps(self.config.to_dict())}))
        log.info("SIGHUP: configuration reloaded")
        self.notifier.ready(status=self._status_line())
        return True

    # ================================================================== intake

    def _intake_loop(self) -> None:
        while True:
            with self._cond:
                while not self._intake and not self._stop.is_set():
                    self._cond.wait(0.5)
                if self._stop.is_set():
                    return
                payload, received_ns, admitted = self._intake.popleft()
            try:
                self._handle_task(payload, received_ns, admitted)
            except Exception as exc:  # keep serving whatever happens
                log.exception("internal error handling a task")
                if admitted:
                    with self._cond:
                        self._inflight -= 1
                self._finish(
                    error_solution(None, "internal", f"{type(exc).__name__}: {exc}"),
                    None,
                    received_ns,
                )

    def _handle_task(self, payload: bytes | Refused, received_ns: int, admitted: bool) -> None:
        max_bytes = self.config.planner.max_payload_bytes
        if isinstance(payload, Refused):
            self._record_refused(payload, f"{self.prefix}/task", received_ns)
            self._finish(
                error_solution(None, payload.code.value, payload.message), None, received_ns
            )
            return
        if not admitted:
            # Busy beats every other verdict: the task is not validated (cheap under a flood).
            decoded = _try_decode(payload)
            qm = self.config.stream.queue_max
            busy = error_solution(
                _task_id_of(decoded),
                "busy",
                f"the queue is full ({qm} tasks waiting, stream.queue_max); try again later",
            )
            self._record_task(decoded, payload, busy, received_ns)
            self._finish(busy, None, received_ns)
            return
        decoded, task, rejected = decode_task(payload, self.defaults, max_bytes)
        if task is None:
            assert rejected is not None
            self._record_task(decoded, payload, rejected, received_ns)
            self._finish(rejected, None, received_ns, admitted=True)
            return
        if task.mode == "queue":
            self._record_task(decoded, payload, None, received_ns)
            err = self._precheck_queue(task)
            if err is not None:
                self._finish(
                    error_solution(task.id, err.code, err.message, err.path),
                    None,
                    received_ns,
                    admitted=True,
                )
                return
            pend = _Pending(task, received_ns)
            self._submit(pend, task, PRIORITY_TASK)
            return
        self._handle_replace(task, decoded, payload, received_ns)

    def _precheck_queue(self, task: Task) -> InputError | None:
        """Fast start_mismatch check; the exact one happens at commit.

        Where the robot will be depends on tasks still being planned: a task
        that starts at the pipeline's tail is right if they succeed, one that
        starts at the executor's end is right if they fail. Only a task that
        matches neither is rejected here; the rest are planned and checked
        against the outcome at commit.
        """
        assert self.executor is not None
        with self._cond:
            tail = self._pending[-1].as_planned if self._pending else None
        now_err = self.executor.check_start(task.joints, task.waypoints[0])
        if tail is None or now_err is None:
            return now_err
        from .executor import _mismatch

        tail_err = _mismatch(
            tail.joints,
            tail.waypoints[-1],
            task.joints,
            task.waypoints[0],
            self.executor.start_tolerance,
        )
        return tail_err

    def _submit(self, pend: _Pending, planned: Task, priority: int) -> None:
        refusal = self._wait_refusal(priority, planned.budget_ms)
        if refusal is not None:
            self._finish(
                error_solution(planned.id, "busy", refusal), None, pend.received_ns, admitted=True
            )
            return
        pend.as_planned = planned
        with self._cond:
            self._pending.append(pend)
            self._cond.notify_all()

        def done(solution: dict[str, Any]) -> None:
            pend.result = solution
            pend.done.set()
            with self._cond:
                self._cond.notify_all()

        assert self.pool is not None
        self.pool.submit(
            planned.to_dict(),
            budget_ms=planned.budget_ms,
            callback=done,
            priority=priority,
            received_ns=pend.received_ns,
            task_id=planned.id,
        )

    def _handle_replace(self, task: Task, decoded: Any, payload: bytes, received_ns: int) -> None:
        assert self.executor is not None
        # The hand-over state must come from the final timeline: wait until
        # every earlier task is committed (arrival order is the contract).
        with self._cond:
            while self._pending and not self._stop.is_set():
                self._cond.wait(0.05)
        if self._stop.is_set():
            self._record_task(decoded, payload, None, received_ns)
            self._finish(
                error_solution(
                    task.id, "busy", "the daemon is shutting down; the task was not executed"
                ),
                None,
                received_ns,
                admitted=True,
            )
            return
        now = time.time_ns()
        ho = self.executor.hand_over(now + int(self.config.stream.handover_s * 1e9))
        if ho.position is None:
            # Nothing known about the robot yet: the task's own first waypoint defines it.
            self._record_task(decoded, payload, None, received_ns)
            self._submit(_Pending(task, received_ns), task, PRIORITY_REPLACE)
            return
        if ho.joints is not None and tuple(task.joints) != tuple(ho.joints):
            self._record_task(decoded, payload, None, received_ns)
            self._finish(
                error_solution(
                    task.id,
                    "start_mismatch",
                    f"joints {list(task.joints)} differ from the executing joints {list(ho.joints)}",
                    "/joints",
                ),
                None,
                received_ns,
                admitted=True,
            )
            return
        if ho.position.shape[0] != task.n_joints:
            self._record_task(decoded, payload, None, received_ns)
            self._finish(
                error_solution(
                    task.id,
                    "start_mismatch",
                    f"task has {task.n_joints} joints, the robot has {ho.position.shape[0]}",
                    "/joints",
                ),
                None,
                received_ns,
                admitted=True,
            )
            return
        # A dedicated publisher takes samples lead_ns early: the commit must beat that.
        remaining_ms = (
            ho.stamp_ns - time.time_ns() - self.executor.lead_ns
        ) / 1e6 - REPLACE_MARGIN_MS
        budget = min(task.budget_ms, remaining_ms)
        waypoints = task.waypoints.copy()
        waypoints[0] = ho.position
        planned = task.with_changes(
            waypoints=waypoints,
            start=BoundaryState(
                np.asarray(ho.velocity, dtype=float).copy(),
                np.asarray(ho.acceleration, dtype=float).copy(),
            ),
            budget_ms=max(budget, REPLACE_MIN_BUDGET_MS),
        )
        # Replay must re-plan what was planned: record the as-planned task.
        if self.recorder is not None:
            self.recorder.record("/tjd/task", planned.to_dict(), log_time_ns=received_ns)
        if budget < REPLACE_MIN_BUDGET_MS:
            self._finish(
                error_solution(
                    task.id,
                    "busy",
                    f"only {remaining_ms:.1f} ms left before the hand-over (stream.handover_s {self.config.stream.handover_s:g} s); the current motion continues",
                ),
                None,
                received_ns,
                admitted=True,
            )
            return
        pend = _Pending(task, received_ns, hand_over=ho)
        self._submit(pend, planned, PRIORITY_REPLACE)

    # ================================================================== commit

    def _commit_loop(self) -> None:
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
                solution = error_solution(pend.task.id, "internal", f"{type(exc).__name__}: {exc}")
            with self._cond:
                self._pending.popleft()
                self._cond.notify_all()
            self._finish(solution, pend, pend.received_ns, admitted=True)

    def _commit(self, pend: _Pending) -> dict[str, Any]:
        from ..core.solution import Solution

        assert self.executor is not None and pend.result is not None
        result = pend.result
        if result.get("status") not in ("optimal", "feasible"):
            if pend.hand_over is not None and result.get("error"):
                err = dict(result["error"])
                err["message"] = (
                    f"{err.get('message', '')} (re-plan from the state at the hand-over; the current motion continues)"
                )
                result = {**result, "error": err}
            return result
        sol = Solution.from_dict(result)
        traj = sol.trajectory()
        task = pend.task
        try:
            if pend.hand_over is None:
                seg = self.executor.enqueue(
                    task.id, task.joints, traj, first_waypoint=task.waypoints[0]
                )
            else:
                seg, dropped = self.executor.replace(
                    task.id, task.joints, traj, pend.hand_over.k, version=pend.hand_over.version
                )
                if dropped:
                    log.info("task %r replaced queued task(s) %s", task.id, dropped)
        except InputError as exc:
            return sol.with_error("rejected", exc.to_dict()).to_dict()
        self._status_event.set()
        out = sol.with_start_stamp(seg.start_stamp_ns).to_dict()
        return out

    def _finish(
        self,
        solution: dict[str, Any],
        pend: _Pending | None,
        received_ns: int,
        *,
        admitted: bool = False,
    ) -> None:
        """Publish (and record) the one Solution of a task; update counters."""
        with self._cond:
            if admitted:
                self._inflight -= 1
            if solution.get("status") not in ("optimal", "feasible"):
                self.tasks_rejected += 1
            self._cond.notify_all()
        pub = self._entities.get("solution")
        if pub is not None:
            try:
                pub.put(dumps(solution))
            except Exception as exc:
                log.error("cannot publish a solution: %s", exc)
        if self.recorder is not None:
            self.recorder.record("/tjd/solution", solution, log_time_ns=time.time_ns())
        err = solution.get("error")
        if err:
            log.info(
                "task %r %s: %s %s %s",
                solution.get("task_id"),
                solution.get("status"),
                err.get("code"),
                err.get("path"),
                err.get("message"),
            )
        else:
            log.info(
                "task %r %s, duration %.4g s, start %s",
                solution.get("task_id"),
                solution.get("status"),
                solution.get("duration") or 0.0,
                solution.get("start_stamp_ns"),
            )
        self._status_event.set()

    # ================================================================ setpoints

    def _start_stream(self) -> None:
        """Start the setpoint thread (stream.py); ``stream.realtime: on`` without SCHED_FIFO raises ConfigError."""
        assert self.executor is not None
        fault = self._fault_stall if self._fault_stall_s > 0 else None
        hooks = StreamHooks(
            beat=lambda: self.gate.beat("setpoint"),
            state_changed=self._status_event.set,
            fault=fault,
        )
        cs = self.config.stream
        spec, lead_ns, why_not = publisher_plan(
            self.config, f"{self.prefix}/setpoint", self.period_ns, self._ticker.start_mono_ns
        )
        self.streamer = Streamer(
            self._ticker,
            self.executor,
            self.stats,
            self._entities["setpoint"],
            hooks,
            self._stop,
            recorder=self.recorder,
            mode=RealtimeMode(cs.realtime),
            priority=cs.realtime_priority,
            publisher_spec=spec,
            lead_ns=lead_ns,
        )
        self.streamer.fallback_reason = why_not
        self.streamer.start()
        where = (
            f"publisher process pid {self.streamer.link.pid}, fed {lead_ns / 1e6:g} ms ahead"
            if self.streamer.link
            else "the daemon's own thread"
        )
        log.info(
            "setpoint stream at %.6g Hz runs %s from %s",
            1e9 / self.period_ns,
            self.streamer.describe(),
            where,
        )

    def _fault_stall(self) -> None:
        if self._stall_requested.is_set():
            self._stall_requested.clear()
            time.sleep(self._fault_stall_s)

    @property
    def setpoints_published(self) -> int:
        return self.streamer.published if self.streamer is not None else 0

    # ================================================================== status

    def status(self) -> dict[str, Any]:
        """The current Status message."""
        snap = (
            self.executor.snapshot()
            if self.executor is not None
            else {"state": "idle", "active_task": None, "queued": 0, "tasks_completed": 0}
        )
        lat = self.stats.snapshot()
        health = self._stream_health(lat)
        with self._lock:
            pipeline = self._inflight
            received, rejected = self.tasks_received, self.tasks_rejected
        rec_err = self.recording_error
        if self.recorder is not None:
            try:
                rec_err = self.recorder.error or rec_err
            except Exception:
                pass
        return {
            "stamp_ns": time.time_ns(),
            "state": snap["state"],
            "active_task": snap["active_task"],
            "queued": int(snap["queued"]) + pipeline,
            "tasks_received": received,
            "tasks_rejected": rejected,
            "tasks_completed": snap["tasks_completed"],
            "setpoints_published": self.setpoints_published,
            "deadline_misses": lat["deadline_misses"],
            "max_lateness_us": lat["max_lateness_us"],
            **(self.streamer.status_fields() if self.streamer is not None else {}),
            "recording": self._recording_file(),
            "recording_error": rec_err,
            "version": tjd_version(),
            "queries_received": self.queries_received,
            "planner_restarts": self.pool.restarts if self.pool is not None else 0,
            **self._recording_loss(),
            "stream_late_fraction": round(health.late_fraction, 6),
            "stream_unhealthy": health.cause,
        }

    def _recording_file(self) -> str | None:
        if self.recorder is None:
            return None
        try:
            cur = self.recorder.current_file
            return None if cur is None else str(cur)
        except Exception:
            return None

    def _recording_loss(self) -> dict[str, Any]:
        """Status fields: messages not recorded (in all, per topic) and held for a writable file."""
        rec = self.recorder
        try:
            by_topic = rec.loss_by_topic if rec is not None else {}
            return {
                "recording_dropped": int(rec.dropped + rec.lost) if rec is not None else 0,
                "recording_lost": {t: by_topic.get(t, 0) for t in _RECORDED_TOPICS},
                "recording_backlog": int(rec.backlog) if rec is not None else 0,
            }
        except Exception:
            return {"recording_dropped": 0, "recording_lost": {}, "recording_backlog": 0}

    def _publish_status(self) -> dict[str, Any]:
        st = self.status()
        pub = self._entities.get("status")
        if pub is not None:
            pub.put(dumps(st))
        if self.recorder is not None:
            self.recorder.record("/tjd/status", st, log_time_ns=st["stamp_ns"])
        return st

    def _status_line(self) -> str:
        st = self.status()
        return (
            f"{st['state']} {st['active_task'] or '-'}; queued {st['queued']}; tasks {st['tasks_received']} "
            f"({st['tasks_rejected']} rejected); misses {st['deadline_misses']}, max lateness {st['max_lateness_us']:.0f} us"
        )

    def _status_loop(self) -> None:
        last_line = ""
        while not self._stop.is_set():
            self._status_event.wait(1.0)
            self._status_event.clear()
            if self._stop.is_set():
                return
            try:
                self._publish_status()
                line = self._status_line()
                if line != last_line and self.notifier.enabled:
                    self.notifier.status(line)
                    last_line = line
            except Exception:
                log.exception("cannot publish status")
            # At most ~20 status messages per second even under a task storm.
            self._stop.wait(0.05)

    # ================================================================== health

    def _planner_beat(self) -> None:
        self.gate.beat("planner")

    def _stream_health(self, lat: Mapping[str, Any] | None = None) -> StreamHealth:
        """Lateness over the last 5 s; logs when the stream turns unhealthy and when it recovers."""
        lat = self.stats.snapshot() if lat is None else lat
        health = self.late_window.update(
            time.monotonic(), int(lat["samples"]), int(lat["deadline_misses"])
        )
        cause = health.cause
        if (cause is None) != (self._late_cause is None):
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
        self._late_cause = cause
        return health

    def healthy(self) -> bool:
        """True while the setpoint loop and the planner workers are alive."""
        now = time.monotonic()
        sp_age = max(1.0, 20 * self._beat_every * self.period_ns / 1e9)
        # A worker may legitimately be busy for the longest budget (plus the overrun guard).
        planner_age = 2.0 * self.config.planner.max_budget_ms / 1000.0 + 3.0
        stale = set(self.gate.stale(now, sp_age)) & {"setpoint"}
        stale |= set(self.gate.stale(now, planner_age)) & {"planner"}
        if stale:
            log.debug("stale components: %s", sorted(stale))
        late = not self._stream_health().healthy
        return not stale and not late and not self._stop.is_set()

    def _health_loop(self) -> None:
        interval = self.notifier.watchdog_interval_s
        if interval is None:
            return
        was_healthy = True
        while not self._stop.wait(interval):
            ok = self.healthy()
            if ok:
                self.notifier.watchdog()
            elif was_healthy:  # once per episode, not every interval
                log.error(
                    "unhealthy (setpoint loop or planner workers stalled, or the stream late: %s): not pinging the watchdog",
                    self._late_cause or "on time",
                )
            was_healthy = ok
