"""The optimiser's constraint Jacobians against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tjd import Task
from tjd.core.problem import Problem
from tjd.core.solvers.reduced_rows import constraint_values


@settings(max_examples=30, derandomize=True, deadline=None)
@given(
    st.integers(1, 5),
    st.integers(2, 9),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 0.1]),
    st.booleans(),
    st.booleans(),
    st.booleans(),
)
def test_constraint_jacobian_matches_finite_differences(
    n, m, seed, w_jerk, jerk_limit, position_limits, moving
):
    rng = np.random.default_rng(seed)
    data = {
        "id": "fd",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": rng.uniform(-50, 50, (m, n)).tolist(),
        "limits": {"velocity": [50.0] * n, "acceleration": [60.0] * n},
        "weights": {"time": 1.0, "jerk": w_jerk},
        "min_interval": 0.01,
    }
    if jerk_limit:
        data["limits"]["jerk"] = [300.0] * n
    if position_limits:
        data["limits"].update(position_min=[-60.0] * n, position_max=[60.0] * n)
    if moving:
        data["start"] = {
            "velocity": rng.uniform(-10, 10, n).tolist(),
            "acceleration": rng.uniform(-10, 10, n).tolist(),
        }
    problem = Problem(Task.from_dict(data))
    h = problem.initial_guess() * rng.uniform(0.8, 1.6, m + 1) + 0.1
    ref = rng.uniform(1, 5, n)
    s = rng.uniform(20, 80, n) if w_jerk > 0 else None

    def g_at(h, s):
        return constraint_values(problem, h, s, jerk_ref=ref).values

    full = constraint_values(problem, h, s, jerk_ref=ref, derivatives=True)
    dg_dh, dg_ds = full.d_dh, full.d_ds
    eps = 1e-7
    for i in range(h.size):
        hp, hm = h.copy(), h.copy()
        hp[i] += eps
        hm[i] -= eps
        fd = (g_at(hp, s) - g_at(hm, s)) / (2 * eps)
        # Position extremes switch candidates at kinks: compare where smooth.
        ok = np.abs(fd - dg_dh[:, i]) <= 1e-4 * np.maximum(1.0, np.abs(fd))
        assert ok.mean() > 0.99 if position_limits else ok.all(), f"d g / d h_{i}"
    if s is not None:
        for j in range(n):
            sp, sm = s.copy(), s.copy()
            sp[j] += eps
            sm[j] -= eps
            fd = (g_at(h, sp) - g_at(h, sm)) / (2 * eps)
            np.testing.assert_allclose(dg_ds[:, j], fd, atol=1e-5)


def test_initial_guess_covers_every_joint_and_scaling_makes_it_tight():
    data = {
        "id": "g",
        "joints": ["a", "b"],
        "waypoints": [[0, 0], [10, 1], [10, 30], [0, 0]],
        "limits": {"velocity": [5, 5], "acceleration": [10, 10], "jerk": [50, 50]},
    }
    problem = Problem(Task.from_dict(data))
    h = problem.initial_guess()
    assert h.shape == (5,) and np.all(h > 0)
    scaled = problem.scale_to_feasible(h)
    assert problem.evaluate(scaled).violation == pytest.approx(0.0, abs=1e-9)
