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
from array import array
from dataclasses import dataclass
from typing import Protocol

from ..errors import ErrorCode, InputError

__all__ = [
    "DEFAULT_SPIN_NS",
    "HISTOGRAM_MAX_US",
    "Clock",
    "LatenessStats",
    "LatenessSummary",
    "SystemClock",
    "Tick",
    "Ticker",
]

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
            raise InputError(
                ErrorCode.INVALID_VALUE, f"spin_ns must be in [0, 200000] ns, got {spin_ns}"
            )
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
            raise InputError(ErrorCode.INVALID_VALUE, f"period_ns must be > 0, got {period_ns}")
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


#: Since-start lateness histogram: 1 us buckets up to this bound [us], one overflow bucket above.
HISTOGRAM_MAX_US = 20_000


@dataclass(frozen=True)
class LatenessSummary:
    """Lateness percentiles of a set of samples, in [us]; all 0.0 when ``samples`` is 0."""

    samples: int
    p50_us: float
    p99_us: float
    max_us: float

    def to_dict(self) -> dict[str, float | int]:
        return {
            "samples": self.samples,
            "p50_us": self.p50_us,
            "p99_us": self.p99_us,
            "max_us": self.max_us,
        }


class LatenessStats:
    """Per-sample lateness accounting.

    A sample is a *deadline miss* when it is published more than
    ``miss_threshold_ns`` (default: half a period) after its deadline;
    ``max_lateness_ns`` is the largest lateness seen. Percentiles are kept
    for the last ``window`` samples (default: one second of them, exact) and
    since start (a 1 us histogram up to :data:`HISTOGRAM_MAX_US`, above that
    the overflow reads as the exact maximum). :meth:`record` is O(1) and
    cheap: it runs on the streaming thread. Thread-safe reads.
    """

    def __init__(
        self, period_ns: int, miss_threshold_ns: int | None = None, window: int | None = None
    ) -> None:
        self.period_ns = int(period_ns)
        self.miss_threshold_ns = (
            self.period_ns // 2 if miss_threshold_ns is None else int(miss_threshold_ns)
        )
        self.window = max(1, round(1e9 / self.period_ns) if window is None else int(window))
        self.samples = 0
        self.deadline_misses = 0
        self.max_lateness_ns = 0
        self.total_lateness_ns = 0
        self._ring = array("q", bytes(8 * self.window))  # last `window` lateness values [ns]
        self._hist = array("q", bytes(8 * (HISTOGRAM_MAX_US + 1)))  # counts per whole us
        self._lock = threading.Lock()

    def record(self, lateness_ns: int) -> bool:
        """Account one published sample; returns True when it was a miss."""
        lateness_ns = max(0, int(lateness_ns))
        miss = lateness_ns > self.miss_threshold_ns
        us = lateness_ns // 1000
        with self._lock:
            self._ring[self.samples % self.window] = lateness_ns
            self._hist[us if us < HISTOGRAM_MAX_US else HISTOGRAM_MAX_US] += 1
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

    def recent(self) -> LatenessSummary:
        """Percentiles of the last ``window`` samples (exact)."""
        with self._lock:  # copy only (a memcpy): the streaming thread must not wait on a sort
            n = min(self.samples, self.window)
            ring = self._ring[:]
        values = sorted(ring[:n]) if n < self.window else sorted(ring)
        if not values:
            return LatenessSummary(0, 0.0, 0.0, 0.0)
        return LatenessSummary(
            n, _rank(values, 0.50) / 1e3, _rank(values, 0.99) / 1e3, values[-1] / 1e3
        )

    def overall(self) -> LatenessSummary:
        """Percentiles since start, to the histogram's 1 us (the upper edge of the bucket)."""
        import numpy as np

        with self._lock:
            hist = np.frombuffer(self._hist, dtype=np.int64).copy()
            n, max_ns = self.samples, self.max_lateness_ns
        if n == 0:
            return LatenessSummary(0, 0.0, 0.0, 0.0)
        max_us = max_ns / 1e3
        cumulative = np.cumsum(hist)

        def quantile(q: float) -> float:
            need = max(1, int(-(-q * n // 1)))  # ceil(q * n): the rank of the q-quantile
            us = int(np.searchsorted(cumulative, need))
            return min(max_us, float(us + 1)) if us < HISTOGRAM_MAX_US else max_us

        return LatenessSummary(n, quantile(0.50), quantile(0.99), max_us)

    def snapshot(self) -> dict[str, float | int]:
        with self._lock:
            return {
                "samples": self.samples,
                "deadline_misses": self.deadline_misses,
                "max_lateness_us": self.max_lateness_ns / 1000.0,
                "mean_lateness_us": (self.total_lateness_ns / self.samples / 1000.0)
                if self.samples
                else 0.0,
            }


def _rank(sorted_values: list[int], q: float) -> int:
    """The q-quantile of sorted values by rank ceil(q * n) (nearest rank)."""
    n = len(sorted_values)
    return sorted_values[min(n - 1, max(0, int(-(-q * n // 1)) - 1))]
