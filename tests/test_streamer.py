"""The setpoint streamer's pure parts: the absolute-deadline schedule (fake clock)
and the execution timeline (queue, replace, hold, start_mismatch)."""

from __future__ import annotations

import random

import numpy as np
import pytest

from tjd.core.trajectory import Trajectory
from tjd.daemon.executor import Executor, ScalarEvaluator
from tjd.daemon.schedule import LatenessStats, SystemClock, Ticker
from tjd.errors import InputError

PERIOD = 2_000_000  # 500 Hz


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


# ----------------------------------------------------------------- executor


def line(p0, p1, duration: float) -> Trajectory:
    """A rest-to-rest cubic-spline motion from p0 to p1 (shape (N,)) over ``duration`` [s]."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    # Four knots with accelerations chosen so that both end velocities are 0
    # (a natural 'S' profile): solved from the trajectory's own velocity formula.
    t = np.array([0.0, duration / 3, 2 * duration / 3, duration])
    pos = np.stack([p0, p0 + (p1 - p0) / 6, p0 + 5 * (p1 - p0) / 6, p1])
    h = duration / 3
    # v0 = slope0 - h (a0/3 + a1/6) = 0 with a0 = 0 -> a1 = 6 slope0 / h; symmetric a2 = -a1.
    slope0 = (pos[1] - pos[0]) / h
    a1 = 6 * slope0 / h
    acc = np.stack([np.zeros_like(p0), a1, -a1, np.zeros_like(p0)])
    traj = Trajectory(t, pos, acc)
    assert np.allclose(traj.velocities[0], 0) and np.allclose(traj.velocities[-1], 0, atol=1e-9)
    return traj


J = ("a", "b")


def test_nothing_before_the_first_task_then_hold_after_it() -> None:
    ex = Executor(PERIOD, 0)
    assert ex.sample(0) is None and ex.state == "idle"
    traj = line([0, 0], [1, 2], 0.1)  # 50 samples long
    seg = ex.enqueue("t1", J, traj)
    assert seg.start_k == 1 and seg.start_stamp_ns == PERIOD
    assert seg.last_k == 1 + 50  # t = 0.1 exactly is the last, end-state sample
    values = [ex.sample(k) for k in range(1, 60)]
    moving = [v for v in values if v.task_id == "t1"]
    assert len(moving) == 51
    for v in moving:
        t = (v.stamp_ns - seg.start_stamp_ns) / 1e9
        assert v.t == t
        p, vel, acc = traj.evaluate(t)
        assert (
            np.array_equal(v.position, p)
            and np.array_equal(v.velocity, vel)
            and np.array_equal(v.acceleration, acc)
        )
    assert np.array_equal(moving[-1].position, [1, 2])
    held = [v for v in values if v.task_id is None]
    assert held and all(v.t is None and np.array_equal(v.position, [1, 2]) for v in held)
    assert all(v.velocity == [0.0, 0.0] and v.acceleration == [0.0, 0.0] for v in held)
    assert ex.completed == 1 and ex.state == "idle"


def test_queue_continues_where_the_last_one_ends_and_checks_the_start() -> None:
    ex = Executor(PERIOD, 0, start_tolerance=1e-6)
    a = ex.enqueue("a", J, line([0, 0], [1, 1], 0.05))
    b = ex.enqueue("b", J, line([1, 1], [2, 0], 0.05))
    assert b.start_k == a.last_k + 1
    assert ex.queued_count == 1
    with pytest.raises(InputError) as info:
        ex.enqueue("c", J, line([1, 1], [0, 0], 0.05))  # starts at a's end, not b's
    assert info.value.code == "start_mismatch" and info.value.path == "/waypoints/0"
    with pytest.raises(InputError) as info:
        ex.enqueue("d", ("x", "y"), line([2, 0], [0, 0], 0.05))
    assert info.value.code == "start_mismatch" and info.value.path == "/joints"
    ex.enqueue("e", J, line([2, 0 + 5e-7], [0, 0], 0.05))  # within the tolerance
    ids = [ex.sample(k).task_id for k in range(200)]
    assert ids.index("b") == ids.index("a") + a.last_k - a.start_k + 1
    assert list(dict.fromkeys(ids)) == ["a", "b", "e", None]
    assert ex.completed == 3


def test_initial_position_defines_the_start() -> None:
    ex = Executor(PERIOD, 0, initial_position=[5.0, 5.0])
    assert ex.check_start(J, np.array([5.0, 5.0])) is None
    err = ex.check_start(J, np.array([5.0, 4.0]))
    assert err is not None and err.code == "start_mismatch" and "joint 1" in err.message
    assert ex.check_start(("a",), np.array([5.0])).path == "/waypoints/0"


def test_silent_idle_publishes_nothing() -> None:
    ex = Executor(PERIOD, 0, idle="silent")
    ex.enqueue("a", J, line([0, 0], [1, 1], 0.02))
    out = [ex.sample(k) for k in range(30)]
    assert [v is None for v in out].count(False) == 11
    assert out[-1] is None


def test_replace_switches_at_the_hand_over_without_a_jump() -> None:
    ex = Executor(PERIOD, 1_000)
    a = ex.enqueue("a", J, line([0, 0], [10, -10], 1.0))
    queued = ex.enqueue("q", J, line([10, -10], [0, 0], 1.0))
    for k in range(100):
        ex.sample(k)
    ho = ex.hand_over(ex.stamp(100) + 50_000_000)  # 50 ms ahead -> sample 125
    assert ho.k == 125 and ho.stamp_ns == ex.stamp(125)
    t_h = (ho.stamp_ns - a.start_stamp_ns) / 1e9
    p, v, acc = a.trajectory.evaluate(t_h)
    assert (
        np.array_equal(ho.position, p)
        and np.array_equal(ho.velocity, v)
        and np.array_equal(ho.acceleration, acc)
    )
    assert np.abs(ho.velocity).max() > 1  # mid-motion

    # A new motion starting exactly in that state: a quintic-free trick is to
    # reuse the old trajectory shifted in time, whose state at 0 is the state at t_h.
    knots = a.trajectory.knot_times
    i = int(np.searchsorted(knots, t_h))
    times = np.concatenate([[t_h], knots[i:]]) - t_h
    pos, _, accs = a.trajectory.evaluate(np.concatenate([[t_h], knots[i:]]))
    new = Trajectory(times, pos, accs)
    assert np.allclose(new.evaluate(0.0)[1], ho.velocity)

    with pytest.raises(InputError) as info:
        ex.replace("late", J, new, 99)
    assert info.value.code == "busy"
    with pytest.raises(InputError) as info:
        ex.replace("stale", J, new, ho.k, version=ho.version - 1)
    assert info.value.code == "busy"
    seg, dropped = ex.replace("r", J, new, ho.k, version=ho.version)
    assert dropped == ["q"] and seg.start_k == 125 and seg.start_stamp_ns == ho.stamp_ns
    assert queued.task_id in ex.dropped
    samples = [ex.sample(k) for k in range(100, 125 + seg.last_k - seg.start_k + 5)]
    before, after = samples[24], samples[25]
    assert before.task_id == "a" and after.task_id == "r" and after.t == 0.0
    assert (
        np.allclose(after.position, p)
        and np.allclose(after.velocity, v)
        and np.allclose(after.acceleration, acc)
    )
    dt = PERIOD / 1e9
    assert np.all(
        np.abs(np.subtract(after.position, before.position)) <= np.abs(v) * dt * 1.5 + 1e-9
    )
    assert ex.completed == 1  # 'a' was cut (not completed), 'r' ran to its end
    assert samples[-1].task_id is None and np.allclose(samples[-1].position, [10, -10])


def test_scalar_evaluator_is_bit_identical_to_trajectory_evaluate() -> None:
    rng = np.random.default_rng(7)
    times = np.cumsum(np.concatenate([[0.0], rng.uniform(0.01, 0.5, 9)]))
    traj = Trajectory(times, rng.normal(size=(10, 4)) * 50, rng.normal(size=(10, 4)) * 100)
    ev = ScalarEvaluator(traj)
    samples = np.concatenate(
        [rng.uniform(-0.1, traj.duration + 0.1, 3000), times, [0.0, traj.duration, -1.0, 1e9]]
    )
    for t in samples:
        p, v, a = traj.evaluate(float(t))
        fp, fv, fa = ev(float(t))
        assert np.array_equal(p, fp) and np.array_equal(v, fv) and np.array_equal(a, fa), t


def test_hand_over_when_idle_holds_the_position() -> None:
    ex = Executor(PERIOD, 0)
    ex.enqueue("a", J, line([0, 0], [1, 1], 0.01))
    for k in range(20):
        ex.sample(k)
    ho = ex.hand_over(ex.stamp(20) + 10_000_000)
    assert np.array_equal(ho.position, [1, 1]) and not ho.velocity.any() and ho.joints == J
    empty = Executor(PERIOD, 0)
    assert empty.hand_over(0).position is None
