"""The execution timeline (tjd.daemon.executor): queue, replace, hold, start_mismatch."""

from __future__ import annotations

import numpy as np
import pytest

from tjd.core.trajectory import Trajectory
from tjd.daemon.executor import Executor, ScalarEvaluator
from tjd.errors import InputError

PERIOD = 2_000_000  # 500 Hz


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
    ex.enqueue("q", J, line([10, -10], [0, 0], 1.0))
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
