"""The planner facade: task in, verified Solution out.

:func:`plan` is the Python API; :func:`plan_payload` is what the daemon
calls on raw wire bytes and never raises for bad input: every outcome,
rejections included, is a :class:`~tjd.core.solution.Solution`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from functools import partial
from typing import Any, NamedTuple

import numpy as np

from ..errors import ErrorCode, InfeasibleError, InputError, TjdError
from .decode import decode_task
from .free_knots import refine_with_free_knots
from .knots import knot_layout
from .problem import Evaluation, Problem
from .solution import Solution
from .solvers.ga import solve_ga
from .solvers.reduced import SqpResult, solve_sqp, sqp_iteration_seconds
from .solvers.simultaneous import (
    Backend,
    build_seconds,
    build_wanted,
    ready_within,
    solve_simultaneous,
    structure_key,
)
from .solvers.start import local_start
from .spline import KnotStates
from .task import METHODS, Task, TaskDefaults
from .trajectory import Trajectory
from .unplanned import unplanned
from .verify import verify_trajectory

__all__ = [
    "SETTLED_ITERATIONS",
    "SETTLING_JOINTS",
    "SETTLING_POSITION_SLACK",
    "SQP_EXTRA_STARTS",
    "may_settle",
    "plan",
    "plan_built",
    "plan_payload",
    "takes_proximal_first_step",
]

#: Seeded extra SLSQP starts beyond the paper's initial guess (budget permitting).
SQP_EXTRA_STARTS = 2
#: Tasks of fewer joints always run the extra starts (:func:`may_settle`).
SETTLING_JOINTS = 3
#: A first SQP + qpOASES start converged within this many iterations, without the
#: IPOPT fallback, needs no extra starts where :func:`may_settle` (docs/solver.md).
SETTLED_ITERATIONS = 20
#: With position limits, a settled answer also keeps this fraction of each limit's
#: span inside it (:func:`_settled_inside`).
SETTLING_POSITION_SLACK = 1e-6


def plan(
    task: Task | Mapping[str, Any],
    *,
    method: str | None = None,
    budget_ms: float | None = None,
    defaults: TaskDefaults | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> Solution:
    """Plan ``task`` and return a verified Solution.

    ``task`` is a :class:`Task` or a mapping (validated; raises
    :class:`InputError`). ``method`` and ``budget_ms`` override the task's.
    Infeasible tasks give status ``infeasible`` with the reason in ``error``; a task
    whose new shape's solver the budget could not build, and which the closed-form
    point does not answer, ``rejected`` with code ``busy`` (:mod:`tjd.core.unplanned`).
    """
    t_start = clock()
    if not isinstance(task, Task):
        task = Task.from_dict(task, defaults)
    if method is not None:
        if method not in METHODS:
            raise InputError(
                "invalid_task", f"must be one of {', '.join(METHODS)}, got {method!r}", "/method"
            )
        task = task.with_changes(method=method)
    if budget_ms is not None:
        if not budget_ms > 0:
            raise InputError("invalid_value", f"must be > 0, got {budget_ms!r}", "/budget_ms")
        task = task.with_changes(budget_ms=float(budget_ms))
    budget_s = task.budget_ms / 1000.0
    deadline = t_start + budget_s

    def elapsed_ms() -> float:
        return (clock() - t_start) * 1000.0

    try:
        problem = Problem(task)
    except InfeasibleError as exc:
        return Solution.from_error(task.id, exc, method=task.method, solve_ms=elapsed_ms())
    built_before_s = build_seconds()

    candidates, finished, iterations = _optimise(task, problem, deadline, clock)
    best: Evaluation | None = None
    for h, ev in candidates:
        # A candidate that the solver evaluated already (the same model and
        # code) is not solved again.
        ev = problem.evaluate(h) if ev is None else ev
        if ev.feasible and (best is None or ev.objective < best.objective):
            best = ev
    if best is None:  # infeasible, or (a new shape's solver not built) busy
        # this plan's own builds took half its budget, and nine tenths of it are spent
        built_here = (
            build_seconds() - built_before_s >= 0.5 * budget_s
            and clock() > deadline - 0.1 * budget_s
        )
        return unplanned(task, problem, finished, elapsed_ms(), built_here=built_here)

    best_h, positions, states = best.intervals, None, best.states
    if task.free_knots > 0:
        refined = refine_with_free_knots(
            problem, best_h, task.free_knots, deadline=deadline, clock=clock
        )
        best_h, positions, states = refined.intervals, refined.knot_positions, None
        finished = finished and refined.converged
        iterations += refined.iterations
    return _verified_solution(
        task,
        problem,
        best_h,
        positions,
        "optimal" if finished else "feasible",
        iterations,
        elapsed_ms(),
        states,
    )


def plan_built(task: Task | Mapping[str, Any], **options: Any) -> Solution:
    """:func:`plan`; when its budget could not pay for a new shape's solver, that solver is
    built (:func:`build_wanted`, outside the budget) and the task planned again: for
    one-shot tools (``tjd plan``, ``tjd sweep``). ``options``: :func:`plan`'s."""
    solution = plan(task, **options)
    # (busy without a wanted build: this plan's own builds took its budget)
    retry = solution.error is not None and solution.error["code"] == ErrorCode.BUSY
    return plan(task, **options) if build_wanted() or retry else solution


def _verified_solution(
    task: Task,
    problem: Problem,
    h: np.ndarray,
    knot_positions: np.ndarray | None,
    status: str,
    iterations: int,
    solve_ms: float,
    states: KnotStates | None = None,
) -> Solution:
    """The Solution for intervals ``h`` (and free knots' positions), checked by independent code.

    ``states``: the spline through ``h`` when the caller has it (the same
    :meth:`Problem.states`); the checks themselves never reuse the optimiser's.
    """
    ks = problem.states(h, knot_positions=knot_positions) if states is None else states
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    peaks = verify_trajectory(traj, task)  # raises VerificationError: a bug, never an output
    return Solution(
        task_id=task.id,
        status=status,
        error=None,
        joints=task.joints,
        intervals=h,
        knot_times=traj.knot_times,
        knots=traj.positions,
        knot_accelerations=traj.accelerations,
        knot_kinds=tuple(knot_layout(task.n_waypoints, task.free_knots).names()),
        duration=traj.duration,
        objective=float(
            task.weights.time * traj.duration + task.weights.jerk * float(np.sum(peaks["jerk"]))
        ),
        peak=peaks,
        method=task.method,
        iterations=iterations,
        solve_ms=solve_ms,
    )


class Candidate(NamedTuple):
    """A candidate answer: intervals, shape (I,) in [s], and their evaluation if known."""

    intervals: np.ndarray
    evaluation: Evaluation | None


def _optimise(
    task: Task, problem: Problem, deadline: float, clock: Callable[[], float]
) -> tuple[list[Candidate], bool, int]:
    """Run ``task.method`` from the scaled initial guess.

    Returns (candidates, converged, iterations).
    """
    start, fallback, evaluated = problem.first_start()
    candidates: list[Candidate] = []
    spline = None
    if fallback is not None and evaluated is not None:  # rest to rest: always available
        candidates.append(Candidate(fallback, evaluated))
        spline = (fallback, evaluated.states)
    search = _Search(problem, candidates, deadline, clock, task.seed, spline)
    if task.method == "sqp" and problem.has_position_limits:
        relaxed = _without_position_limits(search, start)
        if relaxed is not None:
            return candidates, *relaxed
    if task.method == "sqp":
        finished, iterations = _run_simultaneous(search, start)
        if problem.has_position_limits and not _any_feasible(problem, candidates):
            # e.g. a waypoint on its limit, where the rows' optimum can miss the
            # exact check by a rounding: the reduced formulation, as before
            finished, more = _run_reduced(search, start)
            iterations += more
    else:
        ga = solve_ga(problem, seed=task.seed or 0, deadline=deadline, clock=clock)
        finished, iterations = not ga.deadline_hit, ga.generations
        if ga.intervals is not None:
            candidates.append(Candidate(ga.intervals, None))
    return candidates, finished, iterations


def _without_position_limits(search: _Search, start: np.ndarray) -> tuple[bool, int] | None:
    """Plan without the position limits first; (converged, iterations) when that answer keeps them.

    The task without them is a relaxation: when its best answer meets the
    limits it is an optimum of the task with them too, found by the cheaper
    model (no position rows; and large tasks, whose structured model has
    none, skip the reduced formulation). Usual: a real arm's limits are
    wide (the fixtures' paper tasks: 1.6-2.1 ms instead of 2.8, in the
    replay). None when the answer breaks a limit.
    """
    free = search.problem.without_position_limits()
    found: list[Candidate] = []
    finished, iterations = _run_simultaneous(search._replace(problem=free, candidates=found), start)
    evaluated = [(h, free.evaluate(h) if ev is None else ev) for h, ev in found]
    feasible = [(h, ev) for h, ev in evaluated if ev.feasible]
    if not feasible:
        return None
    # The objective is the same with and without the limits: only the best can matter.
    best, ev = min(feasible, key=lambda candidate: candidate[1].objective)
    kept = search.problem.evaluate_states(best, ev.states)  # the same spline
    search.candidates.append(Candidate(best, kept))
    return (finished, iterations) if kept.feasible else None


def _any_feasible(problem: Problem, candidates: list[Candidate]) -> bool:
    """Whether a candidate meets every limit (evaluating those without an evaluation)."""
    return any((problem.evaluate(h) if ev is None else ev).feasible for h, ev in candidates)


class _Search(NamedTuple):
    """One plan's search: every optimiser run adds its points to ``candidates``."""

    problem: Problem
    candidates: list[Candidate]
    deadline: float  # a value of clock() [s]
    clock: Callable[[], float]
    seed: int | None
    #: Intervals and their spline when known (the scaled guess): a start that is that
    #: array solves no spline again.
    start_spline: tuple[np.ndarray, KnotStates] | None = None


def _run_simultaneous(search: _Search, start: np.ndarray) -> tuple[bool, int]:
    """The default: the sparse formulation; returns (converged, iterations).

    Small problems (SQP + qpOASES, about a millisecond a start) also run
    the seeded extra starts, as the reduced solver does (the problem is not
    convex), unless the first start settled (:func:`_settled`). Large ones
    (our interior point) run one start: for rest-to-rest tasks the locally
    rescaled guess (tjd.core.solvers.start), whose best point is also a
    candidate (a better answer when the budget cuts the solver short).
    """
    problem, deadline, clock = search.problem, search.deadline, search.clock
    key = structure_key(problem)
    large = key.backend is not Backend.SQP_QPOASES
    if large and problem.rests_at_ends:
        # Cheap and interruptible: also the answer when the solver cannot run.
        start, best, _ = local_start(problem, start, deadline=deadline, clock=clock)
        search.candidates.append(Candidate(best, None))
    elif large:
        # From a moving start no scaling law holds, but the rest-to-rest problem's local
        # start is a better shape than one uniform factor: N = 7, M = 50 / 200, three
        # seeds each, 106 interior-point iterations against 128, the same optima.
        rest = problem.at_rest()
        start, _, _ = local_start(
            rest, rest.first_start().intervals, deadline=deadline, clock=clock
        )
    left_s = deadline - clock() - key.first_iteration_seconds
    if not ready_within(key, left_s) or (large and left_s < 0.0):
        # The build, set-up and first iteration cannot be interrupted; where they
        # would overrun the budget, the answer is the best closed-form point
        # (feasible by construction for rest-to-rest tasks). Small shapes too: their
        # build (50-165 ms) made N = 1, M = 18 at 100 ms take 289 ms, and `feasible`.
        return False, 0
    if large:
        return _multi_start(search, start, 0, solve_simultaneous, known_evaluations=True)
    settled: Callable[[SqpResult], bool] | None = None
    solve: Callable[..., SqpResult] = solve_simultaneous
    if may_settle(problem):
        settled = _settled
        if problem.has_position_limits:
            settled = partial(_settled_inside, problem)
    if takes_proximal_first_step(problem):
        solve = partial(solve_simultaneous, proximal_first_step=True)
    return _multi_start(
        search, start, SQP_EXTRA_STARTS, solve, known_evaluations=True, settled=settled
    )


def takes_proximal_first_step(problem: Problem) -> bool:
    """Whether our SQP's first QP gets a proximal term (:data:`.solvers.sqp.FIRST_STEP_PROXIMAL`).

    Where one start stands for three (:func:`may_settle`) and the start is at
    rest: N >= 3 with a jerk weight, 174 seeded tasks, 5 % fewer iterations and
    the same optima; with fewer joints or no jerk weight it found worse optima,
    and from a moving start it cost iterations (docs/solver.md, "Session 12").
    """
    return may_settle(problem) and problem.rests_at_ends


def may_settle(problem: Problem) -> bool:
    """Whether one settled start may stand for three (:func:`_settled`).

    Not with fewer than :data:`SETTLING_JOINTS` joints, and not without a
    jerk weight (pure minimum time): in the study (docs/solver.md) every task
    where the extra starts beat a settled first start was of one of these
    kinds (with our SQP, three of 560 two-joint study tasks, 1-13 % better).
    With position limits the first start's answer must also leave every
    position limit slack (:func:`_settled_inside`).
    """
    return problem.n_joints >= SETTLING_JOINTS and problem.weights.jerk > 0.0


def _settled_inside(problem: Problem, result: SqpResult) -> bool:
    """:func:`_settled`, and the answer at least :data:`SETTLING_POSITION_SLACK` of each
    position limit's span inside it.

    Measured on 318 seeded small position-limited tasks of three and four
    joints with a jerk weight (limits 0.3-3 % of the waypoints' range
    outside it): of 240 settled first starts, the extra starts beat 3 (0.2-1.9 %),
    all with a position limit active; of the 102 that left the limits slack,
    none. With the limits slack the answer is a local optimum of the task
    without them, where the settling rule was measured (:func:`_settled`).
    """
    if not _settled(result) or result.best_feasible is None:
        return False
    ev = result.best_evaluation
    states = problem.states(result.best_feasible) if ev is None else ev.states
    return problem.position_slack(states) > SETTLING_POSITION_SLACK


def _settled(result: SqpResult) -> bool:
    """Whether the first start's answer needs no extra starts (when :func:`may_settle`).

    It does not when SQP + qpOASES converged on its own (no IPOPT fallback)
    within :data:`SETTLED_ITERATIONS` iterations. Measured on 3,358 seeded
    small tasks of two to seven joints (docs/solver.md,
    tools/study_starts.py): the extra starts beat the first start in 29, all
    but one after a first start that did not settle (the IPOPT fallback, or
    26 SQP iterations); the one, a settled start 0.9 % above, had no jerk
    weight. With one joint they beat settled starts often.
    """
    return (
        result.converged
        and result.backend is Backend.SQP_QPOASES
        and result.iterations <= SETTLED_ITERATIONS
    )


def _run_reduced(search: _Search, start: np.ndarray) -> tuple[bool, int]:
    """SLSQP on the intervals (position-limited tasks whose rows found no feasible point):
    (converged, iterations)."""
    problem = search.problem
    left_s = search.deadline - search.clock()
    if problem.rests_at_ends and sqp_iteration_seconds(problem) > 0.5 * left_s:
        # One SLSQP iteration of a problem this large (its QP and the first
        # Jacobian cannot be interrupted) would overrun the budget: answer
        # with the closed-form fallback, feasible by construction.
        return False, 0
    return _multi_start(search, start, SQP_EXTRA_STARTS, solve_sqp)


def _multi_start(
    search: _Search,
    start: np.ndarray,
    extra_starts: int,
    solve: Callable[..., SqpResult],
    *,
    known_evaluations: bool = False,
    settled: Callable[[SqpResult], bool] | None = None,
) -> tuple[bool, int]:
    """``solve`` from ``start`` and ``extra_starts`` seeded perturbations of it.

    The problem is not convex: a few extra starts (seeded, so the answer
    stays deterministic) catch most local optima cheaply; they are skipped
    when ``settled`` says so of the first start's result. Every start's
    result goes into ``candidates``, with its evaluation when
    ``known_evaluations`` (``solve`` returns it: :meth:`Problem.evaluate` of
    its best point). Returns (a start converged and every start ran,
    iterations): the answer, the best candidate, is then at least as good as
    a converged local optimum. (The first start only, before: 1 joint, M =
    18 from a moving start, whose first start stopped short, "search
    direction too small", at 60.009158173, and whose extra starts both
    converged to 60.009158177, was `feasible`.)
    """
    problem, candidates, deadline, clock, seed, start_spline = search
    rng: np.random.Generator | None = None  # made when an extra start runs (~30 us)
    iterations, converged = 0, False
    for k in range(1 + extra_starts):
        h0 = start
        if k > 0:
            if clock() > deadline:
                return False, iterations
            rng = rng or np.random.default_rng(0 if seed is None else seed)
            h0 = start * rng.uniform(0.5, 2.0, start.size)
            if problem.rests_at_ends:
                h0 = problem.scale_to_best(h0)
        states = None
        if known_evaluations and start_spline is not None and h0 is start_spline[0]:
            # solve_simultaneous starts from the spline through max(h0, min_interval)
            states = start_spline[1] if bool((h0 >= problem.min_interval).all()) else None
        if states is None:
            result = solve(problem, h0, deadline=deadline, clock=clock)
        else:
            result = solve(problem, h0, deadline=deadline, clock=clock, start=states)
        iterations += result.iterations
        # best_feasible is the final point itself when that meets every limit.
        if result.best_feasible is not None:
            known = result.best_evaluation if known_evaluations else None
            candidates.append(Candidate(result.best_feasible, known))
        if result.best_feasible is None or not np.array_equal(
            result.best_feasible, result.intervals
        ):
            candidates.append(Candidate(problem.polished(result.intervals), None))
        if result.deadline_hit:
            return False, iterations
        converged = converged or result.converged
        if k == 0 and settled is not None and settled(result):
            break
    return converged, iterations


def plan_payload(
    payload: bytes | str | Mapping[str, Any],
    defaults: TaskDefaults | None = None,
) -> Solution:
    """Decode, validate and plan one wire payload; never raises for bad input.

    Returns a ``rejected`` Solution for unreadable or invalid tasks
    (:func:`tjd.core.decode.decode_task`), an ``infeasible`` one when the
    limits cannot be met and a ``rejected`` one with code ``internal`` if the
    planner itself failed (a bug).
    """
    t_start = time.perf_counter()
    decoded = decode_task(payload, defaults)
    method = decoded.method

    def elapsed_ms() -> float:
        return (time.perf_counter() - t_start) * 1e3

    if decoded.task is None:
        assert decoded.rejection is not None
        return replace(decoded.rejection, method=method, solve_ms=elapsed_ms())
    try:
        return plan(decoded.task)
    except InputError as exc:
        return Solution.from_error(decoded.task_id, exc, method=method, solve_ms=elapsed_ms())
    except (TjdError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        err = {
            "code": "internal",
            "message": f"planner failed: {type(exc).__name__}: {exc}",
            "path": "",
        }
        return Solution(decoded.task_id, "rejected", err, method=method, solve_ms=elapsed_ms())
