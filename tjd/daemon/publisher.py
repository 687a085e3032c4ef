"""The dedicated setpoint publisher: a spawned process that only puts bytes on time.

Python threads share one interpreter lock. On a loaded machine a daemon
thread that holds it (status, recorder, intake, Zenoh callbacks) is
preempted by other processes, and a SCHED_FIFO setpoint thread then waits
for it for milliseconds (priority inversion; ``tools/bench_daemon.py``
shows it as the daemon's p99 far above a bare loop's). This process has its
own interpreter, its own Zenoh session (a client of the daemon's, which
routes its samples to the subscribers) and nothing else to do:

- the daemon's streaming thread takes each sample from the timeline and
  encodes it ``lead_ns`` before its deadline, and sends ``(k, bytes)`` here
  through a pipe (:class:`PublisherLink`);
- :func:`publisher_main` sleeps until each sample's deadline (SCHED_FIFO when
  permitted; its Zenoh threads one priority below) and puts it, congestion
  control DROP, recording its lateness;
- counters and lateness figures go back through shared memory
  (:class:`SharedFigures`), never blocking either side.

Nothing here decides what is sent: seq, stamps and the timeline are the
daemon's (DESIGN.md §5); a sample that arrives after its deadline is put at
once and counted late.
"""

from __future__ import annotations

import collections
import gc
import logging
import multiprocessing
import os
import signal
import struct
import time
from dataclasses import dataclass
from typing import Any

from ..config.loader import ZenohConfig
from ..errors import TjdError
from .realtime import RealtimeMode, SchedPolicy, enter_realtime, lock_memory
from .schedule import DEFAULT_SPIN_NS, LatenessStats, LatenessSummary, SystemClock
from .transport import apply_zenoh_runtime, tune_zenoh_config

__all__ = [
    "PublisherLink",
    "PublisherSpec",
    "SharedFigures",
    "lead_ns_for",
    "publisher_endpoints",
    "publisher_main",
    "spin_ns_for",
]

log = logging.getLogger("tjd.daemon.publisher")

_K = struct.Struct("<q")
#: Slots of the shared figures (doubles).
_PUBLISHED, _MISSES, _MAX_NS, _HEARTBEAT_NS = 0, 1, 2, 3
_RECENT, _OVERALL = 4, 8  # samples, p50_us, p99_us, max_us each
_SLOTS = 12
#: How often the publisher refreshes its percentiles [ns] (a sort of one second of samples).
_FIGURES_EVERY_NS = 500_000_000
#: How long the publisher waits for its Zenoh session [s].
CONNECT_TIMEOUT_S = 15.0


#: Longest final stretch before a deadline the SCHED_FIFO publisher busy-waits [ns]: on this
#: project's VM a SCHED_FIFO timer wake-up is 65 us late at p50 and 160 us at p99, a spin makes
#: the put exact (tools/bench_daemon.py).
MAX_FIFO_SPIN_NS = 150_000


def spin_ns_for(period_ns: int, fifo: bool) -> int:
    """How long before each deadline the publisher stops sleeping and spins [ns].

    SCHED_FIFO: 15 % of a period, at most :data:`MAX_FIFO_SPIN_NS` (what the spin
    costs in CPU is bounded by that fraction); SCHED_OTHER: the daemon thread's
    default (it yields while spinning, to the rest of the machine).
    """
    if not fifo:
        return min(DEFAULT_SPIN_NS, period_ns // 4)
    return int(min(MAX_FIFO_SPIN_NS, period_ns * 0.15))


def lead_ns_for(period_ns: int, handover_s: float) -> int:
    """How far ahead of its deadline a sample is taken and handed over [ns].

    A quarter of the replace hand-over (a re-plan must be committed before
    the hand-over sample is taken), at most 20 ms, at least one period.
    """
    return int(max(period_ns, min(20_000_000, handover_s * 1e9 / 4)))


def publisher_endpoints(z: ZenohConfig) -> list[str]:
    """Where the publisher's client session connects: the daemon's listen endpoints, or its own
    router.

    Wildcard listen hosts become loopback; an ephemeral port (``:0``) cannot be
    known in advance: empty list (no dedicated publisher).
    """
    out = []
    for ep in z.listen:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if port in ("0", ""):
            return []
        host = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}.get(host, host)
        out.append(f"{proto}/{host}:{port}")
    return out or list(z.connect)


@dataclass(frozen=True)
class PublisherSpec:
    """What the publisher process needs (picklable): its session, key, grid and scheduling."""

    zenoh: ZenohConfig
    endpoints: tuple[str, ...]
    key: str
    period_ns: int
    start_mono_ns: int
    mode: RealtimeMode
    priority: int


class SharedFigures:
    """Counters and lateness figures the publisher writes and the daemon reads (shared doubles)."""

    def __init__(self, ctx: Any) -> None:
        self.array = ctx.RawArray("d", _SLOTS)

    @staticmethod
    def write(array: Any, stats: LatenessStats, published: int, with_percentiles: bool) -> None:
        array[_PUBLISHED] = published
        array[_MISSES] = stats.deadline_misses
        array[_MAX_NS] = stats.max_lateness_ns
        array[_HEARTBEAT_NS] = time.monotonic_ns()
        if with_percentiles:
            for base, summary in ((_RECENT, stats.recent()), (_OVERALL, stats.overall())):
                array[base : base + 4] = [
                    summary.samples,
                    summary.p50_us,
                    summary.p99_us,
                    summary.max_us,
                ]

    def published(self) -> int:
        return int(self.array[_PUBLISHED])

    def misses(self) -> int:
        return int(self.array[_MISSES])

    def max_lateness_us(self) -> float:
        return self.array[_MAX_NS] / 1e3

    def heartbeat_age_s(self) -> float:
        beat = self.array[_HEARTBEAT_NS]
        return (time.monotonic_ns() - beat) / 1e9 if beat else float("inf")

    def summary(self, recent: bool) -> LatenessSummary:
        base = _RECENT if recent else _OVERALL
        n, p50, p99, mx = self.array[base : base + 4]
        return LatenessSummary(int(n), p50, p99, mx)


class PublisherLink:
    """The daemon's end: spawn the publisher, hand it samples, stop it.

    :meth:`start` returns the publisher's scheduling (a dict) or raises
    TjdError saying why there is no dedicated publisher (the caller then
    publishes from its own thread).
    """

    def __init__(self, spec: PublisherSpec) -> None:
        self.spec = spec
        ctx = multiprocessing.get_context("spawn")  # never fork: the daemon has Zenoh threads
        self._conn, child = ctx.Pipe(duplex=True)
        self.figures = SharedFigures(ctx)
        self._proc = ctx.Process(
            target=publisher_main,
            args=(child, self.figures.array, spec),
            name="tjd-publisher",
            daemon=True,
        )
        self._child = child

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def start(self) -> dict[str, Any]:
        self._proc.start()
        self._child.close()
        if not self._conn.poll(CONNECT_TIMEOUT_S):
            self.stop()
            raise TjdError(
                f"the setpoint publisher process did not connect to {list(self.spec.endpoints)} "
                f"within {CONNECT_TIMEOUT_S:g} s"
            )
        try:
            kind, detail = self._conn.recv()
        except (EOFError, OSError) as exc:
            self.stop()
            raise TjdError(
                f"the setpoint publisher process ended before it was ready: {exc!r}"
            ) from exc
        if kind != "ready":
            self.stop()
            raise TjdError(str(detail))
        return detail

    def send(self, k: int, body: str) -> None:
        """Hand sample ``k`` over (blocks only while the pipe is full: the publisher is behind)."""
        self._conn.send_bytes(_K.pack(k) + body.encode("utf-8"))

    def stop(self, timeout_s: float = 2.0) -> None:
        try:
            self._conn.send_bytes(b"")
        except (OSError, ValueError):
            pass
        if self._proc.pid is not None:
            self._proc.join(timeout_s)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout_s)
        self._conn.close()


# --------------------------------------------------------------------------- #
# the publisher process


def _open_session(spec: PublisherSpec) -> tuple[Any, Any]:
    import json

    import zenoh

    apply_zenoh_runtime(spec.zenoh)
    conf = spec.zenoh.to_zenoh()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps(list(spec.endpoints)))
    conf.insert_json5("connect/timeout_ms", str(int(CONNECT_TIMEOUT_S * 1000 * 0.8)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tune_zenoh_config(conf, spec.period_ns)
    session = zenoh.open(conf)
    pub = session.declare_publisher(
        spec.key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )
    return session, pub


def publisher_main(conn: Any, figures: Any, spec: PublisherSpec) -> None:
    """Entry point of the spawned publisher process (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon stops it
    try:
        # Before the session: Zenoh's threads (the socket writes) inherit the policy.
        sched = enter_realtime(spec.mode, spec.priority, spec.period_ns)
    except TjdError as exc:
        conn.send(("error", str(exc)))
        return
    fifo = sched.policy is SchedPolicy.FIFO
    if fifo:
        # Zenoh's threads, created by zenoh.open, inherit this: one below the putting thread, or
        # at equal SCHED_FIFO priority (no time slicing) they could keep it from its deadline.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, spec.priority - 1)))
    try:
        session, pub = _open_session(spec)
    except Exception as exc:  # zenoh.ZError: unreachable, refused, not authenticated
        conn.send(
            (
                "error",
                "the setpoint publisher process cannot open its Zenoh session to "
                f"{list(spec.endpoints)}: {exc}",
            )
        )
        return
    if fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(spec.priority))
    conn.send(("ready", _harden(sched.to_dict(), spin_ns_for(spec.period_ns, fifo))))
    clock = SystemClock(spin_ns=spin_ns_for(spec.period_ns, fifo))
    try:
        _publish(conn, figures, spec, pub, clock)
    finally:
        try:
            pub.undeclare()
            session.close()
        except Exception:
            pass


def _harden(detail: dict[str, Any], spin_ns: int) -> dict[str, Any]:
    """Lock the process's memory, freeze and stop the garbage collector; the scheduling dict for
    Status, saying so.

    The loop allocates only acyclic objects (bytes, ints) that reference
    counting frees: without the collector nothing accumulates, and no
    collection pass can stop a put.
    """
    memory = lock_memory()
    gc.collect()
    gc.freeze()
    gc.disable()
    locked = "memory locked" if memory is None else f"memory not locked: {memory}"
    detail = dict(detail)
    detail["reason"] = (
        f"{detail['reason']}; dedicated publisher process, {locked}, garbage collector off, "
        f"spins the last {spin_ns / 1e3:g} us before each deadline"
    )
    detail.update(publisher="process", memory_locked=memory is None, spin_us=spin_ns / 1e3)
    return detail


def _publish(conn: Any, figures: Any, spec: PublisherSpec, pub: Any, clock: SystemClock) -> None:
    stats = LatenessStats(spec.period_ns)
    pending: collections.deque[bytes] = collections.deque()
    published = 0
    next_figures = 0
    monotonic_ns = time.monotonic_ns
    while True:
        try:
            while conn.poll(0):
                msg = conn.recv_bytes()
                if not msg:
                    return  # stop
                pending.append(msg)
            if not pending:
                now = monotonic_ns()
                due = now >= next_figures
                if due:
                    next_figures = now + _FIGURES_EVERY_NS
                SharedFigures.write(figures, stats, published, due)
                conn.poll(0.1)
                continue
        except (EOFError, OSError):
            return  # the daemon is gone
        head = pending.popleft()
        deadline = spec.start_mono_ns + _K.unpack_from(head)[0] * spec.period_ns
        if monotonic_ns() < deadline:
            clock.sleep_until(deadline)
        t0 = monotonic_ns()
        pub.put(head[_K.size :])
        stats.record(t0 - deadline)
        published += 1
        if t0 >= next_figures:
            next_figures = t0 + _FIGURES_EVERY_NS
            SharedFigures.write(figures, stats, published, True)
        elif published % 16 == 0:
            SharedFigures.write(figures, stats, published, False)
