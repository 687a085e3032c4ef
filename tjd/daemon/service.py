"""The tjd daemon: Zenoh intake, planning in workers, fixed-rate setpoints.

:class:`Daemon` is the arbiter: it starts the parts in order, serves signals
(queued by their handlers, dispatched here to ``handle_<name>``, as gunicorn's
arbiter does: :mod:`tjd.daemon.signals`), reloads the config on SIGHUP and
stops the parts in order. The parts:

- :mod:`~tjd.daemon.transport`: the Zenoh session and what it declares;
- :mod:`~tjd.daemon.zenoh_in`: Zenoh callback threads, which only enqueue
  (tasks) or hand over (plan queries); they never plan, never undeclare;
- :mod:`~tjd.daemon.pipeline`: ``tjd-intake`` (decodes and validates tasks in
  arrival order, computes replace hand-overs, submits planning jobs) and
  ``tjd-commit`` (commits planned tasks to the timeline in arrival order and
  publishes one Solution per task);
- :mod:`~tjd.daemon.workers`: ``tjd-planner-dispatch`` feeds the worker processes;
- :mod:`~tjd.daemon.stream`: ``tjd-setpoint``, the absolute-deadline setpoint
  loop (over schedule.py) reading the execution timeline (executor.py),
  SCHED_FIFO when allowed (realtime.py); it hands each encoded setpoint to the
  spawned publisher process (publisher.py), which puts it at its deadline, or
  puts it itself (``stream.publisher: thread``); ``tjd-stream-monitor`` logs
  congested links and a late stream;
- :mod:`~tjd.daemon.status`: ``tjd-status``, Status at 1 Hz and on every state change;
- here: ``tjd-health``, systemd watchdog pings while the loops beat.

Shutdown order (SIGTERM/SIGINT): intake entities undeclared, loops stopped
(the setpoint loop finishes its current sample), workers stopped (plan queries
in flight answered ``busy``), every task received but not answered gets a
``busy`` Solution, final Status, publishers and the liveliness token
undeclared, session closed, recording closed last.
"""

from __future__ import annotations

import functools
import gc
import logging
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import __version__
from ..config.loader import Config, load_config
from ..errors import ConfigError
from ..recording.writer import Recorder
from .executor import Executor
from .journal import Journal
from .logsetup import configure_logging
from .pipeline import TaskPipeline
from .realtime import RealtimeMode
from .schedule import LatenessStats, SystemClock, Ticker
from .sdnotify import Notifier, WatchdogGate
from .signals import SignalQueue, dispatch
from .status import StatusReporter, StreamHealthWatch
from .stream import Streamer, StreamHooks, publisher_plan
from .support import LiveConfig, dumps, env_seconds, quiet
from .transport import Outlets, declare_intake, declare_token, open_session
from .workers import PlannerPool
from .zenoh_in import ZenohIntake

__all__ = ["Daemon"]

log = logging.getLogger("tjd.daemon")

#: The signals that stop the daemon (``handle_term``, ``handle_int``).
STOP_SIGNALS = frozenset({signal.SIGTERM, signal.SIGINT})


class Daemon:
    """One running tjd daemon. Use :meth:`run` (blocking, handles signals) or
    :meth:`start` / :meth:`stop` (tests, embedding). A context manager."""

    def __init__(
        self,
        config: Config,
        *,
        config_path: str | Path | None = None,
        overrides: Sequence[str] = (),
    ) -> None:
        self.live = LiveConfig(config)
        self.config_path = config_path
        self.overrides = list(overrides)
        self.prefix = config.prefix
        self.period_ns = config.stream.period_ns
        self.stats = LatenessStats(self.period_ns)
        self.stream_health = StreamHealthWatch(self.stats, config.stream.max_late_fraction)
        self.signals = SignalQueue()
        self._stop = threading.Event()
        self._started = self._stopped = False
        self._status_changed = threading.Event()
        self._threads: list[threading.Thread] = []
        # Liveness of the setpoint loop and the planner workers, for WATCHDOG=1.
        self.gate = WatchdogGate()
        self._beat_every = max(1, int(1e9 / self.period_ns) // 50)
        now_s = time.monotonic()
        self.gate.register("setpoint", now_s)
        self.gate.register("planner", now_s)
        # Fault injection for the watchdog test (tests/integration/test_systemd_notify.py):
        # with TJD_FAULT_STALL_S set, SIGUSR1 stalls the setpoint loop that long.
        self._fault_stall_s = env_seconds("TJD_FAULT_STALL_S")
        self._stall_requested = threading.Event()
        # Unset the variables so planner workers do not inherit NOTIFY_SOCKET.
        self.notifier = Notifier.from_env(unset_environment=True)
        # Made by start(), in this order.
        self.pool: PlannerPool | None = None
        self.session: Any = None
        self.recorder: Recorder | None = None
        self.recording_error: str | None = None
        self.outlets: Outlets | None = None
        self.executor: Executor | None = None
        self.pipeline: TaskPipeline | None = None
        self.intake: ZenohIntake | None = None
        self.streamer: Streamer | None = None
        self.reporter: StatusReporter | None = None
        self._intake_entities: list[Any] = []
        self._token: Any = None

    @property
    def config(self) -> Config:
        """The configuration in effect (the live parts replaced on SIGHUP)."""
        return self.live.config

    # ================================================================ lifecycle

    def start(self) -> None:
        """Start workers, recorder, Zenoh entities and threads; returns once serving."""
        if self._started:
            return
        self._started = True
        cfg = self.config
        # Workers first: spawned before any Zenoh thread exists.
        self.pool = PlannerPool(
            cfg.planner.workers,
            self.live.defaults,
            build_timeout_s=cfg.planner.build_timeout_s,
            on_beat=self._planner_beat,
        )
        self.pool.start()
        # Zenoh before the recorder: a daemon that cannot open its endpoints leaves no recording.
        self.session = open_session(cfg.zenoh, self.period_ns, self.notifier, self._stop_requested)
        if self.session is None:
            return  # stop requested while waiting for a router
        self.recorder = self._open_recorder()
        self.outlets = Outlets(self.session, self.prefix)
        # The setpoint loop owns the schedule; the executor shares its grid.
        ticker = Ticker(self.period_ns, SystemClock(wake=self._stop))
        self.executor = Executor(
            self.period_ns,
            ticker.start_real_ns,
            idle=cfg.stream.idle,
            start_tolerance=cfg.stream.start_tolerance,
            initial_position=cfg.stream.initial_position,
        )
        journal = Journal(self.recorder, self.prefix)
        self.pipeline = TaskPipeline(
            self.live,
            self.executor,
            self.pool,
            journal,
            self.outlets,
            self._stop,
            self._status_changed.set,
        )
        self.intake = ZenohIntake(self.live, self.pipeline, self.pool, journal, self.prefix)
        # Before the loops start: a full collection of everything imported so far
        # (NumPy, SciPy, Zenoh, the planner) takes ~15 ms: far more than a period.
        # Freeze it all out of the collector.
        gc.collect()
        gc.freeze()
        self.streamer = self._start_stream(ticker)
        self.reporter = StatusReporter(
            executor=self.executor,
            pipeline=self.pipeline,
            intake=self.intake,
            pool=self.pool,
            streamer=self.streamer,
            health=self.stream_health,
            recorder=self.recorder,
            recording_error=self.recording_error,
            outlets=self.outlets,
            journal=journal,
        )
        self._start_threads(self.pipeline, self.reporter)
        # Intake last: everything it feeds exists now; the token after it.
        self._intake_entities = declare_intake(
            self.session, self.prefix, self.intake.on_task, self.intake.on_query
        )
        self._token = declare_token(self.session, self.prefix)
        self.notifier.ready(status=self._status_line())
        self._log_serving()
        self._status_changed.set()

    def _start_threads(self, pipeline: TaskPipeline, reporter: StatusReporter) -> None:
        status_loop = functools.partial(
            reporter.loop, self._status_changed, self._stop, self.notifier
        )
        for name, target in (
            ("tjd-intake", pipeline.intake_loop),
            ("tjd-commit", pipeline.commit_loop),
            ("tjd-status", status_loop),
            ("tjd-health", self._health_loop),
        ):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)

    def _log_serving(self) -> None:
        cfg = self.config
        log.info(
            "tjd %s serving %s (zenoh %s, listen %s, connect %s) at %.6g Hz, "
            "%d planner worker(s), recording %s",
            __version__,
            self.prefix,
            cfg.zenoh.mode,
            list(cfg.zenoh.listen),
            list(cfg.zenoh.connect),
            1e9 / self.period_ns,
            cfg.planner.workers,
            (self.reporter.recording_file() if self.reporter else None) or "off",
        )

    def _open_recorder(self) -> Recorder | None:
        rc = self.config.recording
        if not rc.enabled:
            return None
        try:
            return Recorder(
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
            return None

    def _start_stream(self, ticker: Ticker) -> Streamer:
        """Start the setpoint thread (stream.py); ``stream.realtime: on`` without SCHED_FIFO
        raises ConfigError."""
        assert self.executor is not None and self.outlets is not None
        hooks = StreamHooks(
            beat=self._setpoint_beat,
            state_changed=self._status_changed.set,
            fault=self._fault_stall if self._fault_stall_s > 0 else None,
        )
        cs = self.config.stream
        plan = publisher_plan(
            self.config, f"{self.prefix}/setpoint", self.period_ns, ticker.start_mono_ns
        )
        streamer = self.streamer = Streamer(
            ticker,
            self.executor,
            self.stats,
            self.outlets.setpoint,
            hooks,
            self._stop,
            recorder=self.recorder,
            mode=RealtimeMode(cs.realtime),
            priority=cs.realtime_priority,
            publisher_spec=plan.spec,
            lead_ns=plan.lead_ns,
            cpu_latency_us=cs.cpu_latency_us,
        )
        streamer.publisher_reason = plan.reason
        streamer.start()
        where = (
            f"publisher process pid {streamer.link.pid}, fed {plan.lead_ns / 1e6:g} ms ahead"
            if streamer.link
            else "the daemon's own thread"
        )
        log.info(
            "setpoint stream at %.6g Hz runs %s from %s",
            1e9 / self.period_ns,
            streamer.describe(),
            where,
        )
        return streamer

    def stop(self) -> None:
        """Clean shutdown (idempotent); the order matters, see the module docstring."""
        if self._stopped:
            return
        self._stopped = True
        self.notifier.stopping()
        log.info("stopping")
        # 1. stop intake
        for ent in self._intake_entities:
            quiet(ent.undeclare)
        self._intake_entities = []
        # 2. stop the loops (the setpoint loop finishes the sample it is on)
        self._stop.set()
        self.signals.wakeup()
        self._status_changed.set()
        if self.pipeline is not None:
            self.pipeline.wake()
        for th in self._threads:
            th.join(timeout=1.0)
        if self.streamer is not None:
            self.streamer.join(1.0)
        # 3. workers: plan queries still in flight are answered (session still open)
        if self.pool is not None:
            quiet(self.pool.close)
        # 4. every task received but not answered yet gets its one Solution,
        # then the final status while the publishers still exist
        if self.pipeline is not None:
            quiet(self.pipeline.answer_unfinished)
        if self.reporter is not None:
            quiet(self.reporter.publish)
        # 5. Zenoh entities, then the session
        if self.outlets is not None:
            self.outlets.close()
        if self._token is not None:
            quiet(self._token.undeclare)
            self._token = None
        if self.session is not None:
            quiet(self.session.close)
            self.session = None
        # 6. recording last: it holds everything published above
        if self.recorder is not None:
            quiet(self.recorder.close)
        quiet(self.notifier.close)
        log.info("stopped")

    def __enter__(self) -> Daemon:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ================================================================= signals

    def run(self) -> int:
        """Serve until SIGTERM/SIGINT; SIGHUP reloads. Returns the exit code (0).

        The handlers only queue (:class:`~tjd.daemon.signals.SignalQueue`);
        this loop dispatches each signal to its ``handle_<name>`` method.
        """
        self.signals.install(self._handled_signals())
        try:
            self.start()
            while not self._stop.is_set():
                for signum in self.signals.take(1.0):
                    if self._stop.is_set():
                        break
                    dispatch(self, [signum])
        finally:
            self.stop()
        return 0

    def _handled_signals(self) -> list[int]:
        handled = list(STOP_SIGNALS)
        if hasattr(signal, "SIGHUP"):
            handled.append(signal.SIGHUP)
        if self._fault_stall_s > 0 and hasattr(signal, "SIGUSR1"):
            handled.append(signal.SIGUSR1)
        return handled

    def _stop_requested(self, timeout_s: float) -> bool:
        """While starting (waiting for a Zenoh router): wait up to ``timeout_s`` [s] for
        SIGTERM/SIGINT or :meth:`stop`; True when stopping. Other signals wait for :meth:`run`."""
        if not self._stop.is_set():
            signum = self.signals.wait_for(STOP_SIGNALS, timeout_s)
            if signum is not None:
                dispatch(self, [signum])
        return self._stop.is_set()

    def handle_term(self) -> None:
        """SIGTERM: stop (run() then shuts down in order)."""
        self._stop.set()

    def handle_int(self) -> None:
        """SIGINT: as SIGTERM."""
        self._stop.set()

    def handle_hup(self) -> None:
        """SIGHUP: reload the config."""
        self.reload()

    def handle_usr1(self) -> None:
        """SIGUSR1 (only with ``TJD_FAULT_STALL_S`` set): stall the setpoint loop once."""
        self._stall_requested.set()

    # ================================================================== reload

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
        self.live.set(old.with_live(new))
        if self.pool is not None:
            self.pool.set_defaults(self.live.defaults)
            self.pool.set_build_timeout(self.config.planner.build_timeout_s)
        if self.config.log.level != old.log.level:
            try:
                configure_logging(self.config.log.level)
            except Exception as exc:
                log.error("SIGHUP: cannot apply log.level: %s", exc)
        if self.recorder is not None:
            self._reload_recording(self.recorder, old)
        log.info("SIGHUP: configuration reloaded")
        self.notifier.ready(status=self._status_line())
        return True

    def _reload_recording(self, recorder: Recorder, old: Config) -> None:
        new = self.config
        if new.recording.setpoint_every != old.recording.setpoint_every:
            quiet(functools.partial(recorder.set_setpoint_every, new.recording.setpoint_every))
        if new.to_dict()["planner"] != old.to_dict()["planner"]:
            # Replay reads each file's config for the task defaults: start a
            # new file whose metadata is the config tasks are now planned with
            # (only then: log.level or setpoint_every do not change a plan).
            quiet(functools.partial(recorder.rotate, {"config": dumps(new.to_dict())}))

    def _status_line(self) -> str:
        return self.reporter.line() if self.reporter is not None else "starting"

    # ================================================================== health

    def _setpoint_beat(self) -> None:
        self.gate.beat("setpoint")

    def _planner_beat(self) -> None:
        self.gate.beat("planner")

    def _fault_stall(self) -> None:
        if self._stall_requested.is_set():
            self._stall_requested.clear()
            time.sleep(self._fault_stall_s)

    def healthy(self) -> bool:
        """True while the setpoint loop and the planner workers are alive and the stream on time."""
        now = time.monotonic()
        sp_age = max(1.0, 20 * self._beat_every * self.period_ns / 1e9)
        # A worker may legitimately be busy for the longest budget (plus the overrun guard).
        planner_age = 2.0 * self.config.planner.max_budget_ms / 1000.0 + 3.0
        stale = set(self.gate.stale(now, sp_age)) & {"setpoint"}
        stale |= set(self.gate.stale(now, planner_age)) & {"planner"}
        if stale:
            log.debug("stale components: %s", sorted(stale))
        late = not self.stream_health.update().healthy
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
                    "unhealthy (setpoint loop or planner workers stalled, or the stream late: "
                    "%s): not pinging the watchdog",
                    self.stream_health.cause or "on time",
                )
            was_healthy = ok
