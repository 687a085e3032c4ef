"""A better interior-point start for rest-to-rest tasks: local time scaling (pure numpy).

The paper's initial guess gives every interval the time a rest-to-rest
move over its segment would need, and the scaling law then stretches all
intervals by one factor. On long paths that leaves most intervals far from
their own limits (N = 7, M = 200: 15 % above the optimum). :func:`local_start`
instead rescales each interval by its own limit ratio (the largest of
peak velocity / velocity_limit, sqrt(peak acceleration / acceleration_limit) and
cbrt(|jerk| / jerk_limit) over the joints on that interval), re-solves the
spline, and takes the best point of each step after the exact uniform
rescaling (:meth:`tjd.core.problem.Problem.scale_to_best`), so the result is
feasible by construction and never worse than where it began.

Its main use is the anytime answer: when the budget cuts IPOPT short (or
leaves no room for it), this point is the candidate (N = 7, M = 200: about
4 % above the optimum, against 15 % for the uniformly scaled guess). An
interior-point method dislikes a start that sits on many constraints at
once (IPOPT first pushes it back into the interior, and wanders), so the
IPOPT start is the best point backed off by :data:`START_BACKOFF`. With the
jerk rows as inequalities it cut IPOPT's iterations (N = 7, M = 100 and
200, six seeded tasks each: 248 against 294); with the jerk-fraction
variables the iteration counts from both starts are within 5 %
(docs/solver.md). Only the best scaled point (without the back-off) is an
answer: :func:`local_start` returns both.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..problem import Problem

__all__ = ["LOCAL_STEPS", "START_BACKOFF", "BestScaled", "local_start"]

#: Rescaling steps (the best point came within the first five in every measured case).
LOCAL_STEPS = 5
#: Damping exponent of each step's per-interval factor.
STEP_EXPONENT = 0.5
#: The interior-point start is the best point stretched by this factor.
START_BACKOFF = 1.02


def interval_ratios(problem: Problem, h: np.ndarray) -> np.ndarray:
    """Per interval, shape (I,): the factor that would make it just meet its tightest limit."""
    ks = problem.states(h)
    v, a = np.abs(ks.velocity), np.abs(ks.acceleration)
    a0, jerk, v0 = ks.acceleration[:-1], ks.jerk, ks.velocity[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(jerk != 0.0, -a0 / jerk, 0.0)
    tau = np.clip(tau, 0.0, h[:, None])
    v_peak = np.maximum(np.maximum(v[:-1], v[1:]), np.abs(v0 + tau * (a0 + 0.5 * jerk * tau)))
    ratio = np.maximum(
        v_peak / problem.limits.velocity,
        np.sqrt(np.maximum(a[:-1], a[1:]) / problem.limits.acceleration),
    )
    if problem.limits.jerk is not None:
        ratio = np.maximum(ratio, np.cbrt(np.abs(jerk) / problem.limits.jerk))
    return ratio.max(axis=1)


def local_start(
    problem: Problem,
    h: np.ndarray,
    steps: int = LOCAL_STEPS,
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> tuple[np.ndarray, np.ndarray, float]:
    """From feasible intervals ``h`` (I,) in [s]: (IPOPT start, best feasible point, objective).

    Rest-to-rest tasks only (the scaling law keeps every point feasible).
    Stops early at ``deadline`` (a value of ``clock()``); each step costs
    two spline solves, O(M N).
    """
    best = np.asarray(h, dtype=float)
    best_f = problem.evaluate(best).objective
    current = best
    for _ in range(steps):
        if deadline is not None and clock() > deadline:
            break
        ratio = interval_ratios(problem, current)
        if not np.all(np.isfinite(ratio)) or np.max(ratio) <= 0.0:
            break
        current = np.maximum(current * ratio**STEP_EXPONENT, problem.min_interval)
        scaled = problem.scale_to_best(current)
        ev = problem.evaluate(scaled)
        if ev.feasible and ev.objective < best_f:
            best, best_f = scaled, ev.objective
    return best * START_BACKOFF, best, best_f


class BestScaled:
    """The best point made exactly feasible by the scaling law (rest-to-rest).

    Each iterate's intervals, scaled in closed form, are a feasible answer,
    so a run cut by the budget returns the best of its last iterates.
    """

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.intervals: np.ndarray | None = None
        self.knot_positions: np.ndarray | None = None
        self.objective = float("inf")

    def offer(self, h: np.ndarray, knot_positions: np.ndarray | None) -> None:
        scaled = self.problem.scale_to_best(
            h, knot_positions=knot_positions
        )  # the best point on the ray through h
        ev = self.problem.evaluate(scaled, knot_positions)
        if ev.feasible and ev.objective < self.objective:
            self.intervals, self.knot_positions, self.objective = (
                scaled,
                knot_positions,
                ev.objective,
            )
