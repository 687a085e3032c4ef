"""Our SQP for small problems (tjd.core.solvers.sqp): the same optimum as IPOPT on
explicit seeded cases, convergence where plain SQP wandered, answers that do not
depend on what the process solved before, and recovery from a broken qpOASES."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper
from test_solvers import random_task

import tjd
from tjd.core.problem import Problem
from tjd.core.solvers import simultaneous, sqp
from tjd.core.solvers.simultaneous import (
    Backend,
    _built,
    _inputs,
    solve_simultaneous,
    structure_key,
)
from tjd.core.task import BoundaryState

BUDGET_MS = 60_000.0  # no test here may run out of budget, however slow the machine

# Explicit cases (joints, waypoints, seed, jerk weight, jerk limit, moving start):
# one to four joints, with and without a jerk weight or limit.
CASES = [
    (1, 3, 0, 0.02, 600.0, False),
    (1, 6, 1, 0.3, 600.0, False),
    (2, 4, 2, 0.0, 600.0, False),
    (2, 6, 3, 0.02, None, False),
    (3, 5, 4, 0.1, 600.0, False),
    (3, 4, 5, 0.02, 600.0, True),
    (4, 4, 8, 0.1, None, False),
    (2, 8, 7, 0.02, 600.0, True),
]


def _task(n_joints, n_waypoints, seed, jerk_weight, jerk_limit, moving):
    task = random_task(n_joints, n_waypoints, seed, jerk_weight, jerk_limit)
    if moving:
        rng = np.random.default_rng(seed)
        start = BoundaryState(rng.uniform(-20, 20, n_joints), rng.uniform(-10, 10, n_joints))
        task = task.with_changes(start=start)
    return task.with_changes(budget_ms=BUDGET_MS)


def _start(problem: Problem) -> np.ndarray:
    guess = problem.initial_guess()
    if not problem.rests_at_ends:
        return guess * max(problem.scale_factor(guess), 1.0)
    return problem.scale_to_feasible(guess)


@pytest.mark.parametrize("case", CASES)
def test_reaches_ipopts_optimum_without_falling_back(case):
    problem = Problem(_task(*case))
    assert structure_key(problem).backend is Backend.SQP_QPOASES
    h0 = _start(problem)
    ours = solve_simultaneous(problem, h0)
    ipopt = solve_simultaneous(problem, h0, backend=Backend.IPOPT)
    assert ours.converged and ours.backend is Backend.SQP_QPOASES  # no IPOPT fallback
    assert ours.best_feasible is not None
    ipopt_objective = problem.evaluate(problem.polished(ipopt.intervals)).objective
    assert ours.best_objective <= ipopt_objective * (1 + 1e-7)


def test_converges_where_steps_of_negative_curvature_made_it_wander():
    # With the QP's steps taken as they come (CasADi sqpmethod's way), this
    # task runs to the iteration limit (17 of 80 seeded small tasks do).
    task = random_task(1, 6, 1, 0.3, 600.0)
    problem = Problem(task)
    model = _built(structure_key(problem))
    out = sqp.solve_sqp_model(model, _inputs(problem, model, problem.states(_start(problem))))
    assert out.converged and out.iterations <= 30


def _bytes(solution: tjd.Solution) -> dict:
    return solution.to_dict() | {"solve_ms": 0.0}


def test_an_answer_does_not_depend_on_what_was_solved_before():
    first = _task(1, 6, 1, 0.3, 600.0, False)
    others = [_task(*case) for case in CASES] + [
        _task(1, 6, seed, 0.3, 600.0, False) for seed in (2, 3)
    ]
    before = tjd.plan(first)
    for task in others:
        tjd.plan(task)
    assert _bytes(tjd.plan(first)) == _bytes(before)


class _FailingQp:
    """Stands for a qpOASES whose hot start failed: every QP fails; renewed as the real one."""

    def __init__(self, real):
        self.res, self._real = real.res, real

    def trigger(self) -> int:
        return 1

    def renewed(self, function):
        return self._real.renewed(function)


def test_a_failed_qp_is_solved_again_by_a_new_qpoases():
    problem = Problem(_task(2, 4, 2, 0.02, 600.0, False))
    model = _built(structure_key(problem))
    inputs = _inputs(problem, model, problem.states(_start(problem)))
    sqp.solve_sqp_model(model, inputs)  # sets the iterate's bounds and parameters
    model.iterate.x[:], model.iterate.lam_g[:], model.iterate.lam_x[:] = inputs["x0"], 0.0, 0.0
    model.prepare.trigger()
    model.renew_qp()
    assert model.qp.trigger() == 0
    step = model.qp.res[0].copy()
    model.qp.res[0][:] = np.nan
    model.qp = _FailingQp(model.qp)
    assert sqp._solve_qp(model)
    assert isinstance(model.qp, type(model.prepare))  # a real one again, on the same arrays
    np.testing.assert_array_equal(model.qp.res[0], step)


def _paper_problem(jerk_weight: float) -> Problem:
    return Problem(tjd.Task.from_dict(paper("proximal", jerk_weight)))


def test_a_proximal_first_step_reaches_the_same_optimum_in_fewer_iterations():
    # The first QP is an LP (no multipliers yet, a linear objective): its far step
    # costs iterations coming back. Table 3 ratios 0.1-0.5 took 8-9 iterations without.
    plain, proximal = 0, 0
    for jerk_weight in (0.1, 0.3, 0.5):
        problem = _paper_problem(jerk_weight)
        h0 = problem.first_start().intervals  # the planner's: the best uniform scaling
        a = solve_simultaneous(problem, h0)
        b = solve_simultaneous(problem, h0, proximal_first_step=True)
        assert a.converged and b.converged
        assert b.best_objective == pytest.approx(a.best_objective, rel=1e-9)
        assert b.iterations <= a.iterations
        plain, proximal = plain + a.iterations, proximal + b.iterations
    assert proximal < plain


@pytest.mark.parametrize(
    ("joints", "jerk_weight", "moving", "proximal"),
    [
        (3, 0.02, False, True),  # one start stands for three: the proximal first step
        (1, 0.02, False, False),  # three starts: the far first step finds better basins
        (3, 0.0, False, False),  # minimum time runs three starts too
        (3, 0.02, True, False),  # from a moving start it cost iterations
    ],
)
def test_the_planner_takes_a_proximal_first_step_where_one_start_stands_for_three(
    monkeypatch, joints, jerk_weight, moving, proximal
):
    weights = []

    def spy(model, inputs, **options):
        weights.append(options["options"].first_step_proximal)
        return real(model, inputs, **options)

    real = simultaneous.solve_sqp_model
    monkeypatch.setattr(simultaneous, "solve_sqp_model", spy)
    sol = tjd.plan(_task(joints, 5, 11, jerk_weight, 600.0, moving))
    assert sol.status == "optimal" and weights
    assert weights[0] == (sqp.FIRST_STEP_PROXIMAL if proximal else 0.0)


@pytest.mark.parametrize(
    ("hessian", "step"),
    [
        ([[-1e17, 0.0], [0.0, 1.0]], [1e-170, 0.0]),  # |step|^2 underflows, curvature < 0
        ([[np.inf, 0.0], [0.0, 1.0]], [0.0, 0.0]),  # no step, a curvature that is NaN
    ],
)
def test_a_step_of_zero_squared_length_is_left_as_it_is(hessian, step):
    # A seeded study task (6 joints, two waypoints 0.04 deg apart) once met the second
    # within its IPOPT-bound SQP: the shift divided by the step's squared length, 0.0.
    from types import SimpleNamespace

    hessian, step = np.array(hessian), np.array(step)
    with np.errstate(invalid="ignore"):
        assert float(step @ step) == 0.0 and not float(step @ hessian @ step) >= 0.0
    model = SimpleNamespace(
        r_index=np.arange(2),
        prepare=SimpleNamespace(res=[None, None, hessian.ravel().copy()]),
        qp=SimpleNamespace(res=[step]),
    )
    with np.errstate(invalid="ignore"):
        assert sqp._convex_step(model)
    np.testing.assert_array_equal(model.prepare.res[2], hessian.ravel())  # nothing shifted
