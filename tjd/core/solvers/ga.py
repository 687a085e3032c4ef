"""Method ``ga``: the paper's real-coded genetic algorithm (§4) on the intervals.

A chromosome is the vector of the M+1 knot intervals h in [s] (real coding,
one gene per interval). Each generation applies the paper's three operators:

- reproduction by binary tournament selection,
- crossover with probability ``crossover`` (0.65 in the paper): blend
  crossover making two children per pair of parents,
- mutation with probability ``mutation`` per gene (0.04 in the paper):
  multiplicative log-normal noise,

plus elitism (the best individual always survives). As in the paper,
infeasible candidates are rejected: a child that breaks a limit is
re-drawn a few times and, failing that, replaced by its parent, so the
population only ever holds feasible individuals.

The GA exists to reproduce the paper and to be beaten by ``sqp``; it is
seeded (:func:`numpy.random.default_rng`) and bit-for-bit reproducible when
no deadline cuts it short.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ..problem import Problem

__all__ = ["GaResult", "solve_ga"]

# Child re-draws before falling back to the parent: bounded so that a
# generation costs at most (1 + _RETRIES) evaluations per child.
_RETRIES = 3
# BLX-alpha: children may land up to this fraction of the parents' gap
# outside it. Pure interpolation (alpha = 0) shrinks the population towards
# its centre and can never reach the limit boundary, where the optimum sits.
_BLEND_ALPHA = 0.3
# Log-normal mutation step: wide early (exploration), narrow late
# (refinement near the constraint boundary).
_SIGMA_START = 0.25
_SIGMA_END = 0.02
# Initial population: each gene of a seed individual times U(low, high).
_INIT_LOW, _INIT_HIGH = 0.6, 2.0
# Attempts per initial slot before the slot is filled with a known-feasible copy.
_INIT_ATTEMPTS = 10
# Genes never grow beyond this multiple of the largest seed interval (keeps
# runaway mutations finite; such slow motions are never competitive anyway).
_UPPER_FACTOR = 20.0
# Multipliers of the scaled initial guess tried when the motion does not
# rest at both ends (no closed-form scaling law there).
_MOVING_FACTORS = (1.0, 1.25, 1.6, 2.0, 3.0, 4.0, 6.0, 8.0)


@dataclass(frozen=True)
class GaResult:
    """Outcome of one GA run.

    ``intervals`` shape (M+1,) in [s]: the best feasible individual (feasible
    per :meth:`Problem.evaluate`), or None when no feasible one was found;
    ``objective`` its objective (inf when None); ``generations`` the number
    of completed generations; ``evaluations`` the number of
    :meth:`Problem.evaluate` calls; ``deadline_hit`` whether the deadline
    stopped the run.
    """

    intervals: np.ndarray | None
    objective: float
    generations: int
    evaluations: int
    deadline_hit: bool


class _DeadlineReached(Exception):
    """Raised by the evaluator when the deadline has passed."""


class _Evaluator:
    """Counts evaluations, enforces the deadline and tracks the best feasible point."""

    def __init__(
        self, problem: Problem, deadline: float | None, clock: Callable[[], float]
    ) -> None:
        self.problem = problem
        self.deadline = deadline
        self.clock = clock
        self.count = 0
        self.best_h: np.ndarray | None = None
        self.best_f = np.inf

    def __call__(self, h: np.ndarray, *, force: bool = False) -> float | None:
        """Objective of ``h`` if feasible, else None. ``force`` skips the deadline check."""
        if not force and self.deadline is not None and self.clock() > self.deadline:
            raise _DeadlineReached
        self.count += 1
        try:
            ev = self.problem.evaluate(h)
        except (np.linalg.LinAlgError, FloatingPointError):
            return None  # a degenerate spline solve is simply not a candidate
        if not ev.feasible or not np.isfinite(ev.objective):
            return None
        if ev.objective < self.best_f:
            self.best_f, self.best_h = ev.objective, h.copy()
        return ev.objective


def _check_parameters(generations: int, population: int, crossover: float, mutation: float) -> None:
    if (
        isinstance(generations, bool)
        or not isinstance(generations, (int, np.integer))
        or generations < 0
    ):
        raise InputError(
            "invalid_value", f"generations must be an integer >= 0, got {generations!r}"
        )
    if (
        isinstance(population, bool)
        or not isinstance(population, (int, np.integer))
        or population < 2
    ):
        raise InputError("invalid_value", f"population must be an integer >= 2, got {population!r}")
    for name, value in (("crossover", crossover), ("mutation", mutation)):
        if not (isinstance(value, (int, float, np.floating)) and 0.0 <= float(value) <= 1.0):
            raise InputError(
                "invalid_value", f"{name} probability must be in [0, 1], got {value!r}"
            )


def _starting_points(problem: Problem) -> list[np.ndarray]:
    """Where the search starts: the scaled initial guess (or stretched variants of it)."""
    guess = problem.initial_guess()
    lo = problem.min_interval
    if problem.rests_at_ends:
        return [np.maximum(problem.scale_to_feasible(guess), lo)]
    # With a moving start or end there is no scaling law: try a ladder of
    # stretched copies of the rest-to-rest scaling and keep the feasible ones.
    base = np.maximum(guess * max(problem.scale_factor(guess), 1.0), lo)
    return [np.maximum(base * factor, lo) for factor in _MOVING_FACTORS]


def solve_ga(
    problem: Problem,
    *,
    seed: int,
    deadline: float | None,
    clock: Callable[[], float] = time.perf_counter,
    generations: int = 50,
    population: int = 40,
    crossover: float = 0.65,
    mutation: float = 0.04,
) -> GaResult:
    """Minimise ``problem``'s objective over the intervals with a real-coded GA.

    ``seed`` seeds :func:`numpy.random.default_rng` (same seed, same result
    bit for bit unless the deadline intervenes); ``deadline`` is a value of
    ``clock()`` in [s] (None: no deadline), checked before every evaluation
    except the first. ``generations`` and ``population`` size the run;
    ``crossover`` is the per-pair crossover probability and ``mutation`` the
    per-gene mutation probability. Returns a :class:`GaResult`.
    """
    _check_parameters(generations, population, crossover, mutation)
    rng = np.random.default_rng(seed)
    evaluate = _Evaluator(problem, deadline, clock)
    lo = float(problem.min_interval)
    completed = 0
    deadline_hit = False
    try:
        starts = _starting_points(problem)
        seeds: list[tuple[np.ndarray, float]] = []
        for k, h in enumerate(starts):
            f = evaluate(
                h, force=(k == 0)
            )  # the first is always evaluated: the run then has an answer
            if f is not None:
                seeds.append((h, f))
        centres = [h for h, _ in seeds] or starts
        hi = max(_UPPER_FACTOR * max(float(h.max()) for h in centres), 2.0 * lo)
        initial = _initial_population(seeds, centres, population, rng, evaluate, lo, hi)
        if initial is None:
            return GaResult(None, float("inf"), 0, evaluate.count, False)
        pop, fit = initial
        for gen in range(generations):
            sigma = _SIGMA_START + (_SIGMA_END - _SIGMA_START) * gen / max(generations - 1, 1)
            pop, fit = _next_generation(pop, fit, rng, evaluate, crossover, mutation, sigma, lo, hi)
            completed += 1
    except _DeadlineReached:
        deadline_hit = True
    best = None if evaluate.best_h is None else evaluate.best_h.copy()
    return GaResult(best, float(evaluate.best_f), completed, evaluate.count, deadline_hit)


def _initial_population(
    seeds: list[tuple[np.ndarray, float]],
    centres: list[np.ndarray],
    size: int,
    rng: np.random.Generator,
    evaluate: _Evaluator,
    lo: float,
    hi: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """``size`` feasible individuals (shape (P, M+1)) and their objectives (P,), or None.

    The feasible seeds are members, so the population always holds a
    feasible individual when there is one; the other slots are random
    candidates around ``centres`` (each gene times U(0.6, 2.0)), rejected
    when they break a limit. A slot whose attempts all fail repeats a
    feasible member. None when not one feasible individual was found.
    """
    members = [h for h, _ in seeds[:size]]
    values = [f for _, f in seeds[:size]]
    genes = centres[0].size
    slots = size - len(members)
    # One vectorised draw for every attempt the fill could need.
    factors = rng.uniform(_INIT_LOW, _INIT_HIGH, size=(slots * _INIT_ATTEMPTS, genes))
    picks = rng.integers(0, len(centres), size=slots * _INIT_ATTEMPTS)
    attempt = 0
    failed = 0
    for _ in range(slots):
        for _ in range(_INIT_ATTEMPTS):
            h = np.clip(centres[picks[attempt]] * factors[attempt], lo, hi)
            attempt += 1
            f = evaluate(h)
            if f is not None:
                members.append(h)
                values.append(f)
                break
        else:
            failed += 1
    if not members:
        return None
    # Slots that found nothing feasible repeat members (deterministically).
    for k in range(failed):
        members.append(members[k % len(members)].copy())
        values.append(values[k % len(values)])
    return np.array(members), np.array(values)


def _tournament(fit: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """Indices of ``count`` parents chosen by binary tournament.

    Tournament rather than roulette: it depends only on the ranking of the
    objectives, so it needs no fitness transform for a minimisation, and its
    selection pressure does not fade when the objectives of the population
    are all close together (which they are late in a run, a few per cent
    apart), nor depend on the weights' scale.
    """
    a = rng.integers(0, fit.size, size=count)
    b = rng.integers(0, fit.size, size=count)
    return np.where(fit[a] <= fit[b], a, b)


def _mutate(
    h: np.ndarray, rng: np.random.Generator, rate: float, sigma: float, lo: float, hi: float
) -> np.ndarray:
    """Each gene, with probability ``rate``, times exp(sigma * N(0, 1)), clipped to [lo, hi]."""
    mask = rng.random(h.size) < rate
    if not mask.any():
        return h
    step = np.exp(sigma * rng.standard_normal(h.size))
    return np.clip(np.where(mask, h * step, h), lo, hi)


def _next_generation(
    pop: np.ndarray,
    fit: np.ndarray,
    rng: np.random.Generator,
    evaluate: _Evaluator,
    crossover: float,
    mutation: float,
    sigma: float,
    lo: float,
    hi: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One generation: elitism, tournament selection, blend crossover, mutation, rejection."""
    size, genes = pop.shape
    elite = int(np.argmin(fit))
    new_pop = [pop[elite].copy()]
    new_fit = [float(fit[elite])]
    n_pairs = size // 2  # enough pairs for the size - 1 children beside the elite
    parents = _tournament(fit, rng, 2 * n_pairs).reshape(n_pairs, 2)
    do_cross = rng.random(n_pairs) < crossover
    for pair, (i, j) in enumerate(parents):
        p1, p2 = pop[i], pop[j]
        for child_of, parent, partner in ((0, p1, p2), (1, p2, p1)):
            if len(new_pop) >= size:
                break
            own_fit = float(fit[i] if child_of == 0 else fit[j])
            h, f = parent, own_fit
            for _ in range(1 + _RETRIES):
                cand = parent
                if do_cross[pair]:
                    # BLX-alpha per gene: lambda in [-alpha, 1 + alpha] around
                    # the segment from this parent to its partner.
                    lam = rng.uniform(-_BLEND_ALPHA, 1.0 + _BLEND_ALPHA, size=genes)
                    cand = np.clip(parent + lam * (partner - parent), lo, hi)
                cand = _mutate(cand, rng, mutation, sigma, lo, hi)
                if cand is parent:
                    break  # neither operator changed anything: the parent survives as is
                value = evaluate(cand)
                if value is not None:
                    h, f = cand, value
                    break
            new_pop.append(h.copy())
            new_fit.append(f)
    return np.array(new_pop), np.array(new_fit)
