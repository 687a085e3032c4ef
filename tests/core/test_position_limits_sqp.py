"""Position limits as rows of the simultaneous model (SQP + qpOASES, IPOPT when larger):
explicit seeded tasks whose limits bind, planned to the reduced formulation's optimum
or better, inside the limits under dense sampling; finite derivatives at rest; one start
only when it settled with every limit slack."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_solvers import random_task

from tjd.core.planner import SETTLING_POSITION_SLACK, _settled_inside, may_settle, plan
from tjd.core.problem import Problem
from tjd.core.solvers.reduced import reduced_optimum
from tjd.core.solvers.simultaneous import _built, _inputs, solve_simultaneous, structure_key
from tjd.core.solvers.structure import Backend
from tjd.core.task import Task
from tjd.core.taskfile import read_task_file
from tjd.core.trajectory import Trajectory
from tjd.core.verify import dense_check
from tjd.resources import config_path

# Explicit cases (joints, waypoints, seed, margin as a fraction of the range + 1 deg):
# limits just outside the waypoints' range, inside the overshoot of the unlimited optimum.
CASES = [
    (2, 3, 3, 0.003),
    (2, 5, 9, 0.003),
    (3, 4, 7, 0.01),
    (3, 3, 34, 0.01),
    (4, 3, 5, 0.03),
    (2, 6, 42, 0.003),
]


def _limited(n_joints: int, n_waypoints: int, seed: int, fraction: float) -> Task:
    task = random_task(n_joints, n_waypoints, seed)
    low, high = task.waypoints.min(axis=0), task.waypoints.max(axis=0)
    margin = fraction * (high - low + 1.0)
    limits = replace(task.limits, position_min=low - margin, position_max=high + margin)
    return task.with_changes(limits=limits)


def _unlimited(task: Task) -> Task:
    return task.with_changes(limits=replace(task.limits, position_min=None, position_max=None))


def _positions(solution) -> np.ndarray:
    traj = Trajectory(solution.knot_times, solution.knots, solution.knot_accelerations)
    return traj.evaluate(np.linspace(0.0, traj.duration, 4001))[0]


@pytest.mark.parametrize("case", CASES)
def test_structured_path_reaches_the_reduced_optimum_inside_the_limits(case):
    task = _limited(*case)
    problem = Problem(task)
    key = structure_key(problem)
    assert key.backend is Backend.SQP_QPOASES and key.has_position_limits
    # the limits bind: the optimum without them leaves them
    free = _positions(plan(_unlimited(task)))
    lim = task.limits
    assert (free < lim.position_min).any() or (free > lim.position_max).any()
    ours = plan(task)  # verified (verify_trajectory) inside plan
    assert ours.status == "optimal"
    assert ours.objective <= reduced_optimum(problem) * (1 + 1e-7)
    traj = Trajectory(ours.knot_times, ours.knots, ours.knot_accelerations)
    dense_check(traj, task)  # raises when a sampled position leaves the limits
    inside = _positions(ours)
    assert (inside >= lim.position_min).all() and (inside <= lim.position_max).all()


# Larger than SMALL_PROBLEM_VARIABLES: IPOPT with the position rows (SLSQP on the
# reduced formulation before, 40 times slower at the median: docs/solver.md).
LARGE_CASES = [(2, 16, 1, 0.003), (2, 18, 3, 0.003), (3, 12, 7, 0.01), (3, 14, 2, 0.01)]


@pytest.mark.parametrize("case", LARGE_CASES)
def test_large_problems_reach_the_reduced_optimum_on_ipopt_with_position_rows(case):
    task = _limited(*case)
    problem = Problem(task)
    key = structure_key(problem)
    assert key.backend is Backend.IPOPT and key.has_position_limits
    free = _positions(plan(_unlimited(task)))
    lim = task.limits
    assert (free < lim.position_min).any() or (free > lim.position_max).any()  # they bind
    ours = plan(task)
    assert ours.status == "optimal"
    assert ours.objective <= reduced_optimum(problem) * (1 + 1e-7)
    dense_check(Trajectory(ours.knot_times, ours.knots, ours.knot_accelerations), task)


def test_large_problem_from_a_moving_start_keeps_its_position_limits():
    # IPOPT relaxes its bounds by 1e-8 unless told not to: its answer then broke a
    # limit by 9e-9, which no time scaling repairs from a moving start (no answer).
    task = _limited(3, 12, 7, 0.01)
    start = replace(task.start_state, velocity=np.array([20.0, -15.0, 10.0]))
    task = task.with_changes(start=start)
    problem = Problem(task)
    assert structure_key(problem).backend is Backend.IPOPT
    guess = problem.initial_guess()
    result = solve_simultaneous(problem, guess * max(problem.scale_factor(guess), 1.0))
    assert result.converged and result.best_feasible is not None  # IPOPT's own answer
    sol = plan(task.with_changes(budget_ms=60_000.0))
    assert sol.status == "optimal"
    traj = Trajectory(sol.knot_times, sol.knots, sol.knot_accelerations)
    dense_check(traj, task)
    np.testing.assert_allclose(traj.evaluate(0.0)[1], [20.0, -15.0, 10.0], atol=1e-9)


def test_derivatives_are_finite_at_rest():
    # At the start of a rest-to-rest task v0 = a0 = 0: a zero discriminant.
    # CasADi evaluates both branches of every if_else, so no branch's
    # derivative may be infinite there (0 * inf: NaN in the QP's data).
    task = _limited(3, 4, 7, 0.01)
    problem = Problem(task)
    model = _built(structure_key(problem))
    start = problem.states(problem.scale_to_feasible(problem.initial_guess()))
    inputs = _inputs(problem, model, start)
    it = model.iterate
    it.x[:], it.p[:] = inputs["x0"], inputs["p"]
    n_x = model.n_x
    it.lbz[:n_x], it.lbz[n_x:] = inputs["lbx"], inputs["lbg"]
    it.ubz[:n_x], it.ubz[n_x:] = inputs["ubx"], inputs["ubg"]
    it.lam_g[:] = 1.0  # every row's second derivatives in the Hessian
    it.lam_x[:] = 0.0
    model.prepare.trigger()
    for k, out in enumerate(model.prepare.res):
        assert not np.isnan(out).any()
        if k not in (5, 6, 7, 8):  # the QP's bounds (+-inf where none)
            assert np.isfinite(out).all()


def test_one_start_only_when_it_settled_with_the_limits_slack():
    paper = Task.from_dict(read_task_file(config_path("paper-3dof.yaml")))
    wide = replace(
        paper.limits,
        position_min=np.array([-170.0, -120.0, -170.0]),
        position_max=np.array([170.0, 120.0, 170.0]),
    )
    # the fixtures' paper task: limits far from the motion, one settled start as without them
    assert plan(paper.with_changes(limits=wide)).iterations == plan(paper).iterations
    task = _limited(3, 4, 7, 0.01)  # three joints, a jerk weight: may_settle
    problem = Problem(task)
    assert may_settle(problem)
    start = problem.scale_to_feasible(problem.initial_guess())
    result = solve_simultaneous(problem, start)
    assert result.best_feasible is not None
    states = problem.states(result.best_feasible)
    assert problem.position_slack(states) < SETTLING_POSITION_SLACK  # a limit is active
    assert not _settled_inside(problem, result)


@pytest.mark.parametrize(("n_joints", "n_waypoints", "seed"), [(3, 4, 1), (7, 50, 2)])
def test_limits_that_do_not_bind_give_the_answer_without_them(n_joints, n_waypoints, seed):
    # Planned without the limits first (a relaxation): the same optimum, and a
    # large task is not sent to the reduced formulation.
    task = random_task(n_joints, n_waypoints, seed).with_changes(budget_ms=60_000.0)
    reach = float(np.max(np.abs(task.waypoints))) + 180.0
    wide = replace(
        task.limits,
        position_min=np.full(n_joints, -reach),
        position_max=np.full(n_joints, reach),
    )
    free, limited = plan(task), plan(task.with_changes(limits=wide))
    assert limited.status == free.status == "optimal"
    np.testing.assert_array_equal(limited.intervals, free.intervals)
    assert limited.objective == free.objective


def test_limits_that_bind_are_kept_after_the_relaxation():
    task = _limited(3, 4, 7, 0.01)
    unlimited = plan(
        task.with_changes(limits=replace(task.limits, position_min=None, position_max=None))
    )
    sol = plan(task)
    assert sol.status == "optimal"
    assert (
        sol.objective > unlimited.objective
    )  # the limits bind: the relaxation's answer was refused
    dense_check(Trajectory(sol.knot_times, sol.knots, sol.knot_accelerations), task)
