"""The spline model: knots hit, C2, end states, paper reference values, scaling law."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tjd.core.spline import dense_knot_accelerations, evaluate_knots
from tjd.core.trajectory import Trajectory
from tjd.errors import ErrorCode, InputError, TjdError

PAPER_Q = np.array([[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]], dtype=float)


@pytest.mark.parametrize(
    "h, j1, j3",
    [
        ([0.6017, 1.6992, 1.4349, 1.2623, 1.0895], 29.94, 50.74),
        ([1.0301, 2.9256, 2.3687, 1.9771, 1.4761], 10.23, 10.24),
    ],
)
def test_paper_joint_1_and_3_peak_jerks(h, j1, j3):
    ks = evaluate_knots(np.array(h), PAPER_Q)
    peak = np.abs(ks.jerk).max(axis=0)
    assert peak[0] == pytest.approx(j1, abs=0.006)
    assert peak[2] == pytest.approx(j3, abs=0.006)


def test_paper_0_02_solution_is_infeasible_in_its_own_model():
    # docs/errata.md: joint 2 peak acceleration 96.6 deg/s^2 > 75, jerk 131.9.
    ks = evaluate_knots(np.array([0.6017, 1.6992, 1.4349, 1.2623, 1.0895]), PAPER_Q)
    assert np.abs(ks.acceleration[:, 1]).max() == pytest.approx(96.6, abs=0.05)
    assert np.abs(ks.jerk[:, 1]).max() == pytest.approx(131.9, abs=0.05)


cases = st.tuples(st.integers(1, 7), st.integers(2, 30), st.integers(0, 2**32 - 1), st.booleans())


def random_case(n, m, seed, moving):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-100, 100, (m, n))
    h = rng.uniform(0.05, 3.0, m + 1)
    bc = [rng.normal(0, 5, n) if moving else None for _ in range(4)]
    return q, h, bc


@settings(max_examples=60, derandomize=True, deadline=None)
@given(cases)
def test_knots_hit_c2_and_end_states(case):
    q, h, bc = random_case(*case)
    ks = evaluate_knots(h, q, *bc)
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    m = q.shape[0]
    scale = max(1.0, np.abs(q).max())
    knots_of_waypoints = np.r_[0, np.arange(2, m), m + 1]
    np.testing.assert_allclose(traj.positions[knots_of_waypoints], q, atol=1e-9 * scale)
    # Evaluate each piece just left of each knot: position, velocity and
    # acceleration must meet the next piece (C2).
    t = traj.knot_times
    left = traj.evaluate(t[1:-1] - 1e-9)
    right = traj.evaluate(t[1:-1] + 1e-9)
    for lv, rv in zip(left, right, strict=True):
        np.testing.assert_allclose(lv, rv, atol=1e-5 * scale)
    zeros = np.zeros(q.shape[1])
    v_s, a_s, v_e, a_e = (zeros if b is None else b for b in bc)
    _, v0, a0 = traj.evaluate(0.0)
    np.testing.assert_allclose(v0, v_s, atol=1e-9 * scale)
    np.testing.assert_allclose(a0, a_s, atol=1e-9 * scale)
    end_pos, end_vel, end_acc = traj.evaluate(traj.duration)
    np.testing.assert_allclose(end_pos, q[-1], atol=1e-8 * scale)
    np.testing.assert_allclose(end_vel, v_e, atol=1e-7 * scale)
    np.testing.assert_allclose(end_acc, a_e, atol=1e-7 * scale)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(cases)
def test_banded_solve_agrees_with_dense(case):
    q, h, bc = random_case(*case)
    ks = evaluate_knots(h, q, *bc)
    p_dense, a_dense = dense_knot_accelerations(h, q, *bc)
    scale = max(1.0, np.abs(ks.acceleration).max())
    np.testing.assert_allclose(ks.acceleration, a_dense, atol=1e-8 * scale)
    np.testing.assert_allclose(ks.position, p_dense, atol=1e-8 * max(1.0, np.abs(q).max()))


@settings(max_examples=40, derandomize=True, deadline=None)
@given(cases, st.floats(0.2, 5.0))
def test_scaling_law(case, c):
    n, m, seed, _ = case
    q, h, _ = random_case(n, m, seed, False)
    a = evaluate_knots(h, q)
    b = evaluate_knots(c * h, q)
    np.testing.assert_allclose(b.position, a.position, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(b.velocity, a.velocity / c, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(b.acceleration, a.acceleration / c**2, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(b.jerk, a.jerk / c**3, rtol=1e-7, atol=1e-9)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(cases)
def test_sensitivities_match_finite_differences(case):
    q, h, bc = random_case(*case)
    ks = evaluate_knots(h, q, *bc, derivatives=True)
    s = ks.sensitivities
    eps = 1e-6
    for i in range(h.size):
        hp, hm = h.copy(), h.copy()
        hp[i] += eps
        hm[i] -= eps
        up, down = evaluate_knots(hp, q, *bc), evaluate_knots(hm, q, *bc)
        for name in ("position", "velocity", "acceleration", "jerk"):
            fd = (getattr(up, name) - getattr(down, name)) / (2 * eps)
            an = getattr(s, name)[:, i]
            scale = max(1.0, np.abs(fd).max())
            np.testing.assert_allclose(an, fd, atol=2e-5 * scale, err_msg=f"d {name} / d h_{i}")


def test_trajectory_peaks_are_exact_against_dense_sampling():
    rng = np.random.default_rng(3)
    q = rng.uniform(-50, 50, (6, 4))
    ks = evaluate_knots(rng.uniform(0.2, 2.0, 7), q)
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    peaks = traj.peaks()
    t = np.union1d(np.linspace(0, traj.duration, 200_001), traj.knot_times)
    pos, vel, acc = traj.evaluate(t)
    np.testing.assert_allclose(peaks["velocity"], np.abs(vel).max(axis=0), rtol=1e-6)
    np.testing.assert_allclose(peaks["acceleration"], np.abs(acc).max(axis=0), rtol=1e-9)
    np.testing.assert_allclose(peaks["position_max"], pos.max(axis=0), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(peaks["position_min"], pos.min(axis=0), rtol=1e-6, atol=1e-6)
    # the exact peaks are never below what sampling sees
    assert np.all(np.asarray(peaks["velocity"]) >= np.abs(vel).max(axis=0) - 1e-12)


def test_evaluate_holds_outside_and_samples_include_end():
    ks = evaluate_knots(np.array([0.5, 1.0, 0.5]), np.array([[0.0], [1.0]]))
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    p, v, a = traj.evaluate(traj.duration + 1.0)
    assert p[0] == pytest.approx(1.0) and v[0] == pytest.approx(0.0, abs=1e-12) and a[0] == 0.0
    times, pos, _, _ = traj.sample(100.0)
    assert times[0] == 0.0 and times[-1] == pytest.approx(traj.duration)
    assert pos.shape == (times.size, 1)
    assert traj.jerk(-1.0)[0] == 0.0


def test_states_and_samples_are_named_and_bad_arguments_are_tjd_errors():
    ks = evaluate_knots(np.array([0.5, 1.0, 0.5]), np.array([[0.0], [1.0]]))
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    at_end = traj.evaluate(traj.duration)
    assert at_end.position[0] == pytest.approx(1.0) and at_end.velocity[0] == pytest.approx(0.0)
    samples = traj.sample(50.0)
    assert samples.times[-1] == pytest.approx(traj.duration)
    np.testing.assert_array_equal(samples.acceleration, traj.evaluate(samples.times).acceleration)
    with pytest.raises(TjdError, match="rate_hz must be > 0, got 0"):
        traj.sample(0.0)
    with pytest.raises(InputError, match="strictly increasing") as info:
        Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 1)), np.zeros((3, 1)))
    assert info.value.code is ErrorCode.INVALID_VALUE and isinstance(info.value, ValueError)
