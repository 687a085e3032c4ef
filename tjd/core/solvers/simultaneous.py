"""The simultaneous (sparse) formulation of the time-jerk problem, solved by CasADi.

Decision variables, per task of M waypoints and N joints (K = M + 2 knots,
I = K - 1 intervals):

- the intervals h, shape (I,), in [s];
- the interior knot accelerations, shape (K-2, N), normalised by the
  acceleration limit (so their limit is a plain bound of +-1);
- the two virtual knots' positions, shape (2, N), normalised by the
  joint's position scale;
- with a positive jerk weight, one epigraph variable per joint, shape (N,),
  standing for max_i |jerk_{i,n}| normalised by a reference jerk;
- on the IPOPT backend with a jerk bound, each interval's jerk as a
  fraction of that bound, shape (I, N), in [-1, 1].

The C2 continuity at every interior knot and the boundary velocities are
equality constraints; each touches one or two intervals, so the Jacobian
and the Hessian of the Lagrangian are banded (plus the N epigraph columns)
and an iteration costs O(M N) in the evaluations. The velocity limit is the
exact peak of each interval's quadratic: the velocity at the interval's
start, or at the acceleration's zero when the acceleration changes sign
inside the interval (paper eq. 10); together these cover every knot, so no
separate knot-velocity rows are needed. Jerk enters through the epigraph
rows ``|a_{k+1} - a_k| <= s h_k`` (the jerk limit is then a bound on s), or,
without a jerk weight, through ``|a_{k+1} - a_k| <= jerk_limit h_k``; IPOPT gets
each pair as one equality ``a_{k+1} - a_k = u_k b h_k`` with ``|u_k| <= 1``
(an interior point adds a slack per inequality row: the KKT system is a
quarter smaller).

Three backends share the model: for small problems our SQP
(:mod:`.sqp`: exact Hessians, the QP reduced to the null space of the
linearised equalities and solved by qpOASES, a handful of iterations of
about 100 us each, iterates exactly on the active constraints); for large
ones our primal-dual interior point (:mod:`.interior`: IPOPT's method
around CasADi's derivatives and sparse LDL, a few ms an iteration at
N = 7, M = 200, every iteration interruptible), with IPOPT and MUMPS as
the fallback when either stops unconverged. ``docs/solver.md`` has the
measurements behind the choice.

A built solver depends only on the problem's structure (sizes, which limits
exist, whether the jerk weight is positive); the task's numbers are
parameters, so one build serves every task of that shape and is cached.

Position limits are rows of the small problems' model (SQP + qpOASES, with
IPOPT as its fallback): the virtual knots' positions bounded, and per
interval the cubic at its velocity's roots (:func:`.model._position_rows`),
the rows' bounds the task's (:func:`_position_bounds`). Large problems with
position limits are planned by :mod:`tjd.core.solvers.reduced` (the reduced
formulation on SLSQP).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..problem import LIMIT_MARGIN, Problem
from ..spline import KnotStates
from .cache import BuiltCache
from .continuation import solve_in_stages
from .interior import solve_interior
from .ipopt_model import IpoptModel, build_ipopt
from .kkt import KktModel, build_kkt
from .model import uses_jerk_fraction
from .outcome import LoopOutcome
from .reduced import SqpResult
from .rounding import quantised
from .sqp import FIRST_STEP_PROXIMAL, SqpOptions, solve_sqp_model
from .sqp_model import SqpModel, build_sqp
from .start import BestScaled
from .structure import SMALL_PROBLEM_VARIABLES, Backend, StructureKey, structure_key
from .watch import without_ldl_warnings

__all__ = [
    "SMALL_PROBLEM_VARIABLES",
    "Backend",
    "StructureKey",
    "build_seconds",
    "build_wanted",
    "quantised",
    "ready_within",
    "solve_simultaneous",
    "structure_key",
    "wanted_builds",
    "warm_up",
]

#: The epigraph variables start this far above the start's peak jerks, so that
#: no jerk fraction starts on its bound (an interior point pushes such a start
#: inside and so violates the rows: N = 7, M = 200, 22 iterations instead of ...).
EPIGRAPH_START = 1.02

#: The interior point stops this long per variable and row before the deadline [s].
ANSWER_RESERVE_S = 0.5e-6

#: Built solvers kept per process.
CACHE_SIZE = 32


Model = IpoptModel | KktModel | SqpModel


def _build(key: StructureKey) -> Model:
    if key.backend is Backend.INTERIOR:
        return build_kkt(key)
    if key.backend is Backend.SQP_QPOASES:
        return build_sqp(key)
    return build_ipopt(key)


#: Built solvers, the most recently used kept (each a few hundred kB for small shapes).
solvers: BuiltCache[StructureKey, Model] = BuiltCache(_build, CACHE_SIZE)


def _built(key: StructureKey, clock: Callable[[], float] = time.perf_counter) -> Model:
    return solvers.get(key, clock)


def ready_within(key: StructureKey, seconds_left: float) -> bool:
    """Whether ``key``'s solver is built, or its build (:attr:`StructureKey.build_seconds`)
    fits in ``seconds_left`` [s]; when it does not (a build cannot be cut), it is left
    wanted for :func:`build_wanted`."""
    if solvers.ready(key) or key.build_seconds <= seconds_left:
        return True
    solvers.want(key)
    return False


def build_seconds() -> float:
    """The time this process's solver builds took, in total [s] on the plans' clocks."""
    return solvers.build_seconds


def wanted_builds() -> list[StructureKey]:
    """The structures whose solvers plans could not wait for (:func:`ready_within`) and
    that are not built yet, oldest first (their build estimates:
    :attr:`StructureKey.build_seconds`)."""
    return solvers.wanted()


def build_wanted() -> int:
    """Build the solvers that plans could not wait for (:func:`ready_within`), now: call it
    when no plan runs (a daemon worker does after each answer). How many were built."""
    return solvers.build_wanted()


def warm_up(problem: Problem, free_knots: int = 0) -> StructureKey:
    """Build (and cache) the solver for ``problem``'s structure with ``free_knots`` per
    gap ahead of time."""
    key = structure_key(problem, free_knots)
    _built(key)
    return key


def solve_simultaneous(
    problem: Problem,
    h0: np.ndarray,
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    start: KnotStates | None = None,
    free_knots: int = 0,
    backend: Backend | None = None,
    proximal_first_step: bool = False,
) -> SqpResult:
    """Optimise from ``h0`` (shape (I,), in [s]) until converged or ``deadline``.

    The start's knot accelerations and virtual knots come from the exact
    spline through ``h0``; with ``free_knots`` > 0 the start is ``start``,
    the knot states of a trajectory in that layout (tjd.core.knots), and the
    result carries the free knots' positions in ``knot_positions``.
    ``deadline`` is a value of ``clock()``. ``best_feasible`` is the best
    point found that meets every limit in the exact model. When SQP +
    qpOASES (its QP can fail far from the solution) or our interior point
    stops without converging, IPOPT continues from the same start while time
    remains. ``backend`` overrides the choice by size. ``proximal_first_step``: SQP + qpOASES
    takes its first step with :data:`.sqp.FIRST_STEP_PROXIMAL` (the planner's choice:
    :func:`tjd.core.planner.takes_proximal_first_step`).
    """
    key = structure_key(problem, free_knots)
    if backend is not None:  # forced (tools/bench_planner.py compares the backends)
        # (position rows only with SQP + qpOASES and its IPOPT fallback)
        rows = key.has_position_limits and backend is not Backend.INTERIOR
        key = replace(key, backend=backend, has_position_limits=rows)
    if start is None:
        h0 = np.asarray(h0, dtype=float)
        start = problem.states(np.maximum(h0, problem.min_intervals(h0.size)))
    built = _built(key, clock)
    if isinstance(built, KktModel):
        result = _run_interior(built, problem, start, deadline, clock)
    elif isinstance(built, SqpModel):
        result = _run_sqp(built, problem, start, deadline, clock, proximal_first_step)
    else:
        result = _run(built, problem, start, deadline, clock)
    if key.backend is not Backend.IPOPT and not result.converged and not result.deadline_hit:
        fallback = _run(
            _built(replace(key, backend=Backend.IPOPT), clock), problem, start, deadline, clock
        )
        keep = result if result.best_objective <= fallback.best_objective else fallback
        result = replace(
            fallback,
            iterations=result.iterations + fallback.iterations,
            best_feasible=keep.best_feasible,
            best_objective=keep.best_objective,
            best_knot_positions=keep.best_knot_positions,
            best_evaluation=keep.best_evaluation,
        )
    return result


def _interval_bounds(problem: Problem, start: np.ndarray) -> np.ndarray:
    """The solver's lower bounds of the intervals from ``start``, shape (I,) in [s].

    ``min_interval`` wherever the start keeps it, else the interval's own
    bound (with free knots a piece's share of it, :meth:`Problem.min_intervals`):
    the share is there so that a split k = 0 optimum always lies in the family,
    and only the pieces of gaps too short for k + 1 minimum intervals need it.
    On every piece it cost IPOPT 10-80 % more iterations at N = 7, M = 50-200
    (free knots 2), for the same optima. Any answer keeps the task's bounds.
    """
    low = problem.min_intervals(start.size)
    return np.where(start >= problem.min_interval, problem.min_interval, low)


def _inputs(problem: Problem, built: Model, start: KnotStates) -> dict[str, np.ndarray]:
    """The solver's numeric inputs for ``problem`` from the knot states ``start``."""
    key = built.key
    n, n_i = key.n_joints, key.n_intervals
    p_scale = np.maximum(np.abs(problem.waypoints).max(axis=0), 1.0)
    jerk0 = np.abs(start.jerk).max(axis=0)
    j_ref = np.where(jerk0 > 0.0, jerk0, 1.0)
    if problem.limits.jerk is not None:
        j_ref = np.minimum(j_ref, problem.limits.jerk)
    shrink = 1.0 - LIMIT_MARGIN
    v_lim, a_lim = problem.limits.velocity * shrink, problem.limits.acceleration * shrink
    j_lim = problem.limits.jerk * shrink if problem.limits.jerk is not None else np.ones(n)
    free = key.layout.free_position_knots
    # x: intervals, knot accelerations, free positions, epigraphs, jerk fractions
    fraction = uses_jerk_fraction(key)
    sizes = (n_i, (key.n_knots - 2) * n, free.size * n, n * key.uses_epigraph, n_i * n * fraction)
    ends = list(itertools.accumulate(sizes))
    h, acc, pos, epi, frac = (slice(end - size, end) for size, end in zip(sizes, ends, strict=True))
    x0, lbx, ubx = np.empty(ends[-1]), np.empty(ends[-1]), np.empty(ends[-1])
    x0[h], lbx[h], ubx[h] = start.intervals, _interval_bounds(problem, start.intervals), np.inf
    x0[acc], lbx[acc], ubx[acc] = (start.acceleration[1:-1] / a_lim).T.ravel(), -1.0, 1.0
    low, high = _position_bounds(problem, key, p_scale)
    x0[pos] = (start.position[free] / p_scale).T.ravel()
    lbx[pos], ubx[pos] = np.repeat(low, free.size), np.repeat(high, free.size)
    if key.uses_epigraph:
        x0[epi], lbx[epi] = jerk0 * EPIGRAPH_START / j_ref, 0.0
        ubx[epi] = j_lim / j_ref if problem.limits.jerk is not None else np.inf
    if fraction:
        # eps * j_ref at the start, or jerk_limit
        bound = jerk0 * EPIGRAPH_START if key.uses_epigraph else j_lim
        with np.errstate(divide="ignore", invalid="ignore"):
            x0[frac] = np.where(bound > 0.0, start.jerk / bound, 0.0).T.ravel()
        lbx[frac], ubx[frac] = -1.0, 1.0
    params = np.concatenate(
        [
            (problem.waypoints / p_scale).T.ravel(),
            v_lim,
            a_lim,
            j_lim,
            p_scale,
            j_ref,
            problem.start.velocity,
            problem.start.acceleration,
            problem.end.velocity,
            problem.end.acceleration,
            [problem.weights.time, problem.weights.jerk],
        ]
    )
    lbg, ubg = built.lbg, built.ubg
    if key.has_position_limits:  # the model's last rows: 2 I per joint
        rows_low, rows_high = np.repeat(low, 2 * n_i), np.repeat(high, 2 * n_i)
        if key.free_knots > 0:
            free_rows = _monotone_end_rows(problem, n_i)
            rows_low[free_rows], rows_high[free_rows] = -np.inf, np.inf
        lbg = np.concatenate([lbg, rows_low])
        ubg = np.concatenate([ubg, rows_high])
    return {
        "x0": np.clip(x0, lbx, ubx, out=x0),
        "p": params,
        "lbx": lbx,
        "ubx": ubx,
        "lbg": lbg,
        "ubg": ubg,
    }


def _position_bounds(
    problem: Problem, key: StructureKey, p_scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per joint the bounds of a position / p_scale, shape (N,) each (+-inf: none).

    The limits less LIMIT_MARGIN times their span, as Problem's position
    rows, but never inside the waypoints; none unless the model has
    position rows (key.has_position_limits).
    """
    n = key.n_joints
    low, high = np.full(n, -np.inf), np.full(n, np.inf)
    if not key.has_position_limits:
        return low, high
    lim = problem.limits
    margin = LIMIT_MARGIN * problem.position_span()
    # The rows at clipped roots include waypoints: one on its limit (at rest
    # there, a feasible task) keeps the limit itself as the bound.
    wp = problem.waypoints
    if lim.position_min is not None:
        bound = np.asarray(lim.position_min, dtype=float)
        low = np.minimum(bound + margin, wp.min(axis=0)) / p_scale
    if lim.position_max is not None:
        bound = np.asarray(lim.position_max, dtype=float)
        high = np.maximum(bound - margin, wp.max(axis=0)) / p_scale
    return low, high


def _monotone_end_rows(problem: Problem, n_intervals: int) -> np.ndarray:
    """Indices into the position rows (per joint 2 I: the first roots', then the
    second's) of the end intervals where a joint's cubic is monotone, left unbounded.

    A joint that starts at rest with zero acceleration has velocity J t^2 / 2
    on the first interval (J (h - t)^2 / 2 on the last one when it ends so):
    one sign, so the interval's extremes are its knots, whose bounds already
    hold them. Its rows' discriminant is zero there, where the square root's
    derivatives blow up: with those rows bounded, IPOPT took 500-1,000+
    iterations on the paper task with free knots and tight limits (36-114
    without them, and better optima). Free-knot models only: without free
    knots the same change was no better (IPOPT, 16 tasks N = 3-7, M = 10-50:
    517 iterations against 500) or worse (our SQP, 10 small tasks: 1,899
    against 863), with the same optima.
    """
    rows = []
    for state, interval in ((problem.start, 0), (problem.end, n_intervals - 1)):
        still = np.flatnonzero((state.velocity == 0.0) & (state.acceleration == 0.0))
        base = still * 2 * n_intervals + interval
        rows += [base, base + n_intervals]
    return np.concatenate(rows)


def _point(
    problem: Problem, key: StructureKey, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Intervals and (with free knots) all knot positions from a solver vector ``x``, rounded."""
    n_i, n = key.n_intervals, key.n_joints
    h = quantised(np.maximum(x[:n_i], problem.min_intervals(n_i)))
    if key.free_knots == 0:
        return h, None  # the virtual knots follow from h exactly
    offset = n_i + (key.n_knots - 2) * n
    free = x[offset : offset + key.n_free_positions * n].reshape(n, key.n_free_positions).T
    layout = key.layout
    positions = np.empty((key.n_knots, n))
    positions[layout.waypoint_knots] = problem.waypoints
    positions[layout.free_position_knots] = quantised(
        free * np.maximum(np.abs(problem.waypoints).max(axis=0), 1.0)
    )
    return h, positions


def _run(
    built: IpoptModel,
    problem: Problem,
    start: KnotStates,
    deadline: float | None,
    clock: Callable[[], float],
) -> SqpResult:
    """One solve with one built solver."""
    key = built.key
    inputs = _inputs(problem, built, start)
    with built.lock:
        built.watch.reset(deadline, clock)
        if built.first is None:
            out, stats = built.solver(**inputs), built.solver.stats()
        else:
            staged = solve_in_stages(
                built.first, built.solver, inputs, built.watch.stop_unless, clock
            )
            out, stats = staged.outputs, staged.stats
        iterations, deadline_hit, recent = (
            built.watch.iterations,
            built.watch.deadline_hit,
            list(built.watch.recent),
        )
    x = np.array(recent[-1] if deadline_hit and recent else out["x"]).ravel()
    return _result(
        problem,
        key,
        x,
        [np.array(iterate).ravel() for iterate in recent] if deadline_hit else [],
        converged=bool(stats.get("success", False)) and not deadline_hit,
        deadline_hit=deadline_hit,
        iterations=(int(stats.get("iter_count", iterations)), iterations),
        message=f"{key.backend.value}: {stats.get('return_status', '')}",
    )


#: Our SQP's options: sqpmethod's method, and with a proximal first step.
_SQP_PLAIN = SqpOptions()
_SQP_PROXIMAL = SqpOptions(first_step_proximal=FIRST_STEP_PROXIMAL)


def _run_sqp(
    model: SqpModel,
    problem: Problem,
    start: KnotStates,
    deadline: float | None,
    clock: Callable[[], float],
    proximal_first_step: bool = False,
) -> SqpResult:
    """One solve with our SQP (tjd.core.solvers.sqp)."""
    inputs = _inputs(problem, model, start)
    with model.lock:
        options = _SQP_PROXIMAL if proximal_first_step else _SQP_PLAIN
        out = solve_sqp_model(model, inputs, deadline=deadline, clock=clock, options=options)
    return _loop_result(problem, model.key, out)


def _run_interior(
    model: KktModel,
    problem: Problem,
    start: KnotStates,
    deadline: float | None,
    clock: Callable[[], float],
) -> SqpResult:
    """One solve with our interior point (tjd.core.solvers.interior).

    It stops :data:`ANSWER_RESERVE_S` per variable and row before
    ``deadline``: the time the planner needs to turn a cut run's iterate
    into a verified answer (scaling, evaluations, verification: 4-8 ms at
    N = 7, M = 200).
    """
    inputs = _inputs(problem, model, start)
    if deadline is not None:
        deadline -= ANSWER_RESERVE_S * (model.n_x + model.n_g)
    with model.lock, without_ldl_warnings():
        out = solve_interior(model, inputs, deadline=deadline, clock=clock)
    return _loop_result(problem, model.key, out)


def _loop_result(problem: Problem, key: StructureKey, out: LoopOutcome) -> SqpResult:
    """The result of one of our solvers' runs (:mod:`.sqp`, :mod:`.interior`)."""
    return _result(
        problem,
        key,
        out.x,
        out.recent if out.deadline_hit else [],
        converged=out.converged,
        deadline_hit=out.deadline_hit,
        iterations=(out.iterations, out.iterations),
        message=f"{key.backend.value}: {out.message}",
    )


def _result(
    problem: Problem,
    key: StructureKey,
    x: np.ndarray,
    recent: list[np.ndarray],
    *,
    converged: bool,
    deadline_hit: bool,
    iterations: tuple[int, int],
    message: str,
) -> SqpResult:
    """The result of a solve ending at ``x`` (its recent iterates when the budget cut it)."""
    h, positions = _point(problem, key, x)
    best = BestScaled(problem)
    offer_iterates = deadline_hit and key.backend is not Backend.SQP_QPOASES
    ev = None
    if not (offer_iterates and problem.rests_at_ends and recent):
        # (a cut interior-point run: the last iterate is among those offered scaled below)
        ev = problem.evaluate(h, positions)
        if ev.feasible:
            best.intervals, best.knot_positions, best.objective = h, positions, ev.objective
    if offer_iterates and problem.rests_at_ends:
        # Interior-point iterates meet the inequality constraints only at
        # convergence; the last few, scaled to feasibility, are answers.
        for iterate in recent:
            best.offer(*_point(problem, key, iterate))
    kept = ev is not None and ev.feasible and positions is None and best.intervals is h
    return SqpResult(
        intervals=h,
        converged=converged,
        deadline_hit=deadline_hit,
        iterations=iterations[0],
        evaluations=iterations[1],
        best_feasible=best.intervals,
        best_objective=best.objective,
        message=message,
        knot_positions=positions,
        best_knot_positions=best.knot_positions,
        # the final point's evaluation, when it is the best point (the planner reuses it)
        best_evaluation=ev if kept else None,
        backend=key.backend,
    )
