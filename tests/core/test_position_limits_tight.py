"""Position limits that hug the waypoints: waypoints on their limits, free knots under
position limits, and the end rows the solvers leave unbounded."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import PAPER_TASK

import tjd
from tjd import Task
from tjd.core.positions import position_extremes
from tjd.core.problem import POSITION_ROUNDING, Problem
from tjd.core.solution import SolutionStatus
from tjd.core.solvers.simultaneous import _monotone_end_rows
from tjd.core.trajectory import Trajectory
from tjd.core.verify import dense_check

BUDGET_MS = 10_000.0  # the default cap; no test here comes near it
# The paper task's waypoint range on joints 1 and 2 (their start and end waypoints on
# the limits), joint 3's lower limit 0.5 deg below its waypoint at -20: with free
# knots the unlimited optimum passes below it.
TIGHT = {"position_min": [0.0, -10.0, -20.5], "position_max": [120.0, 100.0, 70.0]}


def paper(jerk_weight: float, free_knots: int = 0, limits: dict | None = None) -> dict:
    data = copy.deepcopy(PAPER_TASK)
    data.update(weights={"time": 1.0, "jerk": jerk_weight}, free_knots=free_knots)
    data.update(budget_ms=BUDGET_MS)
    data["limits"].update(limits or {})
    return data


def _reach(solution: tjd.Solution) -> tuple[np.ndarray, np.ndarray]:
    """The lowest and highest positions per joint, densely sampled."""
    traj = solution.trajectory()
    positions, _, _ = traj.evaluate(np.linspace(0.0, traj.duration, 40_001))
    return positions.min(axis=0), positions.max(axis=0)


@pytest.mark.parametrize("jerk_weight", [0.0, 0.5])
def test_waypoints_on_their_limits_plan_to_optimal(jerk_weight):
    # Before: rounding of ~1e-17 beyond a limit that a waypoint sits on failed
    # the exact check, so weight 0 answered `infeasible` and 0.5 `feasible` at 347.1
    # (the optimum is 21.67; with weight 0, joint 3's limit binds: 2.4 % longer).
    task = paper(jerk_weight, limits=TIGHT)
    sol = tjd.plan(task)
    assert sol.status == SolutionStatus.OPTIMAL, sol.error
    dense_check(sol.trajectory(), Task.from_dict(task), samples_per_interval=50)
    unlimited = tjd.plan(paper(jerk_weight))
    assert unlimited.objective <= sol.objective < unlimited.objective * 1.05


def test_the_rounding_allowance_is_far_below_any_real_excess():
    free = tjd.plan(paper(0.5))
    h = np.asarray(free.intervals)
    states = Problem(Task.from_dict(paper(0.5))).states(h)
    lowest = float(position_extremes(states)[0][:, 2].min())  # joint 3's, exactly
    assert lowest < -20.0  # below its waypoint: a limit there binds
    for excess, feasible in ((0.0, True), (0.1, True), (1e3, False)):
        # a limit `excess` allowances above the path's lowest point
        bound = lowest + excess * POSITION_ROUNDING * (500.0 - lowest)
        limits = {"position_min": [-500.0, -500.0, bound], "position_max": [500.0] * 3}
        problem = Problem(Task.from_dict(paper(0.5, limits=limits)))
        assert problem.evaluate(h).feasible is feasible, excess


@pytest.mark.parametrize("free_knots", [1, 2])
@pytest.mark.parametrize("jerk_weight", [0.0, 0.02, 0.5])
def test_free_knots_keep_tight_position_limits_and_are_never_worse(jerk_weight, free_knots):
    unlimited = tjd.plan(paper(jerk_weight, free_knots))
    low, high = _reach(unlimited)
    broken = (low < np.array(TIGHT["position_min"])) | (high > np.array(TIGHT["position_max"]))
    assert broken.any()  # the limits bind: the answer below is not the unlimited one
    base = tjd.plan(paper(jerk_weight, 0, TIGHT))
    task = paper(jerk_weight, free_knots, TIGHT)
    sol = tjd.plan(task)
    assert sol.status == SolutionStatus.OPTIMAL, sol.error
    assert sol.objective <= base.objective * (1 + 1e-12)
    assert sol.knot_kinds.count("free") == free_knots * 3
    dense_check(sol.trajectory(), Task.from_dict(task), samples_per_interval=50)
    low, high = _reach(sol)
    assert (low >= np.array(TIGHT["position_min"]) - 1e-9).all()
    assert (high <= np.array(TIGHT["position_max"]) + 1e-9).all()


def test_rows_of_ends_at_rest_are_the_ones_left_unbounded():
    task = paper(0.02, limits=TIGHT)
    task["start"] = {"velocity": [-5.0, 0.0, 0.0], "acceleration": [0.0, 0.0, -2.0]}
    problem = Problem(Task.from_dict(task))
    n_i = problem.n_intervals  # 5: rows per joint 2 I = 10, the first roots' then the second's
    rows = _monotone_end_rows(problem, n_i)
    # joint 2 (index 1) starts at rest; every joint ends at rest
    expected = [10, 15, 4, 9, 14, 19, 24, 29]
    assert sorted(rows.tolist()) == sorted(expected)


def test_a_joint_that_starts_and_ends_at_rest_is_monotone_on_its_end_intervals():
    # The claim the unbounded rows rest on, on seeded random splines.
    rng = np.random.default_rng(3)
    for trial in range(20):
        task = paper(float(rng.choice([0.0, 0.02, 0.5])))
        task["waypoints"] = rng.uniform(-90.0, 90.0, (int(rng.integers(2, 7)), 3)).round(3).tolist()
        problem = Problem(Task.from_dict(task))
        h = problem.initial_guess() * rng.uniform(0.5, 2.0, problem.n_intervals)
        states = problem.states(np.maximum(h, problem.min_interval))
        for interval in (0, problem.n_intervals - 1):
            t0, t1 = states.knot_times[interval], states.knot_times[interval + 1]
            traj = Trajectory(states.knot_times, states.position, states.acceleration)
            _, velocity, _ = traj.evaluate(np.linspace(t0, t1, 201))
            assert ((velocity >= -1e-9).all(axis=0) | (velocity <= 1e-9).all(axis=0)).all(), trial
