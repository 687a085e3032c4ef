"""Warming up a process's solvers: the structures a daemon's first plans need, built
before it reports ready (a build costs tens of ms to a second, once per process and
structure: :mod:`tjd.core.solvers.cache`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..resources import config_path
from .planner import plan
from .problem import Problem
from .solvers.simultaneous import warm_up as build_structure
from .task import Task, Weights
from .taskfile import read_task_file

__all__ = ["warm_up", "warm_up_tasks"]


def warm_up(free_knots: int = 0) -> None:
    """Plan :func:`warm_up_tasks` once each.

    The solvers of the simultaneous formulation are built per problem
    structure and cached (a build costs tens of ms, 165 ms with position
    limits); a daemon worker calls this before the daemon reports ready so
    that its first plan of those shapes, the demo's, the examples' and a
    real arm's (which has position limits, binding or not), pays no build. A daemon whose
    config plans with free knots (``planner.free_knots``) warms those
    structures up too (the paper task's with two free knots per gap builds
    in about 40 ms, two thirds of that first plan's time).
    """
    for task in warm_up_tasks(free_knots):
        plan(task)
        # A plan need not build every structure its task can use: with position limits
        # that do not bind, the plan without them answers, and the structure with
        # position rows (the one a plan near its limits needs: 165 ms) stays unbuilt.
        build_structure(Problem(task), task.free_knots)


def warm_up_tasks(free_knots: int = 0) -> list[Task]:
    """The embedded paper task with and without a jerk weight and with position limits
    (that do not bind); with ``free_knots`` > 0 each also with that many free knots per
    gap. Budgets no warm-up runs out of."""
    task = Task.from_dict(read_task_file(config_path("paper-3dof.yaml")))
    reach = float(np.max(np.abs(task.waypoints))) + 180.0  # limits that do not bind
    limited = replace(
        task.limits,
        position_min=np.full(task.n_joints, -reach),
        position_max=np.full(task.n_joints, reach),
    )
    shapes = [
        task.with_changes(weights=Weights(task.weights.time, jerk_weight))
        for jerk_weight in (task.weights.jerk, 0.0)
    ] + [task.with_changes(limits=limited)]
    return [
        shape.with_changes(budget_ms=10_000.0, free_knots=knots)
        for shape in shapes
        for knots in sorted({0, free_knots})
    ]
