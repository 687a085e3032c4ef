"""Our interior point (tjd.core.solvers.interior), the default for large problems:
the same optimum as IPOPT on explicit seeded cases, a budget-cut run still
answers feasibly, and the same bytes every run."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from test_solvers import random_task

import tjd
from tjd.core.problem import Problem
from tjd.core.solvers.simultaneous import Backend, solve_simultaneous, structure_key
from tjd.core.solvers.start import local_start
from tjd.core.task import BoundaryState
from tjd.core.verify import verify_trajectory


def _start(problem: Problem) -> np.ndarray:
    """The planner's start: the local rescaling (rest to rest) or the scaled guess."""
    guess = problem.initial_guess()
    if not problem.rests_at_ends:
        return guess * max(problem.scale_factor(guess), 1.0)
    tight = problem.scale_to_feasible(guess)
    return local_start(problem, problem.scale_to_best(guess, tight=tight))[0]


def _objective(problem: Problem, h: np.ndarray) -> float:
    return problem.evaluate(problem.polished(h)).objective


# Explicit cases: with and without a jerk weight or a jerk limit, short and long, a moving start.
CASES = [
    (3, 20, 1, 0.02, 600.0, False),
    (7, 30, 2, 0.0, 600.0, False),
    (5, 25, 3, 0.1, None, False),
    (2, 40, 4, 0.02, 600.0, False),
    (4, 15, 5, 0.02, 600.0, True),
    (6, 12, 6, 0.3, None, False),
]


@pytest.mark.parametrize("n_joints, n_waypoints, seed, jerk_weight, jerk_limit, moving", CASES)
def test_reaches_the_same_optimum_as_ipopt(
    n_joints, n_waypoints, seed, jerk_weight, jerk_limit, moving
):
    task = random_task(n_joints, n_waypoints, seed, jerk_weight, jerk_limit)
    if moving:
        rng = np.random.default_rng(seed)
        start = BoundaryState(rng.uniform(-30, 30, n_joints), rng.uniform(-20, 20, n_joints))
        task = task.with_changes(start=start)
    problem = Problem(task)
    assert structure_key(problem).backend is Backend.INTERIOR
    h0 = _start(problem)
    ours = solve_simultaneous(problem, h0, backend=Backend.INTERIOR)
    ipopt = solve_simultaneous(problem, h0, backend=Backend.IPOPT)
    assert ours.converged and ours.message == "interior: converged"  # no IPOPT fallback
    assert ours.best_feasible is not None
    reference = _objective(problem, ipopt.intervals)
    assert abs(_objective(problem, ours.intervals) - reference) <= 1e-7 * reference


def test_a_deadline_cut_returns_a_feasible_point():
    # A clock that advances 1 ms per reading: the run is cut after a few
    # iterations whatever the machine. The best iterate, scaled to
    # feasibility, is an answer better than the start.
    problem = Problem(random_task(7, 40, 8))
    h0 = _start(problem)
    ticks = iter(range(10**9))

    def clock() -> float:
        return next(ticks) * 1e-3

    result = solve_simultaneous(problem, h0, deadline=0.012, clock=clock)
    assert result.deadline_hit and not result.converged
    assert 0 < result.iterations < 12
    assert result.best_feasible is not None
    ev = problem.evaluate(result.best_feasible)
    assert ev.feasible and ev.objective == result.best_objective
    assert ev.objective < problem.evaluate(problem.scale_to_best(h0)).objective


def test_a_budget_cut_plan_is_feasible_verified_and_near_the_optimum():
    # 1 ms per clock reading, 16 ms: the local rescaling and three iterations
    # (about 1 % above the optimum, where the local rescaling alone is 8 %).
    task = random_task(7, 40, 9)
    optimum = tjd.plan(task).objective
    ticks = iter(range(10**9))
    sol = tjd.plan(task, budget_ms=16.0, clock=lambda: next(ticks) * 1e-3)
    assert sol.status == "feasible" and sol.iterations > 0
    verify_trajectory(sol.trajectory(), task)
    assert optimum <= sol.objective <= optimum * 1.03


def test_same_bytes_every_run():
    problem = Problem(random_task(5, 30, 10))
    h0 = _start(problem)
    a = solve_simultaneous(problem, h0)
    b = solve_simultaneous(problem, h0)
    np.testing.assert_array_equal(a.intervals, b.intervals)
    assert a.iterations == b.iterations
    task = random_task(5, 30, 10)
    one, two = tjd.plan(task), tjd.plan(task)
    assert one.to_dict() | {"solve_ms": 0} == two.to_dict() | {"solve_ms": 0}


def test_ldl_zero_pivot_warnings_are_kept_off_stderr_and_the_rest_passes(capsys) -> None:
    """CasADi warns on stderr for every zero LDL pivot; the interior point's singular
    inertia tests would fill the daemon's journal with them."""
    import casadi as ca

    from tjd.core.solvers.watch import without_ldl_warnings

    k = ca.DM([[1.0, 0.0], [0.0, 0.0]])
    linsol = ca.Linsol("test_ldl", "ldl", k.sparsity())
    linsol.sfact(k)
    with without_ldl_warnings():
        linsol.nfact(k)  # a zero pivot: CasADi writes its warning in pieces
        print("other text\nin two lines", file=sys.stderr)
    err = capsys.readouterr().err
    assert "LDL factorization has zeros in D" not in err
    assert "other text\nin two lines" in err
    linsol.nfact(k)  # outside: CasADi's warning reaches stderr as before
    assert "LDL factorization has zeros in D" in capsys.readouterr().err
