"""The time-jerk optimisation problem over the knot intervals (paper §2-4).

:class:`Problem` is what both optimisers see: the objective
``w_time * sum(h) + w_jerk * sum_n max_i |jerk_{i,n}|`` of the intervals h
in [s], the limits as smooth-by-pieces inequality constraints with analytic
Jacobians, the paper's initial guess, and the closed-form scaling that makes
any h feasible when the motion starts and ends at rest (docs/model.md).

These constraint formulas are the optimiser's own; :mod:`tjd.core.verify` checks
results with different code.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache, partial
from typing import NamedTuple

import numpy as np

from .feasibility import check_boundary_states
from .knots import knot_layout
from .positions import position_bounds, position_extremes
from .spline import KnotStates, SplineEnds, spline_states, waypoints_to_knots
from .task import Task

__all__ = ["Evaluation", "FirstStart", "Problem", "velocity_extremum"]

# The optimiser aims this far inside every limit (relative), so that a
# converged SQP point passes exact verification despite its own tolerance.
LIMIT_MARGIN = 1e-9
#: A position this far beyond its limit (relative to the limits' span) counts as on
#: it: a waypoint on its limit, passed at rest, is reached with rounding errors of
#: ~1e-17 on either side, and an exact check (violation <= 0) then rejected every
#: trajectory of a feasible task. A thousandth of the verification's slack.
POSITION_ROUNDING = 1e-12


@dataclass(frozen=True)
class Evaluation:
    """The problem at one h: objective, worst normalised violation, knot states.

    ``violation_bound`` is the violation, or with ``exact`` (which computes it)
    a bound above it that was enough to tell feasibility so far.
    """

    intervals: np.ndarray
    objective: float
    violation_bound: float
    states: KnotStates
    exact: Callable[[], float] | None = None

    @cached_property
    def violation(self) -> float:
        """max over constraints of (value/limit - 1); <= 0 is feasible."""
        return self.violation_bound if self.exact is None else self.exact()

    @property
    def feasible(self) -> bool:
        return self.violation_bound <= 0.0 or (self.exact is not None and self.violation <= 0.0)


class FirstStart(NamedTuple):
    """The planner's first start, ``intervals`` shape (I,) in [s]; for rest-to-rest tasks
    also the closed-form ``fallback`` (rate limits met by construction) and its
    ``fallback_evaluation`` (None from a moving start)."""

    intervals: np.ndarray
    fallback: np.ndarray | None
    fallback_evaluation: Evaluation | None


class Problem:
    """A task as an optimisation problem in the intervals h, shape (M+1,)."""

    def __init__(self, task: Task) -> None:
        self.task = task
        self.waypoints = task.waypoints
        #: Knot positions of the paper's model, shape (M+2, N): the virtual rows are solved for.
        self.knot_positions = waypoints_to_knots(task.waypoints)
        self.n_joints = task.n_joints
        self.n_intervals = task.n_waypoints + 1
        # The task's own records: one name per quantity at every layer (limits.velocity, ...).
        self.limits = task.limits
        self.weights = task.weights
        self.min_interval = task.min_interval
        # The intervals' lower bounds by the number of intervals (:meth:`min_intervals`).
        self._min_intervals = {self.n_intervals: np.full(self.n_intervals, task.min_interval)}
        self.start, self.end = task.start_state, task.end_state
        start, end = task.start, task.end  # None: at rest
        self._spline_ends = SplineEnds.of(
            self.n_joints,
            None if start is None else start.velocity,
            None if start is None else start.acceleration,
            None if end is None else end.velocity,
            None if end is None else end.acceleration,
        )
        # task.rests_at_ends (both states zero), read off the arrays just built
        self.rests_at_ends = self._spline_ends.zero
        self.has_position_limits = (
            self.limits.position_min is not None or self.limits.position_max is not None
        )
        check_boundary_states(task, self.start, self.end)
        # The limits that scale (velocity, acceleration, jerk when bounded), shape (L, N).
        rate = [self.limits.velocity, self.limits.acceleration]
        if self.limits.jerk is not None:
            rate.append(self.limits.jerk)
        self._rate_limits = np.array(rate, dtype=float)

    def min_intervals(self, n_intervals: int) -> np.ndarray:
        """Shape (n_intervals,): each interval's lower bound in [s] in the layout with
        that many intervals: the paper's (M+1), or one with k free knots per gap (M+1 +
        k (M-1); :meth:`tjd.core.knots.KnotLayout.min_intervals`)."""
        low = self._min_intervals.get(n_intervals)
        if low is None:
            free_knots, rest = divmod(n_intervals - self.n_intervals, self.n_intervals - 2)
            if rest or free_knots < 0:
                raise ValueError(
                    f"no knot layout of {self.n_intervals - 1} waypoints has "
                    f"{n_intervals} intervals"
                )
            layout = knot_layout(self.n_intervals - 1, free_knots)
            low = self._min_intervals[n_intervals] = layout.min_intervals(self.min_interval)
        return low

    def without_position_limits(self) -> Problem:
        """The same problem without its position limits (its spline, boundary checks and
        other limits unchanged, so not built again)."""
        free = copy.copy(self)
        free.limits = replace(self.limits, position_min=None, position_max=None)
        free.task = self.task.with_changes(limits=free.limits)
        free.has_position_limits = False
        return free

    def at_rest(self) -> Problem:
        """The same waypoints and limits, starting and ending at rest (its boundary checks
        are a moving problem's, already passed: not repeated)."""
        rest = copy.copy(self)
        rest.task = self.task.with_changes(start=None, end=None)
        rest.start, rest.end = rest.task.start_state, rest.task.end_state
        rest._spline_ends = SplineEnds.of(self.n_joints, None, None, None, None)
        rest.rests_at_ends = True
        return rest

    # ------------------------------------------------------------------ #
    # model evaluation

    def states(
        self, h: np.ndarray, derivatives: bool = False, knot_positions: np.ndarray | None = None
    ) -> KnotStates:
        """The exact spline for intervals ``h``.

        ``knot_positions`` shape (K, N) gives the free knots' positions (:mod:`tjd.core.knots`).
        """
        knots = self.knot_positions if knot_positions is None else knot_positions
        return spline_states(h, knots, self._spline_ends, derivatives=derivatives)

    def evaluate(self, h: np.ndarray, knot_positions: np.ndarray | None = None) -> Evaluation:
        """Objective and worst violation at h (exact peaks from the knot states)."""
        h = np.asarray(h, dtype=float)
        return self.evaluate_states(h, self.states(h, knot_positions=knot_positions))

    def evaluate_states(self, h: np.ndarray, ks: KnotStates) -> Evaluation:
        """:meth:`evaluate` given ``ks``, the knot states of ``h`` (e.g. those of a
        problem with the same waypoints and boundary states)."""
        peaks = self._peaks(ks)
        objective = self.weights.time * float(h.sum()) + self.weights.jerk * float(peaks[2].sum())
        bound, exact = self._violation(ks, peaks, bound=True)
        return Evaluation(
            h, objective, bound, ks, None if exact else partial(self._violation, ks, peaks)
        )

    def violation(self, ks: KnotStates) -> float:
        """Worst normalised limit excess at the knot states (<= 0: every limit met)."""
        return self._violation(ks, self._peaks(ks))

    def _violation(self, ks: KnotStates, peaks: np.ndarray, bound: bool = False):
        """:meth:`violation` given the knot states' :meth:`_peaks`; with ``bound``
        (value, exact): the position limits' part may be the bound of
        :meth:`_position_bound` (then not exact), which is the same float when
        it is below the rate limits' (whose maximum then leaves it out)."""
        # per limit the worst joint; Python's max over them, as the list of three before
        ratios = (peaks[: len(self._rate_limits)] / self._rate_limits).max(axis=1).tolist()
        violation, exact = max(ratios) - 1.0, True
        if self.has_position_limits:
            far = self._position_bound(ks)
            if far is None or (not bound and not far < violation):
                violation = max(violation, self._position_violation(ks))
            elif not far < violation:
                violation, exact = max(violation, far), False
        if ks.intervals.size == self.n_intervals:
            # max_i (m - h_i) is m - min_i h_i exactly (rounding is monotonic)
            shortest = float(ks.intervals.min())
            violation = max(violation, (self.min_interval - shortest) / self.min_interval)
        else:  # free knots: the pieces' own bounds
            low = self.min_intervals(ks.intervals.size)
            violation = max(violation, float(((low - ks.intervals) / low).max()))
        return (violation, exact) if bound else violation

    @staticmethod
    def _peaks(ks: KnotStates) -> np.ndarray:
        """Per joint the peak |velocity|, |acceleration| and |jerk|, shape (3, N).

        The velocity's: at the knots and at each interval's acceleration zero
        clamped into [0, h_i] (as :func:`velocity_extremum`, whose clamp may
        differ from this one in the sign of a zero tau only: no |velocity| changes).
        """
        a0, jerk, v0 = ks.acceleration[:-1], ks.jerk, ks.velocity[:-1]
        tau = np.divide(-a0, jerk, out=np.zeros(jerk.shape), where=jerk != 0.0)
        np.maximum(tau, 0.0, out=tau)
        np.minimum(tau, ks.intervals[:, None], out=tau)
        # |velocity| at the knots and the extrema, |acceleration|, |jerk|: one buffer,
        # one max per quantity (reduceat over its rows)
        k_count, i_count = ks.velocity.shape[0], jerk.shape[0]
        values = np.empty((2 * (k_count + i_count), jerk.shape[1]))
        values[:k_count] = ks.velocity
        np.add(v0, tau * (a0 + 0.5 * jerk * tau), out=values[k_count : k_count + i_count])
        values[k_count + i_count : 2 * k_count + i_count] = ks.acceleration
        values[2 * k_count + i_count :] = jerk
        np.abs(values, out=values)
        return np.maximum.reduceat(values, [0, k_count + i_count, 2 * k_count + i_count], axis=0)

    def position_slack(self, ks: KnotStates) -> float:
        """The least distance of the knot states' positions to a position limit, per span."""
        return -self._position_violation(ks)

    def _position_bound(self, ks: KnotStates) -> float | None:
        """A bound above :meth:`_position_violation` (:func:`.positions.position_bounds`, by
        monotonic operations), None when it is not finite."""
        low, high = position_bounds(ks)
        worst = self._position_worst(low, high)
        return worst if math.isfinite(worst) and (self.position_span() > 0.0).all() else None

    def _position_violation(self, ks: KnotStates) -> float:
        return self._position_worst(*position_extremes(ks)[:2])

    def _position_worst(self, pmin: np.ndarray, pmax: np.ndarray) -> float:
        """The worst excess over a position limit per span, less :data:`POSITION_ROUNDING`."""
        worst = -np.inf
        span = self.position_span()
        if self.limits.position_max is not None:
            worst = max(worst, float(np.max((pmax - self.limits.position_max) / span)))
        if self.limits.position_min is not None:
            worst = max(worst, float(np.max((self.limits.position_min - pmin) / span)))
        return worst - POSITION_ROUNDING

    def position_span(self) -> np.ndarray:
        """Per joint the scale of the position rows' margin: the limits' span (or |limit|, >= 1)."""
        if self.limits.position_min is not None and self.limits.position_max is not None:
            return self.limits.position_max - self.limits.position_min
        ref = (
            self.limits.position_max
            if self.limits.position_max is not None
            else self.limits.position_min
        )
        return np.maximum(np.abs(ref), 1.0)

    # ------------------------------------------------------------------ #
    # starting points and the scaling law

    def initial_guess(self) -> np.ndarray:
        """The paper's §4.1 guess (docs/errata.md): each interval long enough for every joint.

        The first and last waypoint segments are split at their midpoints by
        the virtual knots (in thirds when M = 2). Shape (M+1,) in [s].
        """
        q = self.waypoints
        rows, divisors = _guess_segments(q.shape[0])
        dd = np.abs(q[1:] - q[:-1])[rows] / divisors  # (M+1, N)
        h = np.maximum(
            1.5 * dd / self.limits.velocity, 2.0 * np.sqrt(dd / self.limits.acceleration)
        )
        if self.limits.jerk is not None:
            h = np.maximum(h, np.cbrt(6.0 * dd / self.limits.jerk))
        h = h.max(axis=1)
        top = h.max()
        if top <= 0.0:
            return np.full(self.n_intervals, self.min_interval)
        return np.maximum(h, 1e-3 * top)

    def scale_factor(self, h: np.ndarray, knot_positions: np.ndarray | None = None) -> float:
        """Smallest c with c * h meeting every limit that scales (rest-to-rest only).

        Velocity scales as 1/c, acceleration as 1/c^2, jerk as 1/c^3; the
        minimum interval also bounds c from below. Position limits do not
        scale and are not considered.
        """
        ks = self.states(h, knot_positions=knot_positions)
        ratio = (self._peaks(ks)[: len(self._rate_limits)] / self._rate_limits).max(axis=1)
        c = max(float(ratio[0]), float(np.sqrt(ratio[1])))
        if self.limits.jerk is not None:
            c = max(c, float(np.cbrt(ratio[2])))
        if ks.intervals.size == self.n_intervals:
            return max(c, float(self.min_interval / ks.intervals.min()))
        return max(c, float((self.min_intervals(ks.intervals.size) / ks.intervals).max()))

    def polished(self, h: np.ndarray) -> np.ndarray:
        """A converged point made exactly feasible where the scaling law allows.

        SLSQP and IPOPT meet constraints to their tolerance only; stretching time
        by the (tiny) factor that the scaling law gives removes the excess.
        """
        h = np.maximum(h, self.min_interval)
        if self.rests_at_ends and not self.evaluate(h).feasible:
            return self.scale_to_feasible(h, allow_shrink=False)
        return h

    def scale_to_feasible(
        self, h: np.ndarray, allow_shrink: bool = True, knot_positions: np.ndarray | None = None
    ) -> np.ndarray:
        """``c * h`` with c from :meth:`scale_factor` (never below 1 unless ``allow_shrink``)."""
        if not self.rests_at_ends:
            raise ValueError("the scaling law holds only when the motion starts and ends at rest")
        c = self.scale_factor(h, knot_positions)
        if not allow_shrink:
            c = max(c, 1.0)
        # A hair over c absorbs the rounding of the power laws.
        return h * (c * (1.0 + 4e-15)) if c > 0 else h

    def scale_to_best(
        self,
        h: np.ndarray,
        tight: np.ndarray | None = None,
        knot_positions: np.ndarray | None = None,
        tight_states: KnotStates | None = None,
    ) -> np.ndarray:
        """The best uniform rescaling ``c * h`` that is feasible (rest-to-rest only).

        Along c the objective is ``w_time * c * T0 + w_jerk * J0 / c^3``,
        smallest at ``c = (3 w_jerk J0 / (w_time T0))^(1/4)``; feasibility
        needs at least :meth:`scale_factor`. A better SQP start than the
        tight fallback: fewer iterations, same optimum.
        ``tight`` is ``scale_to_feasible(h)`` when the caller has it already,
        ``tight_states`` its :meth:`states`.
        """
        tight = self.scale_to_feasible(h, knot_positions=knot_positions) if tight is None else tight
        if self.weights.jerk <= 0.0:
            return tight
        if tight_states is None:
            tight_states = self.states(tight, knot_positions=knot_positions)
        jerk_sum = float(np.abs(tight_states.jerk).max(axis=0).sum())
        c = (3.0 * self.weights.jerk * jerk_sum / (self.weights.time * float(tight.sum()))) ** 0.25
        return tight * max(c, 1.0)

    def first_start(self) -> FirstStart:
        """Where the planner's search begins (:class:`FirstStart`)."""
        guess = self.initial_guess()
        if not self.rests_at_ends:
            # No scaling law with a moving start: begin from the rest-to-rest scaling
            # (a good shape) and let the optimiser find feasibility.
            return FirstStart(guess * max(self.scale_factor(guess), 1.0), None, None)
        fallback = self.scale_to_feasible(guess)
        evaluated = self.evaluate(fallback)
        start = self.scale_to_best(guess, tight=fallback, tight_states=evaluated.states)
        return FirstStart(start, fallback, evaluated)


def velocity_extremum(ks: KnotStates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity at the clamped stationary point of each interval.

    Returns ``(value (I, N), tau (I, N), at_end (I, N) bool)``: the
    acceleration's zero (paper eq. 10) clamped into [0, h_i].
    """
    a0, jerk, v0 = ks.acceleration[:-1], ks.jerk, ks.velocity[:-1]
    h = ks.intervals[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(jerk != 0.0, -a0 / jerk, 0.0)
    tau = np.clip(tau, 0.0, h)
    at_end = tau >= h
    return v0 + tau * (a0 + 0.5 * jerk * tau), tau, at_end


@lru_cache(maxsize=64)
def _guess_segments(n_waypoints: int) -> tuple[np.ndarray, np.ndarray]:
    """How :meth:`Problem.initial_guess` splits the M - 1 waypoint segments into M + 1 intervals.

    Returns (segment of each interval, shape (M+1,); its divisor, shape (M+1, 1)):
    the first and last segments halved by the virtual knots, in thirds when M = 2
    (x / 1 is x exactly). Read-only.
    """
    if n_waypoints == 2:
        rows, divisors = np.zeros(3, dtype=int), np.full((3, 1), 3.0)
    else:
        rows = np.clip(np.arange(-1, n_waypoints), 0, n_waypoints - 2)
        divisors = np.ones((n_waypoints + 1, 1))
        divisors[[0, 1, -2, -1]] = 2.0
    rows.flags.writeable = divisors.flags.writeable = False
    return rows, divisors
