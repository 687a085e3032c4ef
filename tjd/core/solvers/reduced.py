"""Method ``sqp``: SciPy SLSQP on the intervals plus per-joint jerk epigraphs.

Decision variables: the M+1 intervals h in [s] (as h / h0) and, when the
jerk weight is positive, one epigraph variable per joint standing for
max_i |jerk_{i,n}| (normalised by its value at the start). The objective is linear in them; the
constraints come with analytic Jacobians from :class:`~tjd.core.problem.Problem`.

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

from ..problem import Problem

__all__ = ["SqpResult", "solve_sqp"]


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
    n_i, n = problem.n_intervals, problem.n_joints
    use_epigraph = problem.w_jerk > 0.0
    h0 = np.asarray(h0, dtype=float)
    ks0 = problem.states(h0)
    jerk0 = np.abs(ks0.jerk).max(axis=0)
    ref = np.where(jerk0 > 0.0, jerk0, 1.0)
    if problem.j_max is not None:
        ref = np.minimum(ref, problem.j_max)
    f_scale = problem.w_time * float(h0.sum()) + problem.w_jerk * float(jerk0.sum())
    f_scale = f_scale if f_scale > 0 else 1.0

    # Unit-sized variables (h / h0): SLSQP's BFGS starts from the identity,
    # and this halves the iterations on typical tasks.
    h_unit = h0.copy()
    c_obj = np.full(n_i, problem.w_time) * h_unit
    if use_epigraph:
        c_obj = np.concatenate([c_obj, problem.w_jerk * ref])
    c_obj = c_obj / f_scale
    x0 = np.concatenate([h0 / h_unit, jerk0 / ref]) if use_epigraph else h0 / h_unit

    lower = np.full(x0.size, 0.0)
    lower[:n_i] = problem.min_interval / h_unit
    upper = np.full(x0.size, np.inf)
    if use_epigraph:
        lower[n_i:] = 0.0
        if problem.j_max is not None:
            upper[n_i:] = problem.j_max * (1.0 - 1e-9) / ref
    bounds = list(zip(lower, upper))
    x0 = np.clip(x0, lower, upper)

    cache: dict[str, object] = {"x": None}
    best: dict[str, object] = {"h": None, "f": np.inf}
    counters = {"evaluations": 0, "iterations": 0}

    def compute(x: np.ndarray) -> None:
        if cache["x"] is not None and np.array_equal(cache["x"], x):
            return
        if deadline is not None and clock() > deadline:
            raise _DeadlineReached
        h = x[:n_i] * h_unit
        if np.any(h <= 0.0) or not np.all(np.isfinite(x)):
            # SLSQP may probe outside the bounds in a line search; answer
            # with a clearly infeasible point rather than a singular solve.
            h = np.maximum(h, problem.min_interval)
        s = x[n_i:] * ref if use_epigraph else None
        c = problem.constraint_values(h, s, jerk_ref=ref, derivatives=True)
        ks = c.states
        dg_dx = c.d_dh * h_unit[None, :]
        jac = dg_dx if c.d_ds is None else np.hstack([dg_dx, c.d_ds * ref[None, :]])
        cache.update(x=x.copy(), g=c.values, jac=jac)
        counters["evaluations"] += 1
        if c.limits_met:
            f_true = problem.w_time * float(h.sum()) + problem.w_jerk * float(
                np.abs(ks.jerk).max(axis=0).sum()
            )
            if f_true < best["f"]:
                best.update(h=h.copy(), f=f_true)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        compute(x)
        return float(c_obj @ x), c_obj

    def cons(x: np.ndarray) -> np.ndarray:
        compute(x)
        return cache["g"]  # type: ignore[return-value]

    def cons_jac(x: np.ndarray) -> np.ndarray:
        compute(x)
        return cache["jac"]  # type: ignore[return-value]

    deadline_hit = False
    converged = False
    message = ""
    x_final = x0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                fun,
                x0,
                jac=True,
                method="SLSQP",
                bounds=bounds,
                constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                options={"maxiter": max_iterations, "ftol": tolerance},
            )
        x_final = res.x
        converged = bool(res.success)
        message = str(res.message)
        counters["iterations"] = int(getattr(res, "nit", 0))
        compute(x_final)  # the final point is a candidate too
    except _DeadlineReached:
        deadline_hit = True
        message = "time budget reached"
        x_final = cache["x"] if cache["x"] is not None else x0  # type: ignore[assignment]
    return SqpResult(
        intervals=np.maximum(np.asarray(x_final)[:n_i] * h_unit, problem.min_interval),
        converged=converged,
        deadline_hit=deadline_hit,
        iterations=counters["iterations"],
        evaluations=counters["evaluations"],
        best_feasible=best["h"],  # type: ignore[arg-type]
        best_objective=float(best["f"]),  # type: ignore[arg-type]
        message=message,
    )


def reduced_optimum(problem: Problem, starts: int = 8, seed: int = 3) -> float:
    """The best objective SLSQP reaches from ``starts`` seeded feasible starts: a reference optimum.

    The first start is the scaled initial guess, the others random
    rescalings of it per interval (0.3x to 3x); rest-to-rest tasks only.
    Tests and tools/bench_planner.py compare the structured solver with it.
    """
    from ..planner import _polish  # the planner's own tolerance polish, not a copy of it

    rng = np.random.default_rng(seed)
    base = problem.scale_to_feasible(problem.initial_guess())
    best = np.inf
    for k in range(starts):
        h0 = base if k == 0 else problem.scale_to_feasible(base * rng.uniform(0.3, 3.0, base.size))
        result = solve_sqp(problem, h0)
        for h in (result.best_feasible, _polish(problem, result.intervals)):
            if h is not None and (ev := problem.evaluate(h)).feasible:
                best = min(best, ev.objective)
    return float(best)
