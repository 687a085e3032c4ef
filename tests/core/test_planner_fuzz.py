"""Seeded fuzz of tjd.plan over explicit categories: what every answer must satisfy.

Categories, not random draws: rest or moving start, with or without position
limits that hug the waypoints, 1 / 3 / 7 joints, two seeds each; the seed
draws the waypoints (some steps zero), the limits and the weights. Found
this way (session 8): free knots worse than k = 0 and a VerificationError
out of tjd.plan at a short gap, and position-limited tasks minutes long.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import tjd
from tjd.core.solution import SolutionStatus

BUDGET_MS = 10_000.0  # the default cap; no case comes near it
CASES = list(itertools.product((False, True), (False, True), (1, 3, 7), (0, 1)))


def fuzz_task(moving: bool, limited: bool, n_joints: int, seed: int) -> dict:
    rng = np.random.default_rng([seed, n_joints, moving, limited, 8])
    n_waypoints = int(rng.integers(3, 9))
    steps = rng.uniform(-60.0, 60.0, (n_waypoints - 1, n_joints))
    steps[rng.random(steps.shape) < 0.1] = 0.0  # a joint that stays put for a step
    start = rng.uniform(-30.0, 30.0, (1, n_joints))
    waypoints = np.vstack([start, start + np.cumsum(steps, axis=0)])
    velocity, acceleration = rng.uniform(20, 200, n_joints), rng.uniform(30, 500, n_joints)
    limits = {
        "velocity": velocity.round(3).tolist(),
        "acceleration": acceleration.round(3).tolist(),
        "jerk": rng.uniform(100, 3000, n_joints).round(3).tolist(),
    }
    if limited:
        margin = rng.uniform(0.5, 20.0, n_joints)
        limits["position_min"] = (waypoints.min(axis=0) - margin).round(3).tolist()
        limits["position_max"] = (waypoints.max(axis=0) + margin).round(3).tolist()
    task = {
        "id": f"fuzz-{'moving' if moving else 'rest'}-{'pos' if limited else 'free'}-"
        f"n{n_joints}-s{seed}",
        "joints": [f"j{i}" for i in range(n_joints)],
        "waypoints": waypoints.round(4).tolist(),
        "limits": limits,
        "weights": {"time": 1.0, "jerk": float(rng.choice([0.0, 0.02, 0.3]))},
        "min_interval": float(rng.choice([0.01, 0.05])),
        "budget_ms": BUDGET_MS,
    }
    if moving:
        task["start"] = {
            "velocity": (velocity * rng.uniform(-0.7, 0.7, n_joints)).round(3).tolist(),
            "acceleration": (acceleration * rng.uniform(-0.5, 0.5, n_joints)).round(3).tolist(),
        }
    return task


def _bytes(solution: tjd.Solution) -> str:
    return json.dumps({**solution.to_dict(), "solve_ms": 0.0}, sort_keys=True)


@pytest.mark.parametrize(("moving", "limited", "n_joints", "seed"), CASES)
def test_every_answer_is_verified_deterministic_and_never_worse_with_free_knots(
    moving, limited, n_joints, seed
):
    task = fuzz_task(moving, limited, n_joints, seed)
    sol = tjd.plan(task)  # raises nothing: an error is an answer
    if moving or limited:  # the optimisers may stop short, or nothing meets the limits
        assert sol.status in (SolutionStatus.OPTIMAL, SolutionStatus.FEASIBLE, "infeasible")
    else:  # rest to rest without position limits: always feasible, and solved here
        assert sol.status == SolutionStatus.OPTIMAL, sol.error
    if sol.status != SolutionStatus.OPTIMAL:
        return  # (an unconverged answer may depend on the machine's speed)
    assert _bytes(tjd.plan(task)) == _bytes(sol)
    parsed = tjd.Task.from_dict(task)
    tjd.core.verify.dense_check(sol.trajectory(), parsed, samples_per_interval=50)
    for k in (1, 2):
        refined = tjd.plan(dict(task, free_knots=k))
        assert refined.ok and refined.objective <= sol.objective * (1 + 1e-12)
