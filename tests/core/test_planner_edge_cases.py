"""Edge cases the seeded fuzz of tjd.plan found: each task as the fuzz made it."""

from __future__ import annotations

import pytest

import tjd
from tjd import Task
from tjd.core import planner
from tjd.core.task import TaskDefaults
from tjd.core.verify import dense_check


def _column(values: str) -> list[list[float]]:
    """One joint's waypoints, shape (M, 1), from their values separated by spaces."""
    return [[float(q)] for q in values.split()]


DEFAULTS = TaskDefaults(max_budget_ms=120_000.0)

#: 1 joint, M = 18, min_interval 0.1, a moving start: the first start's SQP stops
#: short ("search direction too small") at a verified 60.009158173, its IPOPT fallback
#: reports Infeasible_Problem_Detected; both extra starts converge to 60.009158177.
STOPPED_SHORT = {
    "id": "fz42",
    "joints": ["j0"],
    "waypoints": _column(
        "-28.0787 -26.3643 -11.4075 -2.6839 2.7103 1.8106 24.51 4.2611 20.8192 "
        "-0.3378 -4.8161 15.4535 -4.2692 -19.8862 -15.0744 -2.5509 15.9379 14.4199"
    ),
    "limits": {"velocity": [66.568], "acceleration": [50.899], "jerk": [471.693]},
    "weights": {"time": 1.0, "jerk": 2.0},
    "start": {"velocity": [26.413], "acceleration": [19.272]},
    "min_interval": 0.1,
    "budget_ms": 60_000,
}

#: 1 joint, M = 19 (a repeated waypoint), min_interval 0.001, binding position limits,
#: an end velocity: IPOPT from the scaled guess (the repeated waypoint's interval on its
#: bound) ran 1000 iterations without a feasible point; SLSQP stopped at 50.90.
NO_FEASIBLE_FIRST_START = {
    "id": "fz62",
    "joints": ["j0"],
    "waypoints": _column(
        "5.9936 5.9306 3.7474 5.3933 0.7155 6.9024 7.5497 1.7205 -4.2659 "
        "-4.2659 -8.0972 -6.5692 -5.4591 -4.8047 -0.8159 -6.3158 -0.3729 -1.3792 -7.624"
    ),
    "limits": {
        "velocity": [151.116],
        "acceleration": [389.505],
        "position_min": [-22.186],
        "position_max": [21.638],
    },
    "weights": {"time": 1.0, "jerk": 0.05},
    "end": {"velocity": [59.233]},
    "min_interval": 0.001,
    "budget_ms": 60_000,
}


def _plan_recording(task: dict, monkeypatch) -> tuple[tjd.Solution, list]:
    """tjd.plan(task) and every result of the simultaneous formulation's solves, in order."""
    results = []
    solve = planner.solve_simultaneous

    def recorded(*args, **kwargs):
        results.append(solve(*args, **kwargs))
        return results[-1]

    monkeypatch.setattr(planner, "solve_simultaneous", recorded)
    return tjd.plan(task, defaults=DEFAULTS), results


def test_converged_extra_starts_make_an_unconverged_first_start_optimal(monkeypatch):
    sol, results = _plan_recording(STOPPED_SHORT, monkeypatch)
    # the case itself: the first start stopped short, the extra starts converged
    assert [r.converged for r in results] == [False, True, True]
    assert not results[0].deadline_hit and results[0].best_feasible is not None
    assert sol.status == "optimal"  # was `feasible`
    converged = min(r.best_objective for r in results[1:])
    assert sol.objective <= converged
    assert sol.objective == pytest.approx(60.0091581, abs=1e-6)
    dense_check(sol.trajectory(), Task.from_dict(STOPPED_SHORT, DEFAULTS))


def test_a_repeated_waypoint_on_its_min_interval_with_binding_position_limits_is_optimal():
    # Was `feasible` at 50.90 after 15 s (IPOPT's 1000 iterations from the scaled guess,
    # whose repeated waypoint's interval sat on its bound, then SLSQP 3 x 300); the large
    # moving-start plans' start at the rest problem's local start (main, 5f07688) converges.
    sol = tjd.plan(NO_FEASIBLE_FIRST_START, defaults=DEFAULTS)
    assert sol.status == "optimal"
    # a local optimum of min_interval 0.01 keeps every interval over 0.028, so it is one here
    assert sol.objective <= 48.7757
    dense_check(sol.trajectory(), Task.from_dict(NO_FEASIBLE_FIRST_START, DEFAULTS))
