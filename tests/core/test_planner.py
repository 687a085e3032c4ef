"""The planner: the paper's task, seeded property tests, budgets, start states."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import PAPER_TASK
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tjd
from tjd import Task
from tjd.core.problem import Problem
from tjd.core.solvers.reduced import solve_sqp
from tjd.core.verify import dense_check, verify_trajectory

TABLE3_RATIOS = (0.5, 0.4, 0.3, 0.2, 0.15, 0.1, 0.05, 0.02, 0.0)


def paper(ratio: float, **changes) -> dict:
    data = copy.deepcopy(PAPER_TASK)
    data["weights"] = {"time": 1.0, "jerk": ratio}
    data.update(changes)
    return data


def best_of_random_starts(task: Task, count: int, seed: int) -> float:
    """Reference optimum: SLSQP from many random feasible starts."""
    problem = Problem(task)
    rng = np.random.default_rng(seed)
    base = problem.scale_to_feasible(problem.initial_guess())
    best = np.inf
    for _ in range(count):
        result = solve_sqp(
            problem, problem.scale_to_feasible(base * rng.uniform(0.3, 3.0, base.size))
        )
        for h in (result.best_feasible, problem.polished(result.intervals)):
            if h is not None:
                ev = problem.evaluate(h)
                if ev.feasible:
                    best = min(best, ev.objective)
    return best


@pytest.mark.parametrize("ratio", TABLE3_RATIOS)
def test_paper_task_every_ratio_optimal_and_verified(ratio):
    sol = tjd.plan(paper(ratio))
    assert sol.status == "optimal"
    task = Task.from_dict(paper(ratio))
    dense_check(sol.trajectory(), task)
    # the reported objective is the stated model's: w_t * T + w_j * sum max|jerk|
    assert sol.objective == pytest.approx(sol.duration + ratio * sum(sol.peak["jerk"]), rel=1e-12)


@pytest.mark.parametrize("ratio", (0.5, 0.3, 0.02, 0.0))
def test_paper_task_reaches_the_best_of_many_starts(ratio):
    task = Task.from_dict(paper(ratio))
    assert tjd.plan(task).objective <= best_of_random_starts(task, 12, seed=1) * (1 + 1e-6)


def test_paper_task_matches_design_reference():
    # docs/contracts.md example: weights 1 / 0.02, min_interval 0.05, jerk limit 400.
    sol = tjd.plan(paper(0.02))
    np.testing.assert_allclose(sol.intervals, [0.761, 1.9649, 1.8686, 1.6248, 1.031], atol=6e-4)
    assert sol.objective == pytest.approx(9.6671, abs=1e-4)
    np.testing.assert_allclose(sol.peak["jerk"], [24.368, 68.249, 28.222], atol=2e-3)
    # the second virtual knot
    np.testing.assert_allclose(sol.knots[4], [4.451, 91.745, 66.616], atol=2e-3)


def test_paper_task_beats_the_papers_reported_solution():
    # The paper's 0.02 intervals break joint 2's acceleration limit in its own
    # model (docs/errata.md); ours are feasible and cheaper under the same model.
    task = Task.from_dict(paper(0.02))
    ev = Problem(task).evaluate(np.array([0.6017, 1.6992, 1.4349, 1.2623, 1.0895]))
    assert not ev.feasible
    assert tjd.plan(task).ok


def test_deterministic_bit_for_bit():
    a, b = tjd.plan(paper(0.1)), tjd.plan(paper(0.1))
    assert a.to_dict() | {"solve_ms": 0} == b.to_dict() | {"solve_ms": 0}


def test_tiny_budget_still_returns_a_verified_feasible_solution():
    sol = tjd.plan(paper(0.02), budget_ms=0.001)
    assert sol.status == "feasible"
    verify_trajectory(sol.trajectory(), Task.from_dict(paper(0.02)))


def test_solution_round_trips_through_the_wire_form():
    sol = tjd.plan(paper(0.3))
    again = tjd.Solution.from_dict(sol.to_dict())
    t = np.linspace(0, sol.duration, 57)
    for x, y in zip(sol.trajectory().evaluate(t), again.trajectory().evaluate(t), strict=True):
        np.testing.assert_array_equal(x, y)


def test_start_state_beyond_limit_is_infeasible_with_path():
    sol = tjd.plan(paper(0.02, start={"velocity": [0, 120, 0]}))
    assert sol.status == "infeasible"
    assert sol.error["code"] == "infeasible" and sol.error["path"] == "/start/velocity/1"
    assert "j2" in sol.error["message"] and "95" in sol.error["message"]


def test_replan_from_a_moving_state():
    moving = paper(0.02, start={"velocity": [-20, 30, -10], "acceleration": [5, -10, 3]})
    sol = tjd.plan(moving)
    assert sol.ok
    traj = sol.trajectory()
    _, v, a = traj.evaluate(0.0)
    np.testing.assert_allclose(v, [-20, 30, -10], atol=1e-9)
    np.testing.assert_allclose(a, [5, -10, 3], atol=1e-9)
    dense_check(traj, Task.from_dict(moving))


def test_position_limits_are_held_between_knots():
    # Unconstrained, joint 3 undershoots its -20 deg waypoint between knots.
    free = tjd.plan(paper(0.02))
    assert free.peak["position_min"][2] < -20.5
    limits = dict(
        PAPER_TASK["limits"], position_min=[-170, -120, -20.3], position_max=[170, 120, 170]
    )
    sol = tjd.plan(paper(0.02, limits=limits))
    assert sol.ok and sol.peak["position_min"][2] >= -20.3 - 1e-9
    assert sol.objective > free.objective  # the bound costs time
    dense_check(sol.trajectory(), Task.from_dict(paper(0.02, limits=limits)))


def test_position_limits_that_cannot_be_met_are_infeasible():
    # A moving start towards the bound makes an overshoot past it unavoidable.
    limits = dict(PAPER_TASK["limits"], position_max=[120.0, 120.0, 120.0])
    sol = tjd.plan(paper(0.02, limits=limits, start={"velocity": [90.0, 0, 0]}))
    assert sol.status == "infeasible" and sol.error["code"] == "infeasible"


def test_zero_jerk_weight_needs_limit_or_min_interval_and_respects_both():
    sol = tjd.plan(paper(0.0))
    assert sol.ok
    assert min(sol.intervals) >= 0.05 - 1e-12
    assert max(sol.peak["jerk"]) <= 400 * (1 + 1e-9)


def test_repeated_waypoints_and_a_still_joint():
    data = {
        "id": "still",
        "joints": ["a", "b"],
        "waypoints": [[0, 5], [1, 5], [1, 5], [2, 5]],
        "limits": {"velocity": [1, 1], "acceleration": [1, 1]},
    }
    sol = tjd.plan(data)
    assert sol.ok
    assert sol.peak["velocity"][1] == pytest.approx(0.0, abs=1e-12)
    dense_check(sol.trajectory(), Task.from_dict(data))


# --------------------------------------------------------------------------- #
# seeded property tests


@st.composite
def random_tasks(draw, max_joints=7, max_waypoints=30, moving=True):
    n = draw(st.integers(1, max_joints))
    m = draw(st.integers(2, max_waypoints))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    q = rng.uniform(-150, 150, (m, n))
    data = {
        "id": f"prop-{seed}",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": q.tolist(),
        "limits": {
            "velocity": rng.uniform(10, 200, n).tolist(),
            "acceleration": rng.uniform(10, 300, n).tolist(),
        },
        "weights": {
            "time": 1.0,
            "jerk": float(draw(st.sampled_from([0.0, 0.005, 0.02, 0.1, 0.5]))),
        },
        "min_interval": float(draw(st.sampled_from([0.01, 0.05]))),
        "budget_ms": 10_000,
    }
    if draw(st.booleans()):
        data["limits"]["jerk"] = rng.uniform(50, 2000, n).tolist()
    if moving and draw(st.booleans()):
        vmax = np.array(data["limits"]["velocity"])
        amax = np.array(data["limits"]["acceleration"])
        data["start"] = {
            "velocity": (rng.uniform(-0.5, 0.5, n) * vmax).tolist(),
            "acceleration": (rng.uniform(-0.5, 0.5, n) * amax).tolist(),
        }
    return data


@settings(
    max_examples=30, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(random_tasks())
def test_every_returned_solution_passes_dense_verification(data):
    sol = tjd.plan(data)
    task = Task.from_dict(data)
    if sol.ok:
        dense_check(sol.trajectory(), task, samples_per_interval=60)
        verify_trajectory(sol.trajectory(), task)
        assert sol.duration == pytest.approx(float(np.sum(sol.intervals)), rel=1e-12)
    else:
        # only a moving start can make the limits unreachable here
        assert "start" in data
        assert sol.status == "infeasible" and sol.error["code"] == "infeasible"


@settings(
    max_examples=12, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(random_tasks(max_joints=3, max_waypoints=6, moving=False))
def test_objective_within_1e6_of_the_best_of_many_random_starts(data):
    task = Task.from_dict(data)
    sol = tjd.plan(task)
    assert sol.status == "optimal"
    reference = best_of_random_starts(task, 10, seed=7)
    assert sol.objective <= reference * (1 + 1e-6)


@settings(
    max_examples=6, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(random_tasks(max_joints=3, max_waypoints=6, moving=False))
def test_sqp_is_never_worse_than_ga(data):
    sqp = tjd.plan(data)
    ga = tjd.plan(data, method="ga")
    assert ga.ok and sqp.ok
    assert sqp.objective <= ga.objective * (1 + 1e-9)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(random_tasks(max_joints=7, max_waypoints=12, moving=False))
def test_scaled_fallback_is_feasible_and_tight(data):
    # The closed-form fallback: c * h meets every limit with one of them active.
    task = Task.from_dict(data)
    problem = Problem(task)
    h = problem.scale_to_feasible(
        problem.initial_guess() * np.random.default_rng(0).uniform(0.2, 5, task.n_waypoints + 1)
    )
    ev = problem.evaluate(h)
    assert ev.feasible
    assert ev.violation > -1e-9 or np.min(h) == pytest.approx(task.min_interval)


def test_a_task_too_large_for_its_budget_gets_the_verified_fallback():
    # One SLSQP iteration here would outlast the 100 ms budget (its QP cannot
    # be interrupted): the planner answers with the scaled fallback instead.
    from tjd.core.solvers.reduced import sqp_iteration_seconds

    rng = np.random.default_rng(0)
    n, m = 32, 200
    data = {
        "id": "big",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": rng.uniform(-100, 100, (m, n)).tolist(),
        "limits": {"velocity": [100.0] * n, "acceleration": [200.0] * n, "jerk": [1000.0] * n},
        "budget_ms": 100,
    }
    task = Task.from_dict(data)
    assert sqp_iteration_seconds(Problem(task)) > 0.05
    sol = tjd.plan(task)
    assert sol.status == "feasible" and sol.iterations == 0
    verify_trajectory(sol.trajectory(), task)
    # The same task with room in its budget is optimised as usual.
    small = Task.from_dict(dict(data, waypoints=data["waypoints"][:4], budget_ms=5000))
    assert tjd.plan(small).status == "optimal"


def _random_walk_task(task_id: str, n: int, m: int, *, seed: int, budget_ms: float) -> Task:
    """N = ``n`` joints, M = ``m`` waypoints in seeded steps of +-40, equal limits."""
    q = np.cumsum(np.random.default_rng(seed).uniform(-40, 40, (m, n)), axis=0)
    return Task.from_dict(
        {
            "id": task_id,
            "joints": [f"j{i}" for i in range(n)],
            "waypoints": q.tolist(),
            "limits": {"velocity": [100.0] * n, "acceleration": [150.0] * n, "jerk": [600.0] * n},
            "weights": {"time": 1.0, "jerk": 0.02},
            "min_interval": 0.01,
            "budget_ms": budget_ms,
        }
    )


def test_large_task_plans_from_the_local_start_deterministically():
    # N = 5, M = 20: the interior-point path. Its answer is never worse than the
    # locally rescaled start (a candidate itself) and the same bytes twice.
    from tjd.core.solvers.simultaneous import Backend, structure_key
    from tjd.core.solvers.start import local_start

    task = _random_walk_task("interior-path", 5, 20, seed=4, budget_ms=10_000)
    problem = Problem(task)
    assert structure_key(problem).backend is Backend.INTERIOR
    guess = problem.initial_guess()
    _, _, local_f = local_start(problem, problem.scale_to_best(guess))
    a, b = tjd.plan(task), tjd.plan(task)
    assert a.status == "optimal" and a.objective <= local_f
    assert a.to_dict() | {"solve_ms": 0} == b.to_dict() | {"solve_ms": 0}
    verify_trajectory(a.trajectory(), task)


def test_a_budget_too_short_for_the_first_iteration_still_gets_the_local_start():
    # A clock that never advances: the local rescaling runs all its steps,
    # then the interior point's estimated set-up and first iteration
    # (N = 7, M = 60: ~9 ms) does not fit the 2 ms budget. The answer is
    # the rescaled point, verified, and better than the uniformly scaled
    # fallback.
    from tjd.core.solvers.simultaneous import structure_key

    task = _random_walk_task("short-budget", 7, 60, seed=7, budget_ms=2)
    problem = Problem(task)
    assert structure_key(problem).first_iteration_seconds > 0.002
    sol = tjd.plan(task, clock=lambda: 0.0)
    assert sol.status == "feasible" and sol.iterations == 0
    verify_trajectory(sol.trajectory(), task)
    fallback = problem.evaluate(problem.scale_to_feasible(problem.initial_guess())).objective
    assert sol.objective < 0.98 * fallback


# the small path's starts: one when the first settled (docs/solver.md, tools/study_starts.py)


def _count_starts(monkeypatch) -> list[int]:
    """Patch the planner's simultaneous solver to count its calls (one per start)."""
    from tjd.core import planner

    calls: list[int] = []
    solve = planner.solve_simultaneous

    def counted(*args, **kwargs):
        calls.append(1)
        return solve(*args, **kwargs)

    monkeypatch.setattr(planner, "solve_simultaneous", counted)
    return calls


def _study_task(n: int, m: int, seed: int) -> dict:
    """A seeded small task like tools/study_starts.py's (random limits, jerk weight cycling)."""
    rng = np.random.default_rng([3, seed, n, m])
    q = np.cumsum(rng.uniform(-40, 40, (m, n)), axis=0)
    return {
        "id": f"starts-{n}-{m}-{seed}",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": q.tolist(),
        "limits": {
            "velocity": rng.uniform(50, 200, n).tolist(),
            "acceleration": rng.uniform(50, 300, n).tolist(),
            "jerk": rng.uniform(200, 2000, n).tolist(),
        },
        "weights": {"time": 1.0, "jerk": [0.0, 0.02, 0.2][seed % 3]},
        "min_interval": 0.01,
        "budget_ms": 10_000,
    }


@pytest.mark.parametrize("ratio", (0.5, 0.02))
def test_the_paper_task_settles_in_one_start(monkeypatch, ratio):
    calls = _count_starts(monkeypatch)
    sol = tjd.plan(paper(ratio))
    assert sol.status == "optimal" and len(calls) == 1


@pytest.mark.parametrize(
    "data",
    [_study_task(1, 5, 1), _study_task(2, 6, 1), paper(0.0)],
    ids=["one joint", "two joints", "no jerk weight"],
)
def test_tasks_that_may_not_settle_run_every_start(monkeypatch, data):
    from tjd.core.planner import SQP_EXTRA_STARTS

    calls = _count_starts(monkeypatch)
    assert tjd.plan(data).status == "optimal"
    assert len(calls) == 1 + SQP_EXTRA_STARTS


SKIP_CASES = [(3, 4, 1), (4, 7, 2), (3, 3, 4), (3, 6, 5), (5, 3, 7)]


@pytest.mark.parametrize(("n", "m", "seed"), SKIP_CASES)
def test_skipping_the_extra_starts_loses_nothing(monkeypatch, n, m, seed):
    # The same task with the extra starts forced: never better than the plan
    # that skipped them after a settled first start.
    from tjd.core import planner

    data = _study_task(n, m, seed)
    calls = _count_starts(monkeypatch)
    one = tjd.plan(data)
    assert len(calls) == 1  # the first start settled
    monkeypatch.setattr(planner, "_settled", lambda result: False)
    three = tjd.plan(data)
    assert one.status == three.status == "optimal"
    assert one.objective <= three.objective * (1 + 1e-9)
