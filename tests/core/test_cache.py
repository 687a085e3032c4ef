"""Built solvers: the cache, builds left for between plans, and plans that cannot wait."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_TASK
from test_position_limits_tight import TIGHT
from test_solvers import random_task

import tjd
from tjd.core.problem import Problem
from tjd.core.solvers import simultaneous
from tjd.core.solvers.cache import BuiltCache
from tjd.core.solvers.structure import Backend, structure_key
from tjd.core.task import BoundaryState, Method


class _Builds:
    """A build function that counts its calls."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __call__(self, key: str) -> str:
        self.calls.append(key)
        if key == "bad":
            raise RuntimeError("cannot build")
        return key.upper()


def test_each_key_is_built_once_and_the_least_recent_goes():
    builds = _Builds()
    cache = BuiltCache(builds, size=2)
    assert [cache.get(k) for k in ("a", "b", "a", "c", "a")] == ["A", "B", "A", "C", "A"]
    assert builds.calls == ["a", "b", "c"]  # "b" was the least recently used
    assert cache.ready("a") and cache.ready("c") and not cache.ready("b")


def test_wanted_keys_are_built_between_plans_once():
    builds = _Builds()
    cache = BuiltCache(builds, size=4)
    cache.get("a")
    for key in ("b", "a", "c", "b"):  # "a" is built already
        cache.want(key)
    assert cache.wanted() == ["b", "c"] and builds.calls == ["a"]
    assert cache.build_wanted() == 2 and builds.calls == ["a", "b", "c"]
    assert cache.ready("b") and cache.ready("c") and cache.wanted() == []
    assert cache.build_wanted() == 0


def test_a_wanted_key_that_cannot_be_built_raises_and_is_not_wanted_again():
    builds = _Builds()
    cache = BuiltCache(builds, size=4)
    cache.want("bad")
    with pytest.raises(RuntimeError, match="cannot build"):
        cache.build_wanted()
    assert cache.wanted() == [] and not cache.ready("bad")


def _frozen() -> float:
    # time stands still: a budget the build estimate exceeds stays exceeded, and a
    # solver that starts never reaches the deadline
    return 0.0


def test_a_plan_that_cannot_afford_the_build_answers_without_it(monkeypatch):
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = random_task(7, 16, 0).with_changes(budget_ms=50.0)
    key = structure_key(Problem(task))
    assert key.first_iteration_seconds < 0.05 < key.build_seconds  # only the build is too long
    sol = tjd.plan(task, clock=_frozen)
    assert sol.status == "feasible"  # the locally rescaled guess, verified
    assert simultaneous.solvers.wanted() == [key]
    assert simultaneous.build_wanted() == 1 and simultaneous.solvers.ready(key)
    again = tjd.plan(task, clock=_frozen)
    assert again.status == "optimal" and again.objective < sol.objective


def test_a_small_shape_that_cannot_afford_its_build_answers_without_it(monkeypatch):
    # SQP + qpOASES shapes built inline before: N = 1, M = 18 at 100 ms took 289 ms
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = random_task(1, 18, 0).with_changes(budget_ms=100.0)
    key = structure_key(Problem(task))
    assert key.backend is Backend.SQP_QPOASES and key.build_seconds > 0.1
    sol = tjd.plan(task, clock=_frozen)
    assert sol.status == "feasible" and not simultaneous.solvers.ready(key)
    assert simultaneous.solvers.wanted() == [key] and simultaneous.build_wanted() == 1
    again = tjd.plan(task, clock=_frozen)
    assert again.status == "optimal" and again.objective < sol.objective


def test_free_knots_that_cannot_afford_the_build_keep_the_paper_models_optimum(monkeypatch):
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = random_task(7, 10, 0).with_changes(budget_ms=150.0)
    base_key, key = structure_key(Problem(task)), structure_key(Problem(task), 2)
    assert base_key.build_seconds < 0.15 < key.build_seconds
    base = tjd.plan(task, clock=_frozen)
    sol = tjd.plan(task.with_changes(free_knots=2), clock=_frozen)
    assert base.status == "optimal" and sol.status == "feasible"
    assert sol.objective == pytest.approx(base.objective, rel=1e-9)
    assert len(sol.knot_kinds) > len(base.knot_kinds)  # the same motion, free knots laid out
    assert simultaneous.solvers.wanted() == [key] and simultaneous.build_wanted() == 1
    again = tjd.plan(task.with_changes(free_knots=2), clock=_frozen)
    assert again.status == "optimal" and again.objective < base.objective


def test_one_shot_tools_build_what_the_budget_could_not_and_plan_again(monkeypatch):
    from tjd.core.planner import plan_built

    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = random_task(7, 16, 1).with_changes(budget_ms=50.0)
    sol = plan_built(task, clock=_frozen)  # tjd plan, tjd sweep
    assert sol.status == "optimal" and simultaneous.solvers.wanted() == []
    assert plan_built(task, clock=_frozen).to_dict() == sol.to_dict()  # built: one plan


def _moving(task, velocity: float, acceleration: float = 0.0):
    """``task`` from a moving start: joint 1 at ``velocity`` [deg/s] and ``acceleration``
    [deg/s^2] (a replace's hand-over state), the others at rest."""
    v, a = np.zeros(task.n_joints), np.zeros(task.n_joints)
    v[0], a[0] = velocity, acceleration
    return task.with_changes(start=BoundaryState(v, a))


def test_a_moving_start_that_cannot_wait_for_its_build_is_busy_not_infeasible(monkeypatch):
    # The smallest reproduction of issue 9's answer "infeasible ... within the time budget"
    # for a feasible task: N = 7, M = 3 is the smallest 7-joint interior-point shape, and
    # any of them at a 100 ms budget (its build is 0.1 s + the per-row estimate); from a
    # moving start the closed-form point misses the limits.
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = _moving(random_task(7, 3, 0).with_changes(budget_ms=100.0), 20.0)
    key = structure_key(Problem(task))
    assert key.backend is Backend.INTERIOR and key.build_seconds > 0.1
    sol = tjd.plan(task, clock=_frozen)
    assert sol.status == "rejected" and sol.error["code"] == "busy", sol.error
    message = sol.error["message"]
    assert "7 joints x 3 waypoints, interior" in message  # the shape
    assert f"estimated {1000 * key.build_seconds:.0f} ms" in message  # the build
    assert "budget of 100 ms" in message and "being built" in message and "retry" in message
    assert simultaneous.solvers.wanted() == [key]
    assert simultaneous.build_wanted() == 1
    again = tjd.plan(task, clock=_frozen)  # the retry: the task was feasible all along
    assert again.status == "optimal" and again.knots is not None


def test_a_rest_to_rest_task_that_cannot_wait_is_still_answered(monkeypatch):
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    sol = tjd.plan(random_task(7, 3, 0).with_changes(budget_ms=100.0), clock=_frozen)
    assert sol.status == "feasible"  # the closed-form point meets the limits: no busy


def test_a_genuinely_infeasible_moving_start_is_still_infeasible(monkeypatch):
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    task = random_task(7, 3, 0).with_changes(budget_ms=100.0)
    # A start over the velocity limit: known without any solver, cold or not.
    over = tjd.plan(_moving(task, 120.0), clock=_frozen)
    assert over.status == "infeasible" and "exceeds the velocity limit" in over.error["message"]
    assert simultaneous.solvers.wanted() == []
    # 99 deg/s, accelerating at 149 deg/s^2 towards the 100 deg/s limit with a 600 deg/s^3
    # jerk limit: the velocity passes 100 before the acceleration can reach 0 (at least
    # 99 + 149^2 / 1200 = 117.5). Known without any solver too (tjd.core.feasibility).
    doomed = _moving(task, 99.0, 149.0)
    sol = tjd.plan(doomed, clock=_frozen)
    assert sol.status == "infeasible" and "117.5" in sol.error["message"]
    assert simultaneous.solvers.wanted() == []
    # -99.9 at -10 passes that check (-99.98): cold, the planner cannot tell (busy); with
    # the solver built its search finds no point (no proof: a better start may one day)
    doomed = _moving(task, -99.9, -10.0)
    assert tjd.plan(doomed, clock=_frozen).error["code"] == "busy"
    assert simultaneous.build_wanted() == 1
    built = tjd.plan(doomed.with_changes(budget_ms=10_000.0))
    assert built.status == "infeasible" and built.error["code"] == "infeasible", built.error


def test_ga_never_answers_busy_for_a_build(monkeypatch):
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(simultaneous._build, 8))
    simultaneous.solvers.want(structure_key(Problem(random_task(7, 3, 0))))
    doomed = _moving(random_task(7, 3, 0).with_changes(budget_ms=200.0, seed=0), 99.0, 149.0)
    sol = tjd.plan(doomed.with_changes(method=Method.GA), clock=_frozen)
    assert sol.status == "infeasible"  # ga builds no solver: the budget's verdict stands


class _SlowBuildClock:
    """A clock that a build advances by ``build_s`` (a loaded machine's builds overrun
    their estimates; :attr:`StructureKey.build_seconds` is a quiet one's)."""

    def __init__(self, build_s: float) -> None:
        self.now, self.build_s = 0.0, build_s

    def __call__(self) -> float:
        return self.now

    def build(self, key):
        self.now += self.build_s
        return simultaneous._build(key)


def test_a_plan_whose_own_builds_took_its_budget_is_busy_not_infeasible(monkeypatch):
    # The paper task with limits on its waypoints' range: the closed-form point breaks
    # them. Cold, in `tjd plan` on a machine at load 4, its two builds took 1.2 s of a
    # 1,000 ms budget (estimated 0.2 s each) and it answered "infeasible".
    clock = _SlowBuildClock(build_s=0.6)
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(clock.build, 8))
    task = tjd.Task.from_dict(
        dict(PAPER_TASK, budget_ms=1000.0, limits=dict(PAPER_TASK["limits"], **TIGHT))
    )
    sol = tjd.plan(task, clock=clock)
    assert sol.status == "rejected" and sol.error["code"] == "busy", sol.error
    message = sol.error["message"]
    assert "3 joints x 4 waypoints" in message and "budget of 1000 ms" in message
    assert "retry" in message and simultaneous.solvers.wanted() == []
    again = tjd.plan(task, clock=clock)  # built now: the retry plans
    assert again.status == "optimal"


def test_one_shot_tools_plan_again_when_their_own_builds_took_the_budget(monkeypatch):
    from tjd.core.planner import plan_built

    clock = _SlowBuildClock(build_s=0.6)
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(clock.build, 8))
    task = dict(PAPER_TASK, budget_ms=1000.0, limits=dict(PAPER_TASK["limits"], **TIGHT))
    assert plan_built(task, clock=clock).status == "optimal"


def test_a_search_that_converged_after_building_stays_infeasible(monkeypatch):
    # Built within the budget and searched to the end: the verdict is the task's.
    clock = _SlowBuildClock(build_s=0.0)
    monkeypatch.setattr(simultaneous, "solvers", BuiltCache(clock.build, 8))
    task = random_task(7, 3, 0).with_changes(budget_ms=10_000.0)
    doomed = _moving(task, 99.0, 149.0)  # cannot brake before the velocity limit
    sol = tjd.plan(doomed, clock=clock)
    assert sol.status == "infeasible" and sol.error["code"] == "infeasible", sol.error
