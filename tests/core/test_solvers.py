"""The structured solver (tjd.core.solvers.simultaneous) against the reduced one, and its contracts.

Optimality is shown, not assumed: on seeded random tasks the sparse
formulation reaches the reduced formulation's optimum (SLSQP from many
starts); at M = 30 (the interior-point backend) the two agree as well, which is the
certificate that the large-problem path solves the same problem.
"""

from __future__ import annotations

import numpy as np
import pytest

import tjd
from tjd import Task
from tjd.core.problem import Problem
from tjd.core.solvers.reduced import reduced_optimum as sqp_reduced_optimum
from tjd.core.solvers.simultaneous import Backend, quantised, solve_simultaneous, structure_key
from tjd.core.verify import dense_check, verify_trajectory

BUDGET_MS = 60_000.0  # no test here may run out of budget, however slow the machine


def random_task(
    n_joints: int,
    n_waypoints: int,
    seed: int,
    jerk_weight: float = 0.02,
    jerk_limit: float | None = 600.0,
) -> Task:
    rng = np.random.default_rng([seed, n_joints, n_waypoints])
    start = rng.uniform(-30.0, 30.0, size=(1, n_joints))
    waypoints = np.vstack(
        [
            start,
            start + np.cumsum(rng.uniform(-40.0, 40.0, size=(n_waypoints - 1, n_joints)), axis=0),
        ]
    )
    limits = {"velocity": [100.0] * n_joints, "acceleration": [150.0] * n_joints}
    if jerk_limit is not None:
        limits["jerk"] = [jerk_limit] * n_joints
    return Task.from_dict(
        {
            "id": f"r{seed}",
            "joints": [f"j{i}" for i in range(n_joints)],
            "waypoints": waypoints.round(4).tolist(),
            "limits": limits,
            "weights": {"time": 1.0, "jerk": jerk_weight},
            "min_interval": 0.01,
            "budget_ms": BUDGET_MS,
        },
        tjd.TaskDefaults(max_budget_ms=BUDGET_MS),
    )


def reduced_optimum(task: Task, starts: int = 8, seed: int = 3) -> float:
    return sqp_reduced_optimum(Problem(task), starts, seed)


# Explicit cases, not drawn: each backend, with and without a jerk weight or a jerk limit.
CASES = [
    (1, 3, 0, 0.02, 600.0),
    (2, 4, 1, 0.0, 600.0),
    (3, 5, 2, 0.1, None),
    (3, 6, 3, 0.02, 600.0),
    (4, 8, 4, 0.05, 600.0),
    (6, 6, 5, 0.0, 600.0),
    (7, 10, 6, 0.02, 600.0),
]


@pytest.mark.parametrize("n_joints, n_waypoints, seed, jerk_weight, jerk_limit", CASES)
def test_reaches_the_reduced_optimum(n_joints, n_waypoints, seed, jerk_weight, jerk_limit):
    task = random_task(n_joints, n_waypoints, seed, jerk_weight, jerk_limit)
    sol = tjd.plan(task)
    assert sol.status == "optimal"
    verify_trajectory(sol.trajectory(), task)
    dense_check(sol.trajectory(), task, samples_per_interval=80)
    assert sol.objective <= reduced_optimum(task) * (1 + 1e-7)


def test_large_problem_backend_agrees_with_the_reduced_optimum():
    # M = 30, N = 3: the interior-point backend; the certificate for large problems.
    task = random_task(3, 30, 11)
    assert structure_key(Problem(task)).backend is Backend.INTERIOR
    sol = tjd.plan(task)
    assert sol.status == "optimal"
    verify_trajectory(sol.trajectory(), task)
    reference = reduced_optimum(task, starts=2)
    assert sol.objective == pytest.approx(reference, rel=1e-6) or sol.objective < reference


def test_moving_start_and_end_states_are_met_exactly():
    task = random_task(3, 5, 7).with_changes(
        start=tjd.BoundaryState(np.array([20.0, -15.0, 5.0]), np.array([10.0, 0.0, -20.0])),
        end=tjd.BoundaryState(np.array([-5.0, 0.0, 10.0]), np.zeros(3)),
    )
    problem = Problem(task)
    guess = problem.initial_guess()
    result = solve_simultaneous(problem, guess * max(problem.scale_factor(guess), 1.0))
    assert result.converged and result.best_feasible is not None
    sol = tjd.plan(task)
    assert sol.ok
    traj = sol.trajectory()
    _, v0, a0 = traj.evaluate(0.0)
    np.testing.assert_allclose(v0, [20.0, -15.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(a0, [10.0, 0.0, -20.0], atol=1e-9)
    dense_check(traj, task)


def test_same_bytes_whatever_ran_before():
    # qpOASES hot-starts from the previous solve; the answer must not depend on it.
    task, other = random_task(3, 5, 21), random_task(3, 5, 22)
    first = tjd.plan(task).to_dict() | {"solve_ms": 0}
    tjd.plan(other)
    tjd.plan(other.with_changes(weights=tjd.Weights(1.0, 0.3)))
    assert tjd.plan(task).to_dict() | {"solve_ms": 0} == first


def test_quantised_rounds_to_33_bits():
    h = np.array([0.1, 1.0 / 3.0, 7.25, 1234.5678])
    q = quantised(h)
    assert np.all(np.abs(q - h) <= h * 2.0**-33)
    np.testing.assert_array_equal(quantised(q), q)
    np.testing.assert_array_equal(quantised(q * (1 + 2e-16)), q)


def test_a_deadline_in_the_past_still_gives_a_feasible_verified_answer():
    task = random_task(7, 40, 5)
    sol = tjd.plan(task, budget_ms=0.001)
    assert sol.status == "feasible"
    verify_trajectory(sol.trajectory(), task)


# --------------------------------------------------------------------------- #
# the local-scaling start of the interior-point path (tjd.core.solvers.start)


@pytest.mark.parametrize(
    "n_joints, n_waypoints, seed, jerk_weight, jerk_limit",
    [(7, 30, 0, 0.02, 600.0), (3, 40, 1, 0.0, 600.0), (5, 25, 2, 0.1, None), (1, 12, 3, 0.0, None)],
)
def test_local_start_is_feasible_and_never_worse(
    n_joints, n_waypoints, seed, jerk_weight, jerk_limit
):
    from tjd.core.solvers.start import START_BACKOFF, local_start

    problem = Problem(random_task(n_joints, n_waypoints, seed, jerk_weight, jerk_limit))
    guess = problem.initial_guess()
    h0 = problem.scale_to_best(guess, tight=problem.scale_to_feasible(guess))
    start, best, best_f = local_start(problem, h0)
    ev = problem.evaluate(best)
    assert ev.feasible and ev.objective == best_f
    assert best_f <= problem.evaluate(h0).objective
    np.testing.assert_array_equal(start, best * START_BACKOFF)
    again = local_start(problem, h0)  # pure numpy: the same bytes
    np.testing.assert_array_equal(again[0], start)


def test_local_start_improves_a_long_path():
    # N = 7, M = 60: the paper's guess, scaled uniformly, is far from the
    # optimum; rescaling each interval by its own limit gets much closer.
    from tjd.core.solvers.start import local_start

    problem = Problem(random_task(7, 60, 0))
    guess = problem.initial_guess()
    h0 = problem.scale_to_best(guess, tight=problem.scale_to_feasible(guess))
    _, _, best_f = local_start(problem, h0)
    assert best_f < 0.97 * problem.evaluate(h0).objective


def test_interior_path_from_the_local_start_reaches_the_reduced_optimum():
    # The planner's large-problem path (the interior point from the local start) against
    # SLSQP from many starts: the same optimum.
    task = random_task(4, 12, 5)
    assert structure_key(Problem(task)).backend is Backend.INTERIOR
    sol = tjd.plan(task)
    assert sol.status == "optimal"
    reference = reduced_optimum(task)
    assert sol.objective <= reference * (1 + 1e-7)
    verify_trajectory(sol.trajectory(), task)
