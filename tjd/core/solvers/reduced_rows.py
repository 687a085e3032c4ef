"""The reduced formulation's rows: the limits as functions of the intervals alone.

In the reduced formulation (:mod:`.reduced`, SLSQP) the knot accelerations
are eliminated by the spline solve, so every row is a function of the
intervals h (and the epigraph variables s), with a dense Jacobian from the
spline's sensitivities. Rows are normalised, >= 0 where met, and aim
``LIMIT_MARGIN`` inside every limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..positions import position_extremes
from ..problem import LIMIT_MARGIN, Problem, velocity_extremum
from ..spline import KnotStates

__all__ = ["Constraints", "constraint_values"]


@dataclass(frozen=True)
class Constraints:
    """The constraint rows at one h (:func:`constraint_values`).

    ``values`` shape (C,), >= 0 where met; ``d_dh`` shape (C, I) and ``d_ds``
    shape (C, N) (epigraph columns) when derivatives were asked for;
    ``limits_met``: every true limit holds (the epigraph rows aside).
    """

    values: np.ndarray
    d_dh: np.ndarray | None
    d_ds: np.ndarray | None
    states: KnotStates
    limits_met: bool


def constraint_values(
    problem: Problem,
    h: np.ndarray,
    jerk_bound: np.ndarray | None = None,
    *,
    jerk_ref: np.ndarray | None = None,
    derivatives: bool = False,
) -> Constraints:
    """Normalised inequality constraints (>= 0 when met), with their Jacobian if asked.

    ``jerk_bound`` shape (N,) is the epigraph variable s (max |jerk| per
    joint, in the task's units) or None when the jerk is bounded by its
    limit directly; ``jerk_ref`` shape (N,) normalises the epigraph rows
    (required with ``jerk_bound``; non-positive entries count as 1).

    Quantities are stacked first so the whole set costs a few array ops.
    """
    if jerk_bound is not None:
        if jerk_ref is None:
            raise ValueError("jerk_ref is required with jerk_bound")
        jerk_ref = np.where(np.asarray(jerk_ref, dtype=float) > 0, jerk_ref, 1.0)
    ks = problem.states(h, derivatives=derivatives)
    sens = ks.sensitivities
    n_i = problem.n_intervals
    shrink = 1.0 - LIMIT_MARGIN
    v_ext, tau, at_end = velocity_extremum(ks)
    vlim, alim = problem.limits.velocity * shrink, problem.limits.acceleration * shrink
    # Rows: velocity at interior knots, velocity extremum per interval,
    # acceleration at interior knots, and (without epigraph) jerk.
    parts = [ks.velocity[1:-1] / vlim, v_ext / vlim, ks.acceleration[1:-1] / alim]
    direct_jerk = jerk_bound is None and problem.limits.jerk is not None
    if direct_jerk:
        parts.append(ks.jerk / (problem.limits.jerk * shrink))
    ratio = np.concatenate(parts)  # (R, N)
    # One row per symmetric limit: 1 - |x|/L >= 0. Its kink at x = 0 is
    # where the row is slackest (g = 1), so SQP never sees it; and half
    # the rows halve SLSQP's QP work.
    sign = np.sign(ratio)
    values = [1.0 - np.abs(ratio)]
    grads: list[np.ndarray] = []
    if derivatives:
        t = tau[:, None, :]
        dv_ext = sens.velocity[:-1] + t * (sens.acceleration[:-1] + 0.5 * t * sens.jerk)
        idx = np.arange(n_i)
        dv_ext[idx, idx] += np.where(at_end, ks.acceleration[1:], 0.0)
        gparts = [sens.velocity[1:-1] / vlim, dv_ext / vlim, sens.acceleration[1:-1] / alim]
        if direct_jerk:
            gparts.append(sens.jerk / (problem.limits.jerk * shrink))
        grads = [-sign[:, None, :] * np.concatenate(gparts)]  # (R, I, N)
    if jerk_bound is not None:
        ref = jerk_ref
        jr = ks.jerk / ref
        values.append(jerk_bound / ref - np.abs(jr))
        if derivatives:
            grads.append(-np.sign(jr)[:, None, :] * (sens.jerk / ref))
    if problem.limits.position_min is not None or problem.limits.position_max is not None:
        _position_rows(problem, ks, derivatives, values, grads)
    g = np.concatenate(values).reshape(-1)  # row r * N + n: joint n
    # Limit rows are all but the epigraph pair; >= -LIMIT_MARGIN / 2 there
    # still means every true limit holds (the rows aim LIMIT_MARGIN inside).
    limit_rows = (
        g if jerk_bound is None else np.delete(g, np.s_[ratio.size : ratio.size + ks.jerk.size])
    )
    limits_met = bool(limit_rows.min() >= -0.5 * LIMIT_MARGIN) and bool(
        h.min() >= problem.min_interval
    )
    if not derivatives:
        return Constraints(g, None, None, ks, limits_met)
    dg_dh = np.concatenate(grads).transpose(0, 2, 1).reshape(-1, n_i)
    dg_ds = None
    if jerk_bound is not None:
        dg_ds = _epigraph_jacobian(g.size, ratio.shape[0], ks.jerk.shape[0], jerk_ref)
    return Constraints(g, dg_dh, dg_ds, ks, limits_met)


def _position_rows(
    problem: Problem, ks: KnotStates, derivatives: bool, values: list, grads: list
) -> None:
    """Append the position-limit rows (and their gradients) to ``values`` (``grads``)."""
    pmin, pmax, gmin, gmax = position_extremes(ks, derivatives)
    span = problem.position_span()
    if problem.limits.position_max is not None:
        values.append((problem.limits.position_max - LIMIT_MARGIN * span - pmax) / span)
        if derivatives:
            grads.append(-gmax / span)
    if problem.limits.position_min is not None:
        values.append((pmin - problem.limits.position_min - LIMIT_MARGIN * span) / span)
        if derivatives:
            grads.append(gmin / span)


def _epigraph_jacobian(
    n_rows: int, rows_before: int, n_jerk_rows: int, jerk_ref: np.ndarray
) -> np.ndarray:
    """d g / d s, shape (n_rows, N): only the epigraph rows depend on s, +1/ref for their joint."""
    n = jerk_ref.shape[0]
    dg_ds = np.zeros((n_rows, n))
    block = np.tile(np.diag(1.0 / jerk_ref), (n_jerk_rows, 1))
    dg_ds[rows_before * n : (rows_before + n_jerk_rows) * n] = block
    return dg_ds
