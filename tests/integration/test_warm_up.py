"""Workers warm up before they report ready: the structures of the config's free knots too."""

from __future__ import annotations

import threading
from typing import Any

import pytest

from tjd.core.solution import Solution
from tjd.core.task import TaskDefaults
from tjd.daemon.workers import PlannerPool

pytestmark = pytest.mark.integration


def built_warm_up_job(payload: Any, defaults: Any) -> dict[str, Any]:
    """Stands in for plan_job: how many of the warm-up tasks with ``payload['free_knots']``
    per gap have their solvers built in this worker, as the Solution's ``iterations``
    (a field the pool passes through as it is). Plans nothing itself."""
    from tjd.core.problem import Problem
    from tjd.core.solvers import simultaneous
    from tjd.core.warm_up import warm_up_tasks

    free_knots = payload["free_knots"]
    tasks = [task for task in warm_up_tasks(free_knots) if task.free_knots == free_knots]
    built = sum(
        simultaneous.solvers.ready(simultaneous.structure_key(Problem(task), free_knots))
        for task in tasks
    )
    return {"task_id": payload["id"], "status": "optimal", "error": None, "iterations": built}


def _built_count(defaults: TaskDefaults | None, free_knots: int) -> int:
    """In a fresh one-worker pool with ``defaults``: how many warm-up structures with
    ``free_knots`` per gap its worker had built before its first job."""
    done: list[Solution] = []
    answered = threading.Event()

    def collect(solution: Solution) -> None:
        done.append(solution)
        answered.set()

    with PlannerPool(1, defaults, job=built_warm_up_job) as pool:
        pool.start()
        payload = {"id": "probe", "free_knots": free_knots}
        pool.submit(payload, budget_ms=30_000, callback=collect, task_id="probe")
        assert answered.wait(60), "no answer from the worker"
    (solution,) = done
    assert solution.status == "optimal", solution
    return int(solution.iterations)


def test_workers_warm_up_the_free_knots_the_config_plans_with() -> None:
    # planner.free_knots = 2: the paper task's three warm-up shapes with two free knots
    # per gap are built before the worker is ready, so the first such plan builds nothing.
    assert _built_count(TaskDefaults(free_knots=2), 2) == 3
    # The control: without free knots in the config, those structures are not built.
    assert _built_count(None, 2) == 0
    assert _built_count(None, 0) == 3
