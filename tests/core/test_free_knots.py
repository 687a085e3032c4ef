"""Free knots between waypoints: layout, contract, never worse than the paper's model,
near time-optimal."""

from __future__ import annotations

import copy

import jsonschema
import numpy as np
import pytest
from conftest import PAPER_TASK

import tjd
from tjd import InputError, Task
from tjd.core.free_knots import subdivide
from tjd.core.knots import KnotKind, knot_layout
from tjd.core.problem import Problem
from tjd.core.verify import dense_check, verify_trajectory
from tjd.schemas import load_schema

BUDGET_MS = 10_000.0  # the default cap; no test here comes near it


def paper(jerk_weight: float, free_knots: int, jerk_limit: float = 400.0, **changes) -> dict:
    data = copy.deepcopy(PAPER_TASK)
    data.update(
        weights={"time": 1.0, "jerk": jerk_weight},
        free_knots=free_knots,
        budget_ms=BUDGET_MS,
        **changes,
    )
    data["limits"]["jerk"] = [jerk_limit] * 3
    return data


def test_layout_orders_waypoints_virtual_and_free_knots():
    layout = knot_layout(4, 2)
    w, v, f = KnotKind.WAYPOINT, KnotKind.VIRTUAL, KnotKind.FREE
    assert layout.kinds == (w, v, f, f, w, f, f, w, f, f, v, w)
    np.testing.assert_array_equal(layout.waypoint_knots, [0, 4, 7, 11])
    assert knot_layout(4, 0).kinds == (w, v, w, w, v, w)
    assert knot_layout(2, 1).kinds == (w, v, f, v, w)


def test_pieces_of_a_split_interval_share_its_min_interval():
    np.testing.assert_array_equal(knot_layout(4, 0).min_intervals(0.03), [0.03] * 5)
    low = knot_layout(3, 2).min_intervals(0.03)  # w v f f w f f v w
    np.testing.assert_allclose(low, [0.03, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.03])
    assert low[0] == low[-1] == 0.03  # to and from the virtual knots: whole intervals


# One joint from a moving start: the k = 0 optimum crosses the gap from waypoint 1 to
# waypoint 2 in 28 ms, less than three min_intervals (10 ms).
SHORT_GAP = {
    "id": "short-gap",
    "joints": ["j0"],
    "waypoints": [[-14.5455], [7.6413], [8.9954], [42.8472]],
    "limits": {"velocity": [118.636], "acceleration": [386.018], "jerk": [2642.561]},
    "weights": {"time": 1.0, "jerk": 0.3},
    "start": {"velocity": [-58.692], "acceleration": [-30.116]},
    "budget_ms": BUDGET_MS,
}


@pytest.mark.parametrize("free_knots", (1, 2))
def test_a_gap_shorter_than_k_plus_one_min_intervals_is_never_worse(free_knots):
    # Split in three, each piece of that gap would break a bound of min_interval, so the
    # k = 0 optimum would not be in the family and the refinement started from an
    # infeasible point (k = 2 ended 0.5 % worse than k = 0); each piece's bound is its
    # share of min_interval.
    base = tjd.plan(SHORT_GAP)
    assert base.status == "optimal" and 0.01 < base.intervals[2] < 3 * 0.01
    task = Task.from_dict(dict(SHORT_GAP, free_knots=free_knots))
    problem = Problem(task)
    split = subdivide(problem, problem.states(np.asarray(base.intervals)), free_knots)
    assert problem.evaluate(split.intervals, split.position).feasible
    sol = tjd.plan(task)
    assert sol.status == "optimal" and sol.objective <= base.objective * (1 + 1e-12)
    verify_trajectory(sol.trajectory(), task)
    low = knot_layout(4, free_knots).min_intervals(task.min_interval)
    assert (np.asarray(sol.intervals) >= low * (1 - 1e-12)).all()


def test_verification_names_a_piece_below_its_share_of_min_interval():
    task = Task.from_dict(dict(SHORT_GAP, free_knots=2))
    problem = Problem(task)
    base = tjd.plan(SHORT_GAP)
    split = subdivide(problem, problem.states(np.asarray(base.intervals) * 0.3), 2)
    with pytest.raises(tjd.VerificationError, match=r"below min_interval 0.01 s / 3"):
        verify_trajectory(
            tjd.Trajectory(split.knot_times, split.position, split.acceleration), task
        )


def test_subdivided_paper_optimum_is_the_same_motion():
    task = Task.from_dict(paper(0.02, 0))
    problem = Problem(task)
    base = tjd.plan(task)
    split = subdivide(problem, problem.states(base.intervals), 2)
    t = np.linspace(0.0, base.duration, 301)
    for x, y in zip(
        base.trajectory().evaluate(t),
        tjd.Trajectory(split.knot_times, split.position, split.acceleration).evaluate(t),
        strict=True,
    ):
        np.testing.assert_allclose(x, y, atol=1e-9)


@pytest.mark.parametrize("jerk_weight", (0.0, 0.02, 0.3))
@pytest.mark.parametrize("free_knots", (1, 2))
def test_never_worse_than_the_paper_model_and_verified(jerk_weight, free_knots):
    base = tjd.plan(paper(jerk_weight, 0))
    task = Task.from_dict(paper(jerk_weight, free_knots))
    sol = tjd.plan(task)
    assert sol.ok and sol.objective <= base.objective * (1 + 1e-12)
    traj = sol.trajectory()
    verify_trajectory(traj, task)
    dense_check(traj, task, samples_per_interval=100)
    layout = knot_layout(4, free_knots)
    assert sol.knot_kinds == tuple(layout.names())
    assert len(sol.intervals) == layout.n_knots - 1 == len(sol.knot_times) - 1
    np.testing.assert_allclose(sol.knots[layout.waypoint_knots], task.waypoints, atol=1e-9)
    jsonschema.validate(sol.to_dict(), load_schema("solution"))


@pytest.mark.parametrize("jerk_limit, bound_s", ((400.0, 5.00), (1000.0, 4.85)))
def test_paper_minimum_time_with_two_free_knots(jerk_limit, bound_s):
    # Reference: the prototype (checked independently) reached ~4.99 s and ~4.84 s;
    # the paper's own model gives 5.965 s and 5.868 s.
    sol = tjd.plan(paper(0.0, 2, jerk_limit))
    assert sol.status == "optimal"
    assert sol.duration <= bound_s
    assert max(sol.peak["jerk"]) <= jerk_limit * (1 + 1e-9)


def test_moving_start_with_free_knots():
    data = paper(0.02, 1, start={"velocity": [-10, 20, 0], "acceleration": [0, 5, 0]})
    sol = tjd.plan(data)
    assert sol.ok
    _, v0, a0 = sol.trajectory().evaluate(0.0)
    np.testing.assert_allclose(v0, [-10, 20, 0], atol=1e-9)
    np.testing.assert_allclose(a0, [0, 5, 0], atol=1e-9)
    dense_check(sol.trajectory(), Task.from_dict(data))


def test_paper_model_solution_names_its_knots():
    sol = tjd.plan(paper(0.02, 0))
    assert sol.knot_kinds == ("waypoint", "virtual", "waypoint", "waypoint", "virtual", "waypoint")
    again = tjd.Solution.from_dict(sol.to_dict())
    assert again.knot_kinds == sol.knot_kinds


@pytest.mark.parametrize(
    "changes, code, path",
    [
        ({"free_knots": -1}, "invalid_task", "/free_knots"),
        ({"free_knots": 1.5}, "invalid_task", "/free_knots"),
        ({"free_knots": True}, "invalid_task", "/free_knots"),
        ({"free_knots": 2, "method": "ga"}, "invalid_value", "/free_knots"),
        ({"free_knots": 2000}, "too_large", "/free_knots"),
    ],
)
def test_free_knots_validation_names_the_field(changes, code, path):
    data = copy.deepcopy(PAPER_TASK)
    data.update(changes)
    with pytest.raises(InputError) as info:
        Task.from_dict(data)
    assert info.value.code == code and info.value.path == path


def test_free_knots_with_position_limits_are_accepted():
    # (refused until session 9; planned in tests/core/test_position_limits_tight.py)
    data = copy.deepcopy(PAPER_TASK)
    data["limits"]["position_min"] = [-180, -180, -180]
    data["free_knots"] = 1
    task = Task.from_dict(data)
    assert task.free_knots == 1 and task.limits.position_min is not None


def test_integral_number_is_accepted_as_the_integer():
    data = copy.deepcopy(PAPER_TASK)
    data["free_knots"] = 2.0
    assert Task.from_dict(data).free_knots == 2


def test_spacing_term_is_zero_for_even_spacing_and_counts_free_knots_only():
    import casadi as ca

    from tjd.core.solvers.model import _spacing_term
    from tjd.core.solvers.structure import Backend, StructureKey

    key = StructureKey(3, 1, True, True, Backend.IPOPT, free_knots=1)
    # knots: waypoint, virtual, free, waypoint, free, virtual, waypoint (6 intervals)
    h = ca.SX.sym("h", key.n_intervals)
    term = ca.Function("term", [h], [_spacing_term(key, h)])
    assert float(term([1.0, 2.0, 2.0, 3.0, 3.0, 5.0])) == 0.0
    # only the free knots (2 and 4) count: (2 - 1)^2 / 3 + (3 - 1)^2 / 4
    assert float(term([9.0, 2.0, 1.0, 3.0, 1.0, 7.0])) == pytest.approx(1 / 3 + 1)


@pytest.mark.parametrize(
    ("m", "seed", "samples"),
    # N = 7, M = 10: matrix expressions, continuous velocity rows, the spacing term;
    # M = 30 (1,737 variables): the two stages, to IPOPT's tolerance
    ((10, 0, 50), (10, 1, 50), (30, 0, 20), (30, 1, 20)),
)
def test_seven_joints_converge_with_free_knots(m, seed, samples):
    from test_solvers import random_task

    task = random_task(7, m, seed)
    base = tjd.plan(task)
    sol = tjd.plan(task.with_changes(free_knots=2))
    assert base.status == sol.status == "optimal"
    assert sol.objective < base.objective
    dense_check(sol.trajectory(), task, samples_per_interval=samples)


def test_large_free_knot_models_solve_in_two_stages_small_and_paper_ones_in_one():
    from test_solvers import random_task

    from tjd.core.solvers import simultaneous
    from tjd.core.solvers.ipopt_model import FREE_KNOT_SCALAR_VARIABLES
    from tjd.core.solvers.structure import structure_key

    large = structure_key(Problem(random_task(7, 10, 0)), 2)
    small = structure_key(Problem(Task.from_dict(paper(0.02, 2))), 2)
    assert large.n_variables > FREE_KNOT_SCALAR_VARIABLES >= small.n_variables
    assert simultaneous._built(large).first is not None
    assert simultaneous._built(small).first is None
    assert simultaneous._built(structure_key(Problem(random_task(7, 10, 0)))).key.free_knots == 0


class _Stage:
    """A stand-in for a built IPOPT: records its inputs, returns fixed outputs."""

    def __init__(self, x: float, iterations: int) -> None:
        self.x, self.iterations, self.calls = x, iterations, []

    def __call__(self, **inputs):
        self.calls.append(inputs)
        return {"x": np.full(2, self.x), "lam_x": np.full(2, -1.0), "lam_g": np.full(1, 2.0)}

    def stats(self):
        return {"iter_count": self.iterations, "success": True, "return_status": "Solve_Succeeded"}


def test_second_stage_starts_at_the_first_stages_primal_dual_point():
    from tjd.core.solvers.continuation import solve_in_stages

    first, second = _Stage(1.5, 7), _Stage(2.5, 11)
    inputs = {"x0": np.zeros(2), "p": np.ones(3)}
    run = solve_in_stages(first, second, inputs, lambda seconds: False)
    out, stats = run.outputs, run.stats
    assert first.calls == [inputs]
    (warm,) = second.calls
    assert warm["x0"].tolist() == [1.5, 1.5] and warm["p"] is inputs["p"]
    assert warm["lam_x0"].tolist() == [-1.0, -1.0] and warm["lam_g0"].tolist() == [2.0]
    assert out["x"].tolist() == [2.5, 2.5] and stats["iter_count"] == 18


def test_a_budget_cut_first_stage_is_the_answer():
    from tjd.core.solvers.continuation import solve_in_stages

    first, second = _Stage(1.5, 7), _Stage(2.5, 11)
    run = solve_in_stages(first, second, {"x0": np.zeros(2)}, lambda seconds: True)
    out, stats = run.outputs, run.stats
    assert second.calls == [] and out["x"].tolist() == [1.5, 1.5] and stats["iter_count"] == 7


def test_a_non_finite_first_stage_leaves_the_start_as_it_was():
    from tjd.core.solvers.continuation import solve_in_stages

    first, second = _Stage(np.nan, 7), _Stage(2.5, 11)
    inputs = {"x0": np.zeros(2)}
    solve_in_stages(first, second, inputs, lambda seconds: False)
    assert second.calls == [inputs]


@pytest.mark.parametrize(("first_ends_s", "second_runs"), ((60.0, True), (90.0, False)))
def test_the_second_stage_starts_only_when_its_start_fits_the_budget(first_ends_s, second_runs):
    # IPOPT's set-up and first iteration cannot be cut: the second stage starts only
    # when two of the first stage's mean iterations (here 7 in first_ends_s) fit
    from tjd.core.solvers.continuation import solve_in_stages
    from tjd.core.solvers.watch import IterationWatch

    readings = iter([0.0, 0.0, first_ends_s, first_ends_s])
    clock = lambda: next(readings)  # noqa: E731
    watch = IterationWatch("watch_test_stages", 2, 1, 3)
    watch.reset(100.0, clock)  # deadline 100 s
    first, second = _Stage(1.5, 7), _Stage(2.5, 11)
    out = solve_in_stages(first, second, {"x0": np.zeros(2)}, watch.stop_unless, clock).outputs
    assert (len(second.calls) == 1) is second_runs and watch.deadline_hit is not second_runs
    assert out["x"].tolist() == ([2.5, 2.5] if second_runs else [1.5, 1.5])


def _ticking_clock():
    """A clock that reads one second later at every reading."""
    ticks = iter(range(100_000))
    return lambda: float(next(ticks))


def test_a_deadline_in_the_first_stage_ends_the_solve_with_its_iterates():
    from test_solvers import random_task

    from tjd.core.free_knots import refine_with_free_knots
    from tjd.core.solvers.simultaneous import solve_simultaneous

    task = random_task(7, 10, 0)
    problem, base = Problem(task), tjd.plan(task)
    start = subdivide(problem, problem.states(base.intervals), 2)
    result = solve_simultaneous(
        problem, start.intervals, deadline=6.0, clock=_ticking_clock(), start=start, free_knots=2
    )
    assert result.deadline_hit and not result.converged
    assert 0 < result.iterations < 6  # inside the first stage (60-110 iterations uncut)
    plan = refine_with_free_knots(problem, base.intervals, 2, deadline=6.0, clock=_ticking_clock())
    assert plan.objective <= base.objective * (1 + 1e-9) and not plan.converged


def test_the_solver_takes_the_share_only_for_pieces_that_need_it():
    # The share on every piece cost IPOPT 10-80 % more iterations at M = 50-200; only
    # the pieces of the short gap (interval 2 of the k = 0 optimum, 28 ms) get it.
    from tjd.core.solvers.simultaneous import _interval_bounds

    base = tjd.plan(SHORT_GAP)
    task = Task.from_dict(dict(SHORT_GAP, free_knots=2))
    problem = Problem(task)
    split = subdivide(problem, problem.states(np.asarray(base.intervals)), 2)
    bounds = _interval_bounds(problem, split.intervals)
    short = split.intervals < task.min_interval
    assert short.sum() == 3  # the three pieces of that gap
    np.testing.assert_array_equal(bounds[short], task.min_interval / 3)
    np.testing.assert_array_equal(bounds[~short], task.min_interval)
