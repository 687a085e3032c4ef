"""Free knots: the paper's optimum, refined with knots whose positions are free.

The family with ``free_knots`` = k > 0 contains the paper's: splitting an
interval of a cubic spline at interior times gives the same trajectory with
more knots. So the refinement starts from the k = 0 optimum written in the
k layout (:func:`subdivide`), which is feasible with the same objective,
and keeps it when the optimiser finds nothing better: the objective with
free knots is never worse than without.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .knots import knot_layout
from .problem import Problem
from .solvers.simultaneous import ready_within, solve_simultaneous, structure_key
from .spline import KnotStates
from .trajectory import Trajectory

__all__ = ["FreeKnotPlan", "refine_with_free_knots", "subdivide"]


@dataclass(frozen=True)
class FreeKnotPlan:
    """The refined motion: ``intervals`` (K-1,) in [s], ``knot_positions`` (K, N)."""

    intervals: np.ndarray
    knot_positions: np.ndarray
    objective: float
    converged: bool
    iterations: int


def subdivide(problem: Problem, base: KnotStates, free_knots: int) -> KnotStates:
    """The paper-layout spline ``base`` (K0 = M + 2 knots) in the layout with
    ``free_knots`` per gap.

    Interval 0 (first waypoint to the first virtual knot) and the last one
    stay whole; every other interval of ``base`` is split into
    ``free_knots`` + 1 equal parts, which puts the free knots where
    :func:`tjd.core.knots.knot_layout` expects them. The result is the same
    trajectory, re-solved exactly through the new knots.
    """
    n_base = base.intervals.size
    times = [0.0]
    t = 0.0
    for i, h in enumerate(base.intervals):
        pieces = 1 if i in (0, n_base - 1) else free_knots + 1
        times.extend(t + h * np.arange(1, pieces + 1) / pieces)
        t += h
    knot_times = np.asarray(times)
    positions, _, _ = Trajectory(base.knot_times, base.position, base.acceleration).evaluate(
        knot_times
    )
    layout = knot_layout(problem.waypoints.shape[0], free_knots)
    positions[layout.waypoint_knots] = problem.waypoints  # exactly, not as evaluated
    return problem.states(np.diff(knot_times), knot_positions=positions)


def refine_with_free_knots(
    problem: Problem,
    base_intervals: np.ndarray,
    free_knots: int,
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> FreeKnotPlan:
    """Optimise knot times and free knot positions from the paper-layout optimum
    ``base_intervals``."""
    start = subdivide(problem, problem.states(base_intervals), free_knots)
    start_ev = problem.evaluate(start.intervals, start.position)
    best = (start.intervals, start.position, start_ev.objective if start_ev.feasible else np.inf)
    key = structure_key(problem, free_knots)
    if deadline is not None and not ready_within(key, deadline - clock()):
        return FreeKnotPlan(*best, False, 0)  # the paper model's optimum, in the new layout
    result = solve_simultaneous(
        problem, start.intervals, deadline=deadline, clock=clock, start=start, free_knots=free_knots
    )
    found = [(result.best_feasible, result.best_knot_positions)]
    if result.best_feasible is None and problem.rests_at_ends and result.knot_positions is not None:
        # IPOPT meets its constraints to its tolerance only: stretch time by the tiny
        # factor that removes the excess.
        found.append(
            (
                problem.scale_to_feasible(result.intervals, False, result.knot_positions),
                result.knot_positions,
            )
        )
    for h, positions in found:
        if h is None or positions is None:
            continue
        ev = problem.evaluate(h, positions)
        if ev.feasible and ev.objective < best[2]:
            best = (h, positions, ev.objective)
    return FreeKnotPlan(best[0], best[1], best[2], result.converged, result.iterations)
