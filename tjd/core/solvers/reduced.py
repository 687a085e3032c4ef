"""Method ``sqp``: SciPy SLSQP on the intervals plus per-joint jerk epigraphs.

Decision variables: the M+1 intervals h in [s] (as h / h0) and, when the
jerk weight is positive, one epigraph variable per joint standing for
max_i |jerk_{i,n}| (normalised by its value at the start). The objective is
linear in them; the constraints come with analytic Jacobians from
:class:`~tjd.core.problem.Problem`.

Anytime: every point the solver evaluates that meets all limits is a
candidate, and a deadline stops the solver between evaluations; the best
candidate found is returned.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..problem import Evaluation, Problem
from .reduced_rows import constraint_values
from .structure import Backend

__all__ = ["SqpResult", "solve_sqp", "sqp_iteration_seconds"]


class _DeadlineReached(Exception):
    """Raised inside the objective to stop SLSQP at the budget."""


@dataclass(frozen=True)
class SqpResult:
    """Outcome of one SLSQP run from one start.

    ``intervals`` shape (M+1,): the final iterate (may be slightly
    infeasible); ``best_feasible`` the best feasible point evaluated, or None.
    """

    intervals: np.ndarray
    converged: bool
    deadline_hit: bool
    iterations: int
    evaluations: int
    best_feasible: np.ndarray | None
    best_objective: float
    message: str
    knot_positions: np.ndarray | None = (
        None  # (K, N) with free knots (tjd.core.knots); None: fixed by h
    )
    best_knot_positions: np.ndarray | None = None
    #: Problem.evaluate(best_feasible) when the solver has it (no free knots).
    best_evaluation: Evaluation | None = None
    #: The simultaneous formulation's backend that produced ``intervals`` (None: SLSQP here).
    backend: Backend | None = None


class _ScaledModel:
    """The reduced problem in unit-sized variables x = (h / h0, s / ref), with one cached
    evaluation per point, the best feasible point seen and the deadline check."""

    def __init__(
        self, problem: Problem, h0: np.ndarray, deadline: float | None, clock: Callable[[], float]
    ) -> None:
        self.problem, self.deadline, self.clock = problem, deadline, clock
        self.n_i = problem.n_intervals
        self.use_epigraph = problem.weights.jerk > 0.0
        jerk0 = np.abs(problem.states(h0).jerk).max(axis=0)
        ref = np.where(jerk0 > 0.0, jerk0, 1.0)
        if problem.limits.jerk is not None:
            ref = np.minimum(ref, problem.limits.jerk)
        self.ref = ref
        w = problem.weights
        f_scale = w.time * float(h0.sum()) + w.jerk * float(jerk0.sum())
        f_scale = f_scale if f_scale > 0 else 1.0
        # Unit-sized variables (h / h0): SLSQP's BFGS starts from the identity,
        # and this halves the iterations on typical tasks.
        self.h_unit = h0.copy()
        c_obj = np.full(self.n_i, w.time) * self.h_unit
        if self.use_epigraph:
            c_obj = np.concatenate([c_obj, w.jerk * ref])
        self.c_obj = c_obj / f_scale
        x0 = np.concatenate([h0 / self.h_unit, jerk0 / ref]) if self.use_epigraph else h0 / h0
        self.lower = np.full(x0.size, 0.0)
        self.lower[: self.n_i] = problem.min_interval / self.h_unit
        self.upper = np.full(x0.size, np.inf)
        if self.use_epigraph and problem.limits.jerk is not None:
            self.upper[self.n_i :] = problem.limits.jerk * (1.0 - 1e-9) / ref
        self.x0 = np.clip(x0, self.lower, self.upper)
        self.x: np.ndarray | None = None
        self.g = self.jac = np.empty(0)
        self.best_h: np.ndarray | None = None
        self.best_f = np.inf
        self.evaluations = 0

    def intervals(self, x: np.ndarray) -> np.ndarray:
        return x[: self.n_i] * self.h_unit

    def compute(self, x: np.ndarray) -> None:
        if self.x is not None and np.array_equal(self.x, x):
            return
        if self.deadline is not None and self.clock() > self.deadline:
            raise _DeadlineReached
        problem, ref = self.problem, self.ref
        h = self.intervals(x)
        if np.any(h <= 0.0) or not np.all(np.isfinite(x)):
            # SLSQP may probe outside the bounds in a line search; answer
            # with a clearly infeasible point rather than a singular solve.
            h = np.maximum(h, problem.min_interval)
        s = x[self.n_i :] * ref if self.use_epigraph else None
        c = constraint_values(problem, h, s, jerk_ref=ref, derivatives=True)
        dg_dx = c.d_dh * self.h_unit[None, :]
        self.jac = dg_dx if c.d_ds is None else np.hstack([dg_dx, c.d_ds * ref[None, :]])
        self.x, self.g = x.copy(), c.values
        self.evaluations += 1
        if c.limits_met:
            w = problem.weights
            f_true = w.time * float(h.sum()) + w.jerk * float(
                np.abs(c.states.jerk).max(axis=0).sum()
            )
            if f_true < self.best_f:
                self.best_h, self.best_f = h.copy(), f_true

    def fun(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        self.compute(x)
        return float(self.c_obj @ x), self.c_obj

    def cons(self, x: np.ndarray) -> np.ndarray:
        self.compute(x)
        return self.g

    def cons_jac(self, x: np.ndarray) -> np.ndarray:
        self.compute(x)
        return self.jac


def solve_sqp(
    problem: Problem,
    h0: np.ndarray,
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    max_iterations: int = 300,
    tolerance: float = 1e-12,
) -> SqpResult:
    """Run SLSQP from ``h0`` (shape (M+1,), in [s]) until converged or ``deadline``.

    ``deadline`` is a value of ``clock()`` (seconds).
    """
    model = _ScaledModel(problem, np.asarray(h0, dtype=float), deadline, clock)
    deadline_hit = converged = False
    message, iterations = "", 0
    x_final = model.x0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                model.fun,
                model.x0,
                jac=True,
                method="SLSQP",
                bounds=list(zip(model.lower, model.upper, strict=True)),
                constraints=[{"type": "ineq", "fun": model.cons, "jac": model.cons_jac}],
                options={"maxiter": max_iterations, "ftol": tolerance},
            )
        x_final = res.x
        converged = bool(res.success)
        message = str(res.message)
        iterations = int(getattr(res, "nit", 0))
        model.compute(x_final)  # the final point is a candidate too
    except _DeadlineReached:
        deadline_hit = True
        message = "time budget reached"
        x_final = model.x if model.x is not None else model.x0
    return SqpResult(
        intervals=np.maximum(model.intervals(np.asarray(x_final)), problem.min_interval),
        converged=converged,
        deadline_hit=deadline_hit,
        iterations=iterations,
        evaluations=model.evaluations,
        best_feasible=model.best_h,
        best_objective=float(model.best_f),
        message=message,
    )


def reduced_optimum(problem: Problem, starts: int = 8, seed: int = 3) -> float:
    """The best objective SLSQP reaches from ``starts`` seeded feasible starts: a reference optimum.

    The first start is the scaled initial guess, the others random
    rescalings of it per interval (0.3x to 3x); rest-to-rest tasks only.
    Tests and tools/bench_planner.py compare the structured solver with it.
    """

    rng = np.random.default_rng(seed)
    base = problem.scale_to_feasible(problem.initial_guess())
    best = np.inf
    for k in range(starts):
        h0 = base if k == 0 else problem.scale_to_feasible(base * rng.uniform(0.3, 3.0, base.size))
        result = solve_sqp(problem, h0)
        for h in (result.best_feasible, problem.polished(result.intervals)):
            if h is not None and (ev := problem.evaluate(h)).feasible:
                best = min(best, ev.objective)
    return float(best)


def sqp_iteration_seconds(problem: Problem) -> float:
    """A pessimistic estimate in [s] of one SLSQP iteration on ``problem``.

    SLSQP solves a dense QP over all constraint rows (about 4 per interval
    and joint) and variables (intervals plus jerk epigraphs): ~rows * cols^2
    work; the Jacobian costs ~M^2 * N. The constants are set from
    tools/bench_planner.py runs on a 2-core VM with headroom, and depend on
    nothing but the sizes, so the choice they drive is deterministic.
    """
    m, n = problem.n_intervals, problem.n_joints
    rows = 4 * m * n
    cols = m + n
    return 1.5e-9 * rows * cols * cols + 8e-7 * m * m * n
