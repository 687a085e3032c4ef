"""The absolute-deadline schedule (tjd.daemon.schedule) on a fake clock, and the system
clock holding its grid."""

from __future__ import annotations

import random

import pytest
from _fake_clock import FakeClock

from tjd.daemon.schedule import LatenessStats, SystemClock, Ticker

PERIOD = 2_000_000  # 500 Hz


# ----------------------------------------------------------------- schedule


def run(
    ticker: Ticker, clock: FakeClock, stats: LatenessStats, n: int, work=lambda k: None
) -> list:
    ticks = []
    for _ in range(n):
        tick = ticker.wait_next()
        work(tick.k)
        stats.record(clock.monotonic_ns() - tick.deadline_mono_ns)
        ticks.append(tick)
    return ticks


def test_no_drift_with_jittery_wakeups() -> None:
    rng = random.Random(1)
    clock = FakeClock(oversleep=lambda i: rng.randrange(0, PERIOD * 3 // 10))
    start_real = clock.realtime_ns()
    ticker = Ticker(PERIOD, clock)
    stats = LatenessStats(PERIOD)
    ticks = run(ticker, clock, stats, 20_000)
    # Every stamp is exactly start + k * period: jitter never accumulates.
    assert [t.k for t in ticks] == list(range(20_000))
    assert all(t.stamp_ns == start_real + t.k * PERIOD for t in ticks)
    assert ticks[-1].deadline_mono_ns == ticker.start_mono_ns + 19_999 * PERIOD
    # After 40 s of wake-ups up to 0.3 periods late, the clock is still at most 0.3 periods behind.
    assert clock.monotonic_ns() - ticks[-1].deadline_mono_ns < PERIOD * 3 // 10
    assert stats.deadline_misses == 0  # 0.3 periods < the half-period miss threshold
    assert 0 < stats.max_lateness_ns < PERIOD * 3 // 10


def test_stall_is_caught_up_without_skipping_and_counted() -> None:
    clock = FakeClock()
    ticker = Ticker(PERIOD, clock)
    stats = LatenessStats(PERIOD)
    stall_ns = int(5.5 * PERIOD)

    def work(k: int) -> None:
        if k == 100:
            clock.stall(stall_ns)  # publishing sample 100 took 5.5 periods

    ticks = []
    slept = []
    for _ in range(200):
        before = clock.sleeps
        tick = ticker.wait_next()
        slept.append(clock.sleeps > before)
        work(tick.k)
        stats.record(clock.monotonic_ns() - tick.deadline_mono_ns)
        ticks.append(tick)
    ks = [t.k for t in ticks]
    assert ks == list(range(200)), "no sample skipped or duplicated"
    assert len({t.stamp_ns for t in ticks}) == 200
    assert stats.max_lateness_ns == stall_ns
    # Misses: sample 100 (5.5 T), 101 (4.5 T), 102 (3.5), 103 (2.5), 104 (1.5),
    # 105 (0.5 T: not > 0.5 T).
    assert stats.deadline_misses == 5
    assert stats.samples == 200
    # Samples 101..105 were already due after the stall: they went out at once,
    # each counted (never bunched silently); sample 0 was due at the start.
    assert [k for k, s in enumerate(slept) if not s] == [0, 101, 102, 103, 104, 105]


def test_late_start_of_a_deadline_is_not_slept_for() -> None:
    clock = FakeClock()
    ticker = Ticker(PERIOD, clock)
    clock.stall(10 * PERIOD + 1)
    first = [ticker.wait_next() for _ in range(11)]
    assert clock.sleeps == 0
    assert [t.k for t in first] == list(range(11))
    assert ticker.wait_next().k == 11 and clock.sleeps == 1


def test_index_and_stamps() -> None:
    clock = FakeClock()
    ticker = Ticker(PERIOD, clock, start_mono_ns=0, start_real_ns=1_000)
    assert ticker.stamp(3) == 1_000 + 3 * PERIOD
    assert ticker.index_at_or_after(1_000) == 0
    assert ticker.index_at_or_after(1_001) == 1
    assert ticker.index_at_or_after(1_000 + 2 * PERIOD) == 2
    ticker.next_k = 5
    assert ticker.index_at_or_after(0) == 5  # never in the past
    with pytest.raises(ValueError):
        Ticker(0, clock)


def test_lateness_stats_threshold_and_snapshot() -> None:
    stats = LatenessStats(1_000_000)
    assert stats.miss_threshold_ns == 500_000
    assert not stats.record(500_000)
    assert stats.record(500_001)
    stats.record(-5)  # an early wake-up counts as on time
    snap = stats.snapshot()
    assert snap["samples"] == 3 and snap["deadline_misses"] == 1
    assert snap["max_lateness_us"] == pytest.approx(500.001)


def test_system_clock_holds_the_grid() -> None:
    clock = SystemClock()
    period = 1_000_000
    ticker = Ticker(period, clock)
    stats = LatenessStats(period)
    ticks = []
    for _ in range(300):
        tick = ticker.wait_next()
        now = clock.monotonic_ns()
        assert now >= tick.deadline_mono_ns  # never early
        stats.record(now - tick.deadline_mono_ns)
        ticks.append(tick)
    assert [t.stamp_ns - ticks[0].stamp_ns for t in ticks] == [k * period for k in range(300)]
    # No drift: the deadlines themselves are the grid, however late each wake-up was
    # (how late is the machine's business, not this test's).
    assert [t.deadline_mono_ns - ticks[0].deadline_mono_ns for t in ticks] == [
        k * period for k in range(300)
    ]
    assert [t.k for t in ticks] == list(range(ticks[0].k, ticks[0].k + 300))
    with pytest.raises(ValueError):
        SystemClock(spin_ns=500_000)
