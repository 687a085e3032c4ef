"""Built solvers: the cache, builds left for between plans, and plans that cannot wait."""

from __future__ import annotations

import pytest
from test_solvers import random_task

import tjd
from tjd.core.problem import Problem
from tjd.core.solvers import simultaneous
from tjd.core.solvers.cache import BuiltCache
from tjd.core.solvers.structure import structure_key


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
