"""Tests of method ``ga`` (tjd/core/solvers/ga.py): reproducibility, feasibility, quality,
deadline."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import PAPER_TASK

import tjd
from tjd.core import problem as problem_module
from tjd.core.problem import Problem
from tjd.core.solvers.ga import GaResult, solve_ga
from tjd.core.task import Task
from tjd.core.verify import dense_check, verify_trajectory
from tjd.errors import InputError

# The paper's task (§5, Tables 1-2) as shipped in configs/paper-3dof.yaml.
PAPER = {**PAPER_TASK, "id": "paper-3dof", "budget_ms": 10_000}


def paper(ratio: float = 0.02, **changes) -> dict:
    task = dict(PAPER, weights={"time": 1.0, "jerk": ratio})
    task.update(changes)
    return task


def problem_of(task: dict) -> Problem:
    return Problem(Task.from_dict(task))


def random_task(seed: int) -> dict:
    """A seeded random rest-to-rest task with N in 1..4 joints and M in 2..8 waypoints."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    m = int(rng.integers(2, 9))
    return {
        "id": f"random-{seed}",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": rng.uniform(-90.0, 90.0, size=(m, n)).round(3).tolist(),
        "limits": {
            "velocity": rng.uniform(50.0, 150.0, n).round(2).tolist(),
            "acceleration": rng.uniform(50.0, 150.0, n).round(2).tolist(),
            "jerk": rng.uniform(200.0, 600.0, n).round(1).tolist(),
        },
        "weights": {"time": 1.0, "jerk": float(rng.choice([0.0, 0.02, 0.1, 0.3]))},
        "min_interval": 0.05,
        "budget_ms": 10_000,
    }


def assert_feasible(problem: Problem, h: np.ndarray) -> None:
    ev = problem.evaluate(h)
    assert ev.feasible, f"violation {ev.violation}"
    assert np.all(h >= problem.min_interval)


@pytest.fixture(scope="module")
def paper_runs() -> dict[int, GaResult]:
    """GA on the paper task (ratio 0.02) for seeds 0, 1 and 0 again."""
    problem = problem_of(paper())
    return {
        key: solve_ga(problem, seed=seed, deadline=None) for key, seed in ((0, 0), (1, 1), (2, 0))
    }


# --------------------------------------------------------------------------- #
# reproducibility


def test_same_seed_same_result_bit_for_bit(paper_runs):
    a, b = paper_runs[0], paper_runs[2]
    assert a.intervals is not None and b.intervals is not None
    assert a.intervals.tobytes() == b.intervals.tobytes()
    assert a.objective == b.objective
    assert (a.generations, a.evaluations) == (b.generations, b.evaluations)


def test_different_seeds_differ(paper_runs):
    a, c = paper_runs[0], paper_runs[1]
    assert not np.array_equal(a.intervals, c.intervals)


def test_plan_uses_task_seed(paper_runs):
    # tjd.plan(method="ga") runs solve_ga with the task's seed: the same
    # intervals as a direct run with that seed, not those of another seed.
    sol = tjd.plan(paper(seed=1), method="ga")
    assert sol.status == "optimal" and sol.method == "ga"
    assert sol.intervals.tobytes() == paper_runs[1].intervals.tobytes()
    assert not np.array_equal(sol.intervals, paper_runs[0].intervals)
    assert sol.iterations == 50  # generations


# --------------------------------------------------------------------------- #
# result fields and feasibility


def test_result_fields(paper_runs):
    res = paper_runs[0]
    assert isinstance(res, GaResult)
    assert res.generations == 50
    assert not res.deadline_hit
    # initial population (40) plus at most 39 children x (1 + retries) per generation
    assert 40 <= res.evaluations <= 40 + 50 * 39 * 4
    assert res.intervals.shape == (5,)
    problem = problem_of(paper())
    assert res.objective == problem.evaluate(res.intervals).objective
    assert_feasible(problem, res.intervals)
    with pytest.raises(AttributeError):
        res.objective = 0.0  # frozen


def test_elitism_improves_on_scaled_guess(paper_runs):
    problem = problem_of(paper())
    guess = problem.evaluate(problem.scale_to_feasible(problem.initial_guess())).objective
    # The scaled guess is a member, so the best can never be worse; the GA
    # must actually search (the guess is ~8 % above the optimum here).
    for res in paper_runs.values():
        assert res.objective <= guess
        assert res.objective < 0.97 * guess


@pytest.mark.parametrize("ratio", [0.5, 0.3, 0.02, 0.0])
def test_plan_ga_solution_verified(ratio):
    task = paper(ratio)
    sol = tjd.plan(task, method="ga")
    assert sol.ok and sol.method == "ga"
    problem = problem_of(task)
    assert_feasible(problem, sol.intervals)
    t = Task.from_dict(task)
    traj = sol.trajectory()
    verify_trajectory(traj, t)
    worst = dense_check(traj, t)
    assert worst["velocity"] <= 1.0 + 1e-9 and worst["acceleration"] <= 1.0 + 1e-9
    assert worst["jerk"] <= 1.0 + 1e-9
    assert sol.objective == pytest.approx(problem.evaluate(sol.intervals).objective, rel=1e-12)
    sqp = tjd.plan(task, method="sqp")
    assert sqp.objective <= sol.objective * (1.0 + 1e-9), "sqp must be at least as good as ga"


def test_min_interval_respected():
    task = paper(0.0, min_interval=1.0)
    problem = problem_of(task)
    res = solve_ga(problem, seed=3, deadline=None, generations=15)
    assert res.intervals is not None
    assert np.all(res.intervals >= 1.0)
    assert_feasible(problem, res.intervals)
    # ratio 0 pushes every interval down, so some reach the bound exactly
    assert res.intervals.min() == pytest.approx(1.0, rel=0.2)


# --------------------------------------------------------------------------- #
# quality against sqp


@pytest.mark.parametrize("ratio", [0.02, 0.3])
def test_paper_task_within_5_percent_of_sqp_and_not_better(ratio):
    task = paper(ratio)
    sqp = tjd.plan(task, method="sqp")
    ga = tjd.plan(task, method="ga")
    assert sqp.status == "optimal" and ga.ok
    assert sqp.objective <= ga.objective * (1.0 + 1e-9), "sqp must be at least as good as ga"
    assert ga.objective <= 1.05 * sqp.objective


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 11, 29])
def test_random_tasks_sqp_at_least_as_good(seed):
    task = random_task(seed)
    problem = problem_of(task)
    assert 1 <= problem.n_joints <= 4 and 3 <= problem.n_intervals <= 9
    sqp = tjd.plan(task, method="sqp")
    res = solve_ga(problem, seed=seed, deadline=None, generations=25)
    assert sqp.ok and res.intervals is not None
    assert_feasible(problem, res.intervals)
    assert sqp.objective <= res.objective * (1.0 + 1e-9)


# --------------------------------------------------------------------------- #
# deadline


def test_deadline_already_passed_returns_scaled_guess():
    problem = problem_of(paper())
    res = solve_ga(problem, seed=0, deadline=time.perf_counter() - 1.0)
    assert res.deadline_hit and res.generations == 0 and res.evaluations == 1
    guess = problem.scale_to_feasible(problem.initial_guess())
    np.testing.assert_array_equal(res.intervals, np.maximum(guess, problem.min_interval))
    assert_feasible(problem, res.intervals)


def test_deadline_with_fake_clock_stops_between_evaluations():
    problem = problem_of(paper())
    ticks = iter(range(10**6))
    res = solve_ga(problem, seed=0, deadline=100.5, clock=lambda: float(next(ticks)))
    # One clock read per evaluation after the first (forced) one.
    assert res.deadline_hit
    assert res.evaluations == 102
    assert res.generations < 50
    assert_feasible(problem, res.intervals)


def test_tiny_budget_is_cut_short_and_feasible():
    # Wall-clock speed is the benchmarks' business; here: the run stopped
    # early (fewer than the 50 generations) and still returned a verified answer.
    task = paper(0.02)
    sol = tjd.plan(task, method="ga", budget_ms=2.0)
    assert sol.iterations < 50
    assert sol.status == "feasible"
    assert_feasible(problem_of(task), sol.intervals)
    dense_check(sol.trajectory(), Task.from_dict(task))


# --------------------------------------------------------------------------- #
# tasks that do not rest at both ends


def test_moving_start_feasible():
    task = paper(0.02, start={"velocity": [-10.0, 20.0, -5.0], "acceleration": [0.0, 5.0, 0.0]})
    problem = problem_of(task)
    assert not problem.rests_at_ends
    res = solve_ga(problem, seed=4, deadline=None, generations=20)
    assert res.intervals is not None
    assert_feasible(problem, res.intervals)
    again = solve_ga(problem, seed=4, deadline=None, generations=20)
    assert again.intervals.tobytes() == res.intervals.tobytes()
    sol = tjd.plan(dict(task, seed=4), method="ga")
    assert sol.ok
    verify_trajectory(sol.trajectory(), Task.from_dict(task))


def test_moving_start_impossible_returns_none(monkeypatch):
    # At the velocity limit and still accelerating away: every h overshoots. The planner
    # knows that before any search (tjd.core.feasibility); the GA on its own, without the
    # check, finds no feasible individual either.
    task = paper(0.02, start={"velocity": [100.0, 0.0, 0.0], "acceleration": [70.0, 0.0, 0.0]})
    monkeypatch.setattr(problem_module, "check_boundary_states", lambda *args: None)
    problem = problem_of(task)
    monkeypatch.undo()
    res = solve_ga(problem, seed=0, deadline=None, generations=5)
    assert res.intervals is None and res.objective == float("inf")
    assert res.generations == 0 and not res.deadline_hit
    sol = tjd.plan(task, method="ga")
    assert sol.status == "infeasible" and "106.125" in sol.error["message"]


# --------------------------------------------------------------------------- #
# parameters


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"population": 1}, "population"),
        ({"generations": -1}, "generations"),
        ({"crossover": 1.5}, "crossover"),
        ({"mutation": -0.1}, "mutation"),
    ],
)
def test_bad_parameters_raise(kwargs, word):
    with pytest.raises(InputError, match=word):
        solve_ga(problem_of(paper()), seed=0, deadline=None, **kwargs)


def test_small_population_and_zero_generations():
    problem = problem_of(paper())
    res = solve_ga(problem, seed=0, deadline=None, generations=0, population=2)
    assert res.generations == 0 and res.evaluations >= 2
    assert_feasible(problem, res.intervals)
    res = solve_ga(problem, seed=0, deadline=None, generations=3, population=3)
    assert res.generations == 3
    assert_feasible(problem, res.intervals)


def test_position_limits_at_the_waypoints():
    # Position limits that touch the first/last waypoints: overshoot there is
    # forbidden, which the scaling law cannot fix; the GA must still only
    # return trajectories inside them.
    task = paper(0.02)
    task["limits"] = dict(
        task["limits"], position_min=[-1, -10.5, -22], position_max=[120, 100, 70]
    )
    problem = problem_of(task)
    res = solve_ga(problem, seed=0, deadline=None, generations=20)
    assert res.intervals is not None
    assert_feasible(problem, res.intervals)
    sol = tjd.plan(task, method="ga")
    assert sol.ok
    t = Task.from_dict(task)
    verify_trajectory(sol.trajectory(), t)
    worst = dense_check(sol.trajectory(), t)
    assert worst["position_max"] <= 1e-9 * 120 and worst["position_min"] <= 1e-9 * 120
