"""The setpoint stream: one thread nothing else in the daemon may hold up.

:class:`Streamer` owns the absolute-deadline loop (schedule.py) over the
execution timeline (executor.py). Per sample ``k``:

1. right after sample ``k-1`` went out, sample ``k`` is taken from the
   timeline and encoded (the timeline is deterministic: nothing that can
   still change it may touch a sample already taken, see below);
2. the thread sleeps until ``k``'s deadline, then hands the bytes to Zenoh:
   lateness is the wake-up alone, not the sampling and the JSON.

Taking sample ``k`` advances ``Executor.next_k`` past it, exactly as
producing it did before: a replace whose hand-over sample was already taken
is ``busy`` and a queued task starts at the next sample not yet taken
(DESIGN.md §5 unchanged; the cut-off just moved up to one period earlier).

Setpoints are published with congestion control DROP: a subscriber that
does not read fills its own link's queue, and Zenoh then drops that link's
samples after at most ``wait_before_drop`` (capped to a quarter
period, :func:`tjd.daemon.transport.tune_zenoh_config`) instead of blocking the loop for seconds.
Zenoh does not tell the publisher what it dropped (subscribers see gaps in
``seq``); the kernel shows which link is stuck (its socket send queue,
links.py). A monitor thread, never the streaming thread, checks every
second, logs each congested link by its peer address as congestion starts
and ends, publishes them in Status (``congested_links``) and counts the
setpoints published while some link was congested (``setpoints_congested``:
what that link's subscriber has most likely lost).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from ..config.loader import Config
from ..errors import TjdError
from ..recording.writer import Recorder
from .executor import Executor, SampleValue
from .links import CONGESTED_UNSENT_BYTES, TcpLink, congested_links
from .publisher import PublisherLink, PublisherSpec, lead_ns_for, publisher_endpoints
from .realtime import (
    HELPER_PRIORITY,
    RealtimeMode,
    SchedPolicy,
    Scheduling,
    auto_publisher_refusal,
    enter_realtime,
    hold_cpu_latency,
    promote_threads,
)
from .schedule import LatenessStats, LatenessSummary, Tick, Ticker
from .support import dumps

__all__ = [
    "PublisherPlan",
    "StreamFigures",
    "StreamHooks",
    "Streamer",
    "publisher_plan",
    "setpoint_message",
]

log = logging.getLogger("tjd.daemon.stream")

#: How often the monitor looks at the counters [s].
MONITOR_PERIOD_S = 1.0
#: A stream that missed more than this fraction of its samples over a monitor period is logged.
LATE_FRACTION_LOGGED = 0.01
#: Name prefixes of Zenoh's threads that write setpoints to the sockets (and, with
#: a dedicated publisher, route its samples on to the subscribers: rx, or with
#: ``zenoh.runtime: shared`` app, which then runs the receive tasks).
ZENOH_SENDER_THREADS = ("tx-",)
ZENOH_ROUTING_THREADS = ("tx-", "rx-", "app-")
#: At most one "stream late" warning per this many seconds [s].
LATE_LOG_EVERY_S = 10.0


class PublisherPlan(NamedTuple):
    """Who is to put the setpoints (``stream.publisher``), decided at startup."""

    spec: PublisherSpec | None  # the dedicated process's; None: the daemon's own thread
    lead_ns: int  # how far ahead of its deadline each setpoint is handed over [ns] (0: thread)
    reason: str  # why, for the log and Status ``scheduling.reason``


def publisher_plan(config: Config, key: str, period_ns: int, start_mono_ns: int) -> PublisherPlan:
    """For a :class:`tjd.config.Config`: who puts the setpoints, and why
    (``stream.publisher: auto`` decides by :func:`.realtime.auto_publisher_refusal`)."""
    cs = config.stream
    if cs.publisher == "thread":
        return PublisherPlan(None, 0, "stream.publisher is thread")
    reason = "stream.publisher is process"
    if cs.publisher == "auto":
        refused = auto_publisher_refusal(RealtimeMode(cs.realtime), cs.realtime_priority)
        if refused is not None:
            return PublisherPlan(None, 0, f"stream.publisher is auto and {refused}")
        reason = "stream.publisher is auto, SCHED_FIFO is permitted and a CPU is to spare"
    endpoints = publisher_endpoints(config.zenoh)
    if not endpoints:
        why = "no fixed endpoint to connect the publisher process to (zenoh.listen with port 0?)"
        return PublisherPlan(None, 0, why)
    spec = PublisherSpec(
        config.zenoh,
        tuple(endpoints),
        key,
        period_ns,
        start_mono_ns,
        RealtimeMode(cs.realtime),
        cs.realtime_priority,
    )
    return PublisherPlan(spec, lead_ns_for(period_ns, cs.handover_s), reason)


def setpoint_message(seq: int, v: SampleValue) -> dict[str, Any]:
    """The Setpoint message (schemas/setpoint.schema.json) of sample ``v``."""
    return {
        "seq": seq,
        "stamp_ns": v.stamp_ns,
        "task_id": v.task_id,
        "t": v.t,
        "joints": list(v.joints),
        "position": v.position,
        "velocity": v.velocity,
        "acceleration": v.acceleration,
    }


class StreamFigures(NamedTuple):
    """What the stream has published so far, from whoever publishes."""

    published: int
    misses: int  # setpoints put more than half a period after their deadline
    max_lateness_us: float
    last_second: LatenessSummary
    since_start: LatenessSummary


@dataclass(frozen=True)
class StreamHooks:
    """What the stream tells the rest of the daemon.

    ``beat``: liveness, ~50 times a second; ``state_changed``: moving/idle or
    the active task changed; ``fault``: test-only fault injection, called
    each sample after the wake-up (None in production).
    """

    beat: Callable[[], None]
    state_changed: Callable[[], None]
    fault: Callable[[], None] | None = None


@dataclass
class _Prepared:
    """Sample ``k`` taken from the timeline and encoded, waiting for its deadline."""

    k: int
    message: dict[str, Any] | None
    body: str | None


class Streamer:
    """The setpoint loop of one daemon; :meth:`start` runs it on its own thread.

    ``publisher``: a Zenoh publisher (``put(str)``) declared with congestion
    control DROP; ``recorder``: a :class:`tjd.recording.Recorder` or None;
    ``congestion_bytes``: unsent bytes from which a link counts as congested;
    ``publisher_spec``: run a dedicated publisher process (publisher.py),
    handing it each sample ``lead_ns`` before its deadline; when it cannot
    start, this thread publishes itself and the log says why.
    """

    def __init__(
        self,
        ticker: Ticker,
        executor: Executor,
        stats: LatenessStats,
        publisher: Any,
        hooks: StreamHooks,
        stop: threading.Event,
        *,
        recorder: Recorder | None = None,
        mode: RealtimeMode = RealtimeMode.AUTO,
        priority: int = 40,
        congestion_bytes: int = CONGESTED_UNSENT_BYTES,
        publisher_spec: PublisherSpec | None = None,
        lead_ns: int = 0,
        cpu_latency_us: int | None = None,
    ) -> None:
        self.ticker, self.executor, self.stats = ticker, executor, stats
        self.publisher, self.hooks, self.recorder = publisher, hooks, recorder
        self.mode, self.priority = mode, int(priority)
        self._stop = stop
        self.congestion_bytes = int(congestion_bytes)
        self.published = 0  # setpoints published (the next seq)
        self.congested = 0  # setpoints published while some link was congested
        self.congested_links: tuple[TcpLink, ...] = ()
        self.scheduling: Scheduling | None = None
        self._scheduled = threading.Event()
        self._start_error: BaseException | None = None
        self._threads: list[threading.Thread] = []
        self.publisher_spec, self.lead_ns = publisher_spec, int(lead_ns)
        self.link: PublisherLink | None = None
        self._link_scheduling: dict[str, Any] | None = None
        self.publisher_reason: str | None = None  # why this publisher (PublisherPlan.reason)
        self._promoted: set[int] = set()  # thread ids looked at for the carriers' priority
        self._helpers: set[int] = set()  # ... and for HELPER_PRIORITY
        self.cpu_latency_us = cpu_latency_us  # stream.cpu_latency_us: asked for
        self._cpu_latency_fd: int | None = None  # ... and held while this is open

    # -------------------------------------------------------------- lifecycle

    def start(self, timeout_s: float = 10.0) -> Scheduling:
        """Start the streaming and monitor threads; returns the stream's scheduling.

        Raises the ConfigError of ``stream.realtime: on`` when SCHED_FIFO is not permitted.
        """
        self._hold_cpu_latency()
        if self.publisher_spec is not None:
            self._start_link(self.publisher_spec)
        th = threading.Thread(target=self._run, name="tjd-setpoint", daemon=True)
        th.start()
        self._threads.append(th)
        if not self._scheduled.wait(timeout_s):
            raise RuntimeError("the setpoint thread did not start")
        if self._start_error is not None:
            th.join(1.0)
            raise self._start_error
        assert self.scheduling is not None
        mon = threading.Thread(target=self._monitor, name="tjd-stream-monitor", daemon=True)
        mon.start()
        self._threads.append(mon)
        return self.scheduling

    def _hold_cpu_latency(self) -> None:
        """``stream.cpu_latency_us``: held until :meth:`join` (realtime.hold_cpu_latency)."""
        if self.cpu_latency_us is not None and self._cpu_latency_fd is None:
            self._cpu_latency_fd, what = hold_cpu_latency(self.cpu_latency_us)
            (log.info if self._cpu_latency_fd is not None else log.warning)("%s", what)

    def _start_link(self, spec: PublisherSpec) -> None:
        link = PublisherLink(spec)
        try:
            self._link_scheduling = link.start()
        except TjdError as exc:
            self.publisher_reason = str(exc)
            log.warning(
                "no dedicated setpoint publisher (%s): the daemon's own thread publishes", exc
            )
            return
        self.link = link
        self.executor.lead_ns = self.lead_ns

    def join(self, timeout_s: float = 1.0) -> None:
        for th in self._threads:
            th.join(timeout_s)
        if self.link is not None:
            self.link.stop()
        if self._cpu_latency_fd is not None:
            os.close(self._cpu_latency_fd)
            self._cpu_latency_fd = None

    def numbers(self) -> StreamFigures:
        """What the stream has published so far, from whoever publishes."""
        if self.link is not None:
            f = self.link.figures
            return StreamFigures(
                f.published(), f.misses(), f.max_lateness_us(), f.summary(True), f.summary(False)
            )
        lat = self.stats.snapshot()
        return StreamFigures(
            self.published,
            int(lat["deadline_misses"]),
            float(lat["max_lateness_us"]),
            self.stats.recent(),
            self.stats.overall(),
        )

    def scheduling_dict(self) -> dict[str, Any] | None:
        if self.scheduling is None:
            return None
        fifo = self.scheduling.policy is SchedPolicy.FIFO
        held = self.cpu_latency_us if self._cpu_latency_fd is not None else None
        common = {"helper_priority": HELPER_PRIORITY if fifo else 0, "cpu_latency_us": held}
        if self._link_scheduling is not None:
            out = dict(self._link_scheduling, **common)
            if self.publisher_reason is not None:
                out["reason"] = f"{out['reason']}; {self.publisher_reason}"
            return out
        out = self.scheduling.to_dict()
        out.update(publisher="thread", **common)
        if self.publisher_reason is not None:
            out["reason"] = (
                f"{out['reason']}; published from the daemon's thread: {self.publisher_reason}"
            )
        return out

    def describe(self) -> str:
        d = self.scheduling_dict() or {}
        prio = f" priority {d.get('priority')}" if d.get("policy") == SchedPolicy.FIFO.value else ""
        return f"{d.get('policy')}{prio} (stream.realtime {d.get('mode')}: {d.get('reason')})"

    def status_fields(self) -> dict[str, Any]:
        """The stream's part of Status (schemas/status.schema.json)."""
        published, misses, max_us, recent, overall = self.numbers()
        return {
            "setpoints_published": published,
            "deadline_misses": misses,
            "max_lateness_us": max_us,
            "lateness_us": {"last_second": recent.to_dict(), "since_start": overall.to_dict()},
            "setpoints_congested": self.congested,
            "congested_links": [link.peer for link in self.congested_links],
            "scheduling": self.scheduling_dict(),
        }

    # ----------------------------------------------------------------- stream

    def _run(self) -> None:
        try:
            # Feeding a publisher process (lead_ns of slack) runs below Zenoh's threads that
            # route its samples on (priority - 1): it must never keep them from a deadline.
            prio = self.priority if self.link is None else max(1, self.priority - 2)
            self.scheduling = enter_realtime(self.mode, prio, self.ticker.period_ns)
        except BaseException as exc:
            self._start_error = exc
            self._scheduled.set()
            return
        if self.scheduling.policy is SchedPolicy.FIFO and hasattr(self.ticker.clock, "spin_ns"):
            # A SCHED_FIFO thread wakes on time (no timer slack): spinning would
            # only burn the CPU and hand the GIL to others just before the deadline.
            self.ticker.clock.spin_ns = 0
        self._scheduled.set()
        try:
            self._loop()
        except (BrokenPipeError, EOFError, ConnectionError):
            log.error(
                "the setpoint publisher process is gone (pid %s): no more setpoints; the watchdog "
                "will notice",
                self.link.pid if self.link else None,
            )
        except Exception:
            log.exception("setpoint loop failed; the watchdog will notice")

    def _prepare(self, k: int, seq: int) -> _Prepared:
        value = self.executor.sample(k)
        if value is None:
            return _Prepared(k, None, None)
        msg = setpoint_message(seq, value)
        return _Prepared(k, msg, dumps(msg))

    def _loop(self) -> None:
        ticker, stats, pub, hooks, link = (
            self.ticker,
            self.stats,
            self.publisher,
            self.hooks,
            self.link,
        )
        monotonic_ns = ticker.clock.monotonic_ns
        beat_every = max(1, int(1e9 / ticker.period_ns) // 50)  # ~50 beats/s is plenty and cheap
        executor = self.executor
        last_state: tuple[str, str | None] = ("idle", None)
        seq = 0
        nxt = self._prepare(ticker.peek().k, seq)
        while not self._stop.is_set():
            tick = self._wait_next(ticker, link)
            if self._stop.is_set():
                break
            if hooks.fault is not None:
                hooks.fault()
            assert tick.k == nxt.k
            if nxt.body is not None:
                if link is not None:
                    link.send(tick.k, nxt.body)  # put at its deadline by the publisher process
                else:
                    stats.record(monotonic_ns() - tick.deadline_mono_ns)
                    pub.put(nxt.body)
                seq += 1
                self.published = seq
                if self.recorder is not None:
                    self.recorder.record_setpoint(
                        nxt.message, log_time_ns=tick.stamp_ns, encoded=nxt.body
                    )
            if tick.k % beat_every == 0 and (link is None or link.figures.heartbeat_age_s() < 1.0):
                hooks.beat()
            nxt = self._prepare(tick.k + 1, seq)
            state = (executor.state, executor.active_task)
            if state != last_state:
                last_state = state
                hooks.state_changed()

    def _wait_next(self, ticker: Ticker, link: PublisherLink | None) -> Tick:
        """The next sample, due now; with a publisher process, ``lead_ns`` early.

        Idle or moving alike: the publisher then has ``lead_ns`` of samples in
        hand, so nothing in this process (the interpreter lock, the recorder,
        a planner's callbacks) can make a setpoint late unless it stalls this
        thread that long. A task that arrives starts at the first sample not
        yet taken, as without a publisher; that sample is up to ``lead_ns``
        further away (the replace budget already accounts for it).
        """
        if link is None:
            return ticker.wait_next()
        k = ticker.next_k
        # Half a period off the deadlines: the feeding never runs while the publisher puts.
        target = ticker.deadline(k) - self.lead_ns - ticker.period_ns // 2
        if ticker.clock.monotonic_ns() < target:
            ticker.clock.sleep_until(target)
        ticker.next_k = k + 1
        return Tick(k, ticker.deadline(k), ticker.stamp(k))

    # ---------------------------------------------------------------- monitor

    def _monitor(self) -> None:
        """Every second: congested links and a late stream, logged (never from the stream
        thread)."""
        published_seen, samples_seen, misses_seen = 0, 0, 0
        last_late_log = -LATE_LOG_EVERY_S
        fifo = self.scheduling is not None and self.scheduling.policy is SchedPolicy.FIFO
        while not self._stop.wait(MONITOR_PERIOD_S):
            if fifo:
                self._promote()
            published, misses, _, recent, _ = self.numbers()
            try:
                links = tuple(congested_links(self.congestion_bytes))
            except Exception:  # a /proc oddity must not end the monitor
                log.debug("cannot read the TCP links", exc_info=True)
                links = ()
            self._note_links(links, published - published_seen)
            published_seen = published
            samples = published
            new_samples, new_misses = samples - samples_seen, misses - misses_seen
            samples_seen, misses_seen = samples, misses
            now = time.monotonic()
            if (
                new_samples
                and new_misses > LATE_FRACTION_LOGGED * new_samples
                and now - last_late_log >= LATE_LOG_EVERY_S
            ):
                last_late_log = now
                sched = self.describe()
                log.warning(
                    "setpoint stream late: %d of %d setpoints more than half a period late in the "
                    "last %.0f s "
                    "(p99 %.0f us, max %.0f us): the machine is overloaded for the stream, which "
                    "runs %s",
                    new_misses,
                    new_samples,
                    MONITOR_PERIOD_S,
                    recent.p99_us,
                    recent.max_us,
                    sched,
                )

    def _promote(self) -> None:
        """Zenoh's threads that carry setpoints just below the stream; then every other thread
        of the daemon still SCHED_OTHER at HELPER_PRIORITY (realtime.py says why). Threads
        start lazily: called every monitor period, each thread looked at once."""
        carriers = ZENOH_ROUTING_THREADS if self.link is not None else ZENOH_SENDER_THREADS
        names = promote_threads(carriers, max(1, self.priority - 1), self._promoted)
        if names:
            log.info(
                "Zenoh sender thread(s) %s run SCHED_FIFO priority %d",
                ", ".join(names),
                max(1, self.priority - 1),
            )
        others = promote_threads(None, HELPER_PRIORITY, self._helpers)
        if others:
            log.debug("%d more thread(s) run SCHED_FIFO priority %d", len(others), HELPER_PRIORITY)

    def _note_links(self, links: tuple[TcpLink, ...], published: int) -> None:
        """Log links that became congested or recovered; count setpoints published meanwhile."""
        before = {link.peer for link in self.congested_links}
        now = {link.peer for link in links}
        if before or now:
            self.congested += published
        for link in links:
            if link.peer not in before:
                log.warning(
                    "setpoint link to %s congested: its subscriber is not reading (%d bytes "
                    "unsent); Zenoh drops "
                    "setpoints for that link (congestion control DROP), the stream and the other "
                    "subscribers go on",
                    link.peer,
                    link.unsent_bytes,
                )
        for peer in sorted(before - now):
            log.warning(
                "setpoint link to %s no longer congested (%d setpoints published while a link was "
                "congested, since start)",
                peer,
                self.congested,
            )
        self.congested_links = links
