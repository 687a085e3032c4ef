"""Large plans from a moving start: they begin at the rest-to-rest problem's local start."""

from __future__ import annotations

import numpy as np

import tjd
from tjd import Task
from tjd.core.problem import Problem
from tjd.core.solvers.simultaneous import solve_simultaneous
from tjd.core.solvers.structure import Backend, structure_key

# tools/same_answers.py's random-1 (N = 5, M = 12, weights 1 / 0.5, from a moving start):
# from one uniform factor of the scaled guess the interior point converged, in 30
# iterations, to a local optimum at 128.32; from the rest problem's local start, 16
# iterations, to 68.41.
MOVING = {
    "id": "moving-n5-m12",
    "joints": ["j1", "j2", "j3", "j4", "j5"],
    "waypoints": [
        [7.2848, 20.613, 18.0941, 3.5859, -0.0104],
        [27.6625, -7.2929, 33.5105, 19.7304, -20.8623],
        [21.7332, 20.3972, 8.5226, -17.7403, -12.916],
        [-7.3248, 39.2755, 10.9583, -54.9302, -36.7838],
        [29.1145, 6.5042, 27.7005, -89.0071, -14.1622],
        [30.3522, 12.1473, -0.3249, -92.4435, -51.3009],
        [41.3905, 50.0889, 13.4147, -102.3691, -26.6269],
        [24.8243, 32.2515, 26.9499, -128.0414, -24.1072],
        [54.2895, 51.1141, 56.4899, -97.4215, -50.2514],
        [22.5156, 39.868, 79.604, -123.2256, -80.4363],
        [59.3514, 48.4552, 93.7866, -106.4508, -83.4138],
        [55.6155, 53.2126, 127.6481, -88.1861, -114.9287],
    ],
    "limits": {"velocity": [100.0] * 5, "acceleration": [150.0] * 5, "jerk": [600.0] * 5},
    "weights": {"time": 1.0, "jerk": 0.5},
    "start": {
        "velocity": [24.5572, -25.667, -3.0266, 24.054, -6.3837],
        "acceleration": [-23.1849, -17.5281, 42.4531, -36.4922, -28.8238],
    },
    "budget_ms": 10_000.0,  # the default cap; the plan takes well under a second
}


def test_the_rest_problem_keeps_waypoints_and_limits_and_rests():
    problem = Problem(Task.from_dict(MOVING))
    rest = problem.at_rest()
    assert rest.rests_at_ends and not problem.rests_at_ends  # the original is untouched
    np.testing.assert_array_equal(rest.waypoints, problem.waypoints)
    assert rest.limits == problem.limits and rest.weights == problem.weights
    h = rest.first_start().intervals
    states = rest.states(h)
    for end in (0, -1):
        np.testing.assert_allclose(states.velocity[end], 0.0, atol=1e-9)
        np.testing.assert_allclose(states.acceleration[end], 0.0, atol=1e-9)
    assert rest.evaluate(h).feasible  # the scaling law holds at rest
    np.testing.assert_allclose(problem.states(h).velocity[0], MOVING["start"]["velocity"])


def test_a_large_moving_start_reaches_the_best_of_many_starts():
    task = Task.from_dict(MOVING)
    problem = Problem(task)
    assert structure_key(problem).backend is Backend.INTERIOR  # a large shape
    sol = tjd.plan(task)
    assert sol.status == "optimal"
    rng = np.random.default_rng(7)
    base = problem.first_start().intervals
    best = np.inf
    for _ in range(8):  # seeded random starts around the uniformly scaled guess
        result = solve_simultaneous(problem, base * rng.uniform(0.5, 2.0, base.size))
        if result.best_feasible is not None:
            best = min(best, result.best_objective)
    assert np.isfinite(best) and sol.objective <= best * (1 + 1e-6)
