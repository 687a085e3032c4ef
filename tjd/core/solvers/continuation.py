"""Large free-knot models on IPOPT in two stages: a stronger knot-spacing term first.

The start of a free-knot refinement, the k = 0 optimum subdivided, puts
every free knot inside a stretch of constant jerk, where it can slide
without changing the motion (:func:`.model._spacing_term`): the only
curvature along those directions is the spacing term's, 1e-4 of the time
weight, and IPOPT needs 110-470 iterations from there (N = 7, M = 30-200),
while from the optimum itself, or from it slowed down by 1-5 %, it needs
26-51. So the first stage solves the same model with the term
:data:`FIRST_REGULARISATION` (100 times stronger), to the looser
:data:`FIRST_TOL`: 60-110 iterations to within about 5e-4 of the final
objective, with the free knots spread where the motion wants them. The
second stage is the model itself (the planner's answer), started from the
first's primal-dual point with IPOPT's warm start (:data:`WARM_START`),
30-120 iterations. docs/solver.md ("Free knots at scale") has the
measurements. Scalar-expression (small) models keep one stage.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from .model import build_model
from .structure import StructureKey
from .watch import silent_stdout

__all__ = [
    "FIRST_REGULARISATION",
    "FIRST_TOL",
    "SECOND_START_ITERATIONS",
    "WARM_START",
    "StagedRun",
    "first_stage",
    "solve_in_stages",
]

#: The first stage's knot-spacing weight, relative to the time weight (the model's: 1e-4).
FIRST_REGULARISATION = 1e-2

#: The first stage's IPOPT tolerance (the second converges to the usual 1e-10).
FIRST_TOL = 1e-5

#: The second stage starts only when this many of the first stage's mean
#: iterations fit before the deadline: IPOPT's set-up and first iteration
#: cannot be cut (N = 7, M = 50, budget 250 ms: 313 ms wall without this).
SECOND_START_ITERATIONS = 2.0

#: IPOPT options of the second stage: start at the first stage's primal-dual
#: point, kept where it is (bound pushes 1e-9, a small initial barrier).
WARM_START = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-8,
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
}


class StagedRun(NamedTuple):
    """What :func:`solve_in_stages` returns: the last stage's CasADi outputs (``x``,
    ``lam_x``, ``lam_g``, ...) and its stats, ``iter_count`` the sum of the stages'."""

    outputs: dict[str, Any]
    stats: dict[str, Any]


def first_stage(key: StructureKey, options: dict[str, Any]) -> ca.Function:
    """The first stage's solver for ``key``: the free-knot model (matrix expressions)
    with :data:`FIRST_REGULARISATION`, IPOPT ``options`` with :data:`FIRST_TOL`."""
    x, p, f, g, _ = build_model(
        key,
        continuous_peaks=True,
        scalar=False,
        regularise=True,
        regularisation=FIRST_REGULARISATION,
    )
    nlp = {"x": x, "p": p, "f": f, "g": g}
    with silent_stdout():
        return ca.nlpsol("tjd_first", "ipopt", nlp, {**options, "ipopt.tol": FIRST_TOL})


def solve_in_stages(
    first: ca.Function,
    second: ca.Function,
    inputs: dict[str, np.ndarray],
    stops: Callable[[float], bool],
    clock: Callable[[], float] = time.perf_counter,
) -> StagedRun:
    """Run ``first`` on ``inputs``, then ``second`` warm-started from its result.

    ``stops(seconds)`` is asked after the first stage, with the time the
    second stage's start would take (:data:`SECOND_START_ITERATIONS` of the
    first's mean iterations, by ``clock``): true when the budget stopped the
    first stage or that time no longer fits (its result is then the answer).
    Returns the last stage's outputs and stats (:class:`StagedRun`), ``iter_count``
    the sum of both.
    """
    started = clock()
    out = first(**inputs)
    stats = dict(first.stats())
    per_iteration = (clock() - started) / max(int(stats.get("iter_count", 0)), 1)
    if stops(SECOND_START_ITERATIONS * per_iteration):
        return StagedRun(out, stats)
    x, lam_x, lam_g = (np.array(out[name]).ravel() for name in ("x", "lam_x", "lam_g"))
    if np.all(np.isfinite(x)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_g)):
        inputs = dict(inputs, x0=x, lam_x0=lam_x, lam_g0=lam_g)
    out = second(**inputs)
    more = dict(second.stats())
    more["iter_count"] = int(stats.get("iter_count", 0)) + int(more.get("iter_count", 0))
    return StagedRun(out, more)
