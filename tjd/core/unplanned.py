"""The answer to a task for which no verified trajectory was found: why, in the contract's words.

Usually ``infeasible``. But when the task's solver is not built and its build
did not fit the budget (:func:`~tjd.core.solvers.simultaneous.ready_within`),
or this plan built it and the build took the budget (a loaded machine's
builds overrun their estimates), the plan had only the closed-form point,
which from a moving start (a replace), or with position limits, need not
meet the limits: the task may well be feasible, the planner
just cannot plan it yet. That is answered ``rejected`` with code ``busy``
("cannot take it now", docs/contracts.md), naming the shape, the build
estimate and the budget, so that the client retries once the solver is built
(a daemon worker builds it right after this answer; in-process
``tjd.build_wanted()`` does).
"""

from __future__ import annotations

from ..errors import ErrorCode, InfeasibleError, InputError
from .problem import Problem
from .solution import Solution
from .solvers.simultaneous import structure_key, wanted_builds
from .task import Method, Task

__all__ = ["unplanned"]


def unplanned(
    task: Task, problem: Problem, finished: bool, solve_ms: float, *, built_here: bool = False
) -> Solution:
    """The Solution for ``task`` when no candidate met the limits (``finished``: the search
    converged, not cut by the budget; ``solve_ms`` the time spent [ms]; ``built_here``:
    this plan's builds took half its budget, and the budget is spent)."""
    waiting = _waiting_build(task, problem)
    if waiting is None and built_here and task.method is Method.SQP:
        waiting = _budget_spent_building(task, problem)
    if waiting is not None:
        return Solution.from_error(task.id, waiting, method=task.method, solve_ms=solve_ms)
    reason = "no trajectory meets the limits"
    if not problem.rests_at_ends:
        reason += " from the given start/end state"
    elif task.limits.position_min is not None or task.limits.position_max is not None:
        reason += " (position limits cannot be met by any timing found)"
    if not finished:  # (no timing in the message: the same task, the same bytes)
        reason += (
            "; none was found before the search stopped (the budget ran out or the "
            "optimisers stopped short), which is no proof that none exists"
        )
    return Solution.from_error(
        task.id, InfeasibleError(reason), method=task.method, solve_ms=solve_ms
    )


def _waiting_build(task: Task, problem: Problem) -> InputError | None:
    """``busy`` when the plan went without its solver because the build did not fit."""
    if task.method is not Method.SQP:
        return None
    key = structure_key(problem)
    if key not in wanted_builds():
        return None
    return InputError(
        ErrorCode.BUSY,
        f"not planned yet: the solver for this task's shape ({key.description}) is not "
        f"built, and its build (estimated {1000.0 * key.build_seconds:.0f} ms, once per "
        f"worker) does not fit the budget of {task.budget_ms:g} ms; from this start no "
        "closed-form point meets the limits. The solver is being built now (a daemon worker "
        "builds it after this answer; in Python tjd.build_wanted() does): retry",
    )


def _budget_spent_building(task: Task, problem: Problem) -> InputError:
    """``busy`` when this plan built its solvers and the search then ran out of budget.

    A build cannot be cut, and its estimate (:attr:`StructureKey.build_seconds`) is a
    quiet machine's: on a loaded one the builds can take the whole budget, and the
    answer "infeasible" would be the budget's, not the task's. Built now, a retry plans.
    """
    key = structure_key(problem)
    return InputError(
        ErrorCode.BUSY,
        f"not planned yet: this plan built the solver for its shape ({key.description}), "
        f"and the build took the budget of {task.budget_ms:g} ms before a trajectory meeting "
        "the limits was found; from this start no closed-form "
        "point meets the limits. The solver is built now: retry, or give a larger budget",
    )
