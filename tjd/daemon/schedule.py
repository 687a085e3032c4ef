"""Absolute-deadline setpoint schedule, pure and clock-injected.

Sample ``k`` of a stream is due at ``start_mono_ns + k * period_ns`` on the
monotonic clock and is stamped ``start_real_ns + k * period_ns`` (CLOCK_REALTIME
mapped once at start), so there is no drift however late single wake-ups are.
A late wake-up still yields the sample that is due (never skipped), then the
next one, each with its lateness counted (never bunched silently).

:class:`Ticker` holds the schedule; :class:`LatenessStats` the accounting; a
:class:`Clock` supplies time and sleeping (:class:`SystemClock` in the daemon,
a fake in tests).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Clock", "SystemClock", "Tick", "Ticker", "LatenessStats", "DEFAULT_SPIN_NS"]

#: Final stretch before a deadline that is spun rather than slept [ns].
DEFAULT_SPIN_NS = 50_000


class Clock(Protocol):
    """Time source for the schedule (all values in [ns])."""

    def monotonic_ns(self) -> int: ...

    def realtime_ns(self) -> int: ...

    def sleep_until(self, deadline_mono_ns: int) -> None:
        """Return at or after ``deadline_mono_ns`` (or early when interrupted)."""
        ...


class SystemClock:
    """The real clocks: ``time.monotonic_ns`` and ``time.time_ns`` (CLOCK_REALTIME).

    :meth:`sleep_until` sleeps coarsely with ``time.sleep`` up to ``spin_ns``
    before the deadline, then spins (yielding the GIL) for the rest: Linux
    ``time.sleep`` overshoots by 50-100 us, which at 1 kHz is a tenth of a period.
    ``wake`` (a ``threading.Event``) interrupts the sleep early, for shutdown.
    """

    def __init__(self, spin_ns: int = DEFAULT_SPIN_NS, wake: threading.Event | None = None) -> None:
        if not 0 <= spin_ns <= 200_000:
            raise ValueError(f"spin_ns must be in [0, 200000] ns, got {spin_ns}")
        self.spin_ns = spin_ns
        self.wake = wake

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def realtime_ns(self) -> int:
        return time.time_ns()

    def sleep_until(self, deadline_mono_ns: int) -> None:
        remaining = deadline_mono_ns - time.monotonic_ns()
        coarse = remaining - self.spin_ns
        if coarse > 0:
            if self.wake is not None:
                if self.wake.wait(coarse / 1e9):
                    return
            else:
                time.sleep(coarse / 1e9)
        while time.monotonic_ns() < deadline_mono_ns:
            time.sleep(0)  # yield the GIL to Zenoh callback threads while spinning


@dataclass(frozen=True)
class Tick:
    """One due sample: index ``k``, its monotonic deadline and its realtime stamp, in [ns]."""

    k: int
    deadline_mono_ns: int
    stamp_ns: int


class Ticker:
    """The absolute-deadline schedule of one setpoint stream.

    ``period_ns`` in [ns] (> 0). The start is mapped from the clock at
    construction (or given), then never re-read: ``stamp(k) = start_real_ns + k * period_ns``.
    """

    def __init__(
        self,
        period_ns: int,
        clock: Clock,
        *,
        start_mono_ns: int | None = None,
        start_real_ns: int | None = None,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.clock = clock
        self.start_mono_ns = clock.monotonic_ns() if start_mono_ns is None else int(start_mono_ns)
        self.start_real_ns = clock.realtime_ns() if start_real_ns is None else int(start_real_ns)
        self.next_k = 0

    def deadline(self, k: int) -> int:
        """Monotonic deadline of sample ``k`` in [ns]."""
        return self.start_mono_ns + k * self.period_ns

    def stamp(self, k: int) -> int:
        """Realtime stamp of sample ``k`` in [ns]."""
        return self.start_real_ns + k * self.period_ns

    def index_at_or_after(self, stamp_ns: int) -> int:
        """The first sample index whose stamp is >= ``stamp_ns`` (never before the next due one)."""
        delta = stamp_ns - self.start_real_ns
        k = -(-delta // self.period_ns)  # ceil division on integers
        return max(int(k), self.next_k)

    def peek(self) -> Tick:
        """The next sample without consuming it."""
        k = self.next_k
        return Tick(k, self.deadline(k), self.stamp(k))

    def wait_next(self) -> Tick:
        """Sleep until the next sample is due and return it (consumed).

        Returns immediately when that deadline has already passed: a late
        sample is still produced, each index exactly once, in order.
        """
        tick = self.peek()
        if self.clock.monotonic_ns() < tick.deadline_mono_ns:
            self.clock.sleep_until(tick.deadline_mono_ns)
        self.next_k += 1
        return tick


class LatenessStats:
    """Per-sample lateness accounting.

    A sample is a *deadline miss* when it is published more than
    ``miss_threshold_ns`` (default: half a period) after its deadline;
    ``max_lateness_ns`` is the largest lateness seen. Thread-safe reads.
    """

    def __init__(self, period_ns: int, miss_threshold_ns: int | None = None) -> None:
        self.period_ns = int(period_ns)
        self.miss_threshold_ns = self.period_ns // 2 if miss_threshold_ns is None else int(miss_threshold_ns)
        self.samples = 0
        self.deadline_misses = 0
        self.max_lateness_ns = 0
        self.total_lateness_ns = 0
        self._lock = threading.Lock()

    def record(self, lateness_ns: int) -> bool:
        """Account one published sample; returns True when it was a miss."""
        lateness_ns = max(0, int(lateness_ns))
        miss = lateness_ns > self.miss_threshold_ns
        with self._lock:
            self.samples += 1
            self.total_lateness_ns += lateness_ns
            if lateness_ns > self.max_lateness_ns:
                self.max_lateness_ns = lateness_ns
            if miss:
                self.deadline_misses += 1
        return miss

    @property
    def max_lateness_us(self) -> float:
        """Largest lateness in [us]."""
        return self.max_lateness_ns / 1000.0

    def snapshot(self) -> dict[str, float | int]:
        with self._lock:
            return {
                "samples": self.samples,
                "deadline_misses": self.deadline_misses,
                "max_lateness_us": self.max_lateness_ns / 1000.0,
                "mean_lateness_us": (self.total_lateness_ns / self.samples / 1000.0) if self.samples else 0.0,
            }
