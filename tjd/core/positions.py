"""The position extremes of the spline's cubics between their knots (pure numpy).

:func:`position_extremes` is the position rows' (and their gradients'), for
:class:`~tjd.core.problem.Problem`; :func:`position_bounds` cheap bounds
around them.
"""

from __future__ import annotations

import numpy as np

from .spline import KnotStates

__all__ = ["position_bounds", "position_extremes"]


def _candidates(ks: KnotStates) -> tuple[np.ndarray, np.ndarray]:
    """Where each interval's position may be extreme and the positions there, shape
    (4, I, N) each: tau = 0, tau = h, and the velocity's two roots in (0, h).

    A root that is not one (complex, outside the interval, none: the velocity
    is linear or constant) takes tau = 0, whose value, the interval's start,
    is a candidate anyway: the extremes are plain min and max over the
    candidates, and an arg-extreme's tau stays the interval's start or end
    unless the root's value is strictly beyond both.
    """
    p0, v0, a0, jk = ks.position[:-1], ks.velocity[:-1], ks.acceleration[:-1], ks.jerk
    h = ks.intervals[:, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # velocity roots: v0 + a0 tau + jk tau^2 / 2 = 0
        qa = 0.5 * jk
        disc = a0 * a0 - 4.0 * qa * v0
        quad = qa != 0.0
        tau = np.empty((4, *p0.shape))
        tau[0] = 0.0
        tau[1] = h
        sq = np.sqrt(np.maximum(disc, 0.0))
        twice = 2.0 * qa
        np.divide(-a0 + sq, twice, out=tau[2])
        np.divide(-a0 - sq, twice, out=tau[3])
        if not quad.all():  # a linear velocity's root (NaN where none: never inside)
            tau[2] = np.where(quad, tau[2], -v0 / a0)
            tau[3] = np.where(quad, tau[3], np.nan)
        roots = tau[2:]
        # (NaN and infinite roots fail the comparisons: h is finite)
        inside = (roots > 0.0) & (roots < h) & ((disc >= 0.0) | ~quad)
        roots[~inside] = 0.0
        values = p0 + tau * (v0 + tau * (a0 / 2.0 + tau * jk / 6.0))
    return tau, values


def position_extremes(ks: KnotStates, derivatives: bool = False):
    """Per-interval min and max positions (I, N), with gradients (I, I, N) if asked
    (:meth:`tjd.core.problem.Problem`'s position rows)."""
    tau, values = _candidates(ks)
    if not derivatives:
        return values.min(axis=0), values.max(axis=0), None, None
    ilo, ihi = values.argmin(axis=0), values.argmax(axis=0)
    take = lambda arr, idx: np.take_along_axis(arr, idx[None], axis=0)[0]  # noqa: E731
    s = ks.sensitivities
    assert s is not None
    n_i = ks.intervals.size

    def grad(idx: np.ndarray) -> np.ndarray:
        t = take(tau, idx)[:, None, :]  # (I, 1, N)
        # Envelope theorem: the root moves but v = 0 there, so only the
        # explicit dependence counts. The end candidate tau = h_i moves
        # with h_i; its derivative is the knot position's at i + 1.
        g = s.position[:-1] + t * (
            s.velocity[:-1] + t * (s.acceleration[:-1] / 2.0 + t * s.jerk / 6.0)
        )
        at_end = (idx == 1)[:, None, :]
        return np.where(at_end, s.position[1:], g).reshape(n_i, n_i, -1)

    return take(values, ilo), take(values, ihi), grad(ilo), grad(ihi)


def position_bounds(ks: KnotStates) -> tuple[np.ndarray, np.ndarray]:
    """Per interval a lower and an upper bound of the position, shape (I, N) each, below and
    above :func:`position_extremes`'s floats: the least and largest of the cubic's Bezier
    points (which hold it), widened by 1e-9 of the magnitudes (far more than the rounding
    of either computation). A cheap test that no position limit can be near."""
    h = ks.intervals[:, None]
    p0 = ks.position[:-1]
    d1, d2 = h * ks.velocity[:-1], h * h * ks.acceleration[:-1]
    d3 = h * h * h * ks.jerk
    points = np.empty((4, *p0.shape))
    points[0] = p0
    np.add(p0, d1 / 3.0, out=points[1])
    np.add(p0, (2.0 * d1 + 0.5 * d2) / 3.0, out=points[2])
    np.add(p0, d1 + 0.5 * d2 + d3 / 6.0, out=points[3])
    slack = 1e-9 * (np.abs(p0) + np.abs(d1) + np.abs(d2) + np.abs(d3))
    return points.min(axis=0) - slack, points.max(axis=0) + slack
