"""A fake clock for the setpoint stream's tests (tests/daemon): time moves only when told."""

from __future__ import annotations

__all__ = ["FakeClock"]


class FakeClock:
    """Monotonic and realtime clocks in [ns]; sleeping jumps time forward.

    ``oversleep(k)`` gives the wake-up delay after the deadline for the k-th
    sleep; ``stall(ns)`` makes time jump as if the thread had been descheduled.
    """

    def __init__(
        self,
        mono: int = 10_000_000_000,
        real: int = 1_765_000_000_123_456_789,
        oversleep=lambda i: 0,
    ) -> None:
        self.mono = mono
        self.real_offset = real - mono
        self.oversleep = oversleep
        self.sleeps = 0

    def monotonic_ns(self) -> int:
        return self.mono

    def realtime_ns(self) -> int:
        return self.mono + self.real_offset

    def sleep_until(self, deadline: int) -> None:
        assert deadline > self.mono, "sleep_until must only be called for a deadline in the future"
        self.mono = deadline + int(self.oversleep(self.sleeps))
        self.sleeps += 1

    def stall(self, ns: int) -> None:
        self.mono += ns
