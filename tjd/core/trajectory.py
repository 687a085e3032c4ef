"""Piecewise-cubic joint trajectories: exact evaluation and exact peaks.

A :class:`Trajectory` is fully determined by its knot times, knot positions
and knot accelerations (the cubic-spline "moments"): velocities and jerks
follow from them. That is why the wire Solution carries ``knots`` and
``knot_accelerations``: any client can rebuild the exact motion.

Peaks here are computed from the per-interval polynomials by their own code
(critical points of each polynomial), independent of the optimiser's
constraint functions, so :mod:`tjd.core.verify` can use them as a second opinion.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ErrorCode, InputError

__all__ = ["Samples", "States", "Trajectory"]


class States(NamedTuple):
    """Joint states at one time, each shape (N,), or at T times, each (T, N)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class Samples(NamedTuple):
    """A trajectory sampled at a fixed rate: ``times`` shape (T,) in [s], the states (T, N)."""

    times: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class Trajectory:
    """A C2 piecewise-cubic trajectory for N joints.

    ``knot_times`` shape (K,) strictly increasing from 0, in [s];
    ``positions`` and ``accelerations`` shape (K, N) in the task's units.
    """

    __slots__ = (
        "_coefficients",
        "_h",
        "accelerations",
        "jerks",
        "knot_states",
        "knot_times",
        "positions",
        "velocities",
    )

    def __init__(
        self, knot_times: np.ndarray, positions: np.ndarray, accelerations: np.ndarray
    ) -> None:
        t = np.asarray(knot_times, dtype=float)
        p = np.asarray(positions, dtype=float)
        a = np.asarray(accelerations, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise InputError(
                ErrorCode.INVALID_VALUE,
                f"knot_times must have shape (K,) with K >= 2, got {t.shape}",
            )
        if p.shape != a.shape or p.ndim != 2 or p.shape[0] != t.size:
            raise InputError(
                ErrorCode.INVALID_VALUE,
                f"positions {p.shape} and accelerations {a.shape} must both be ({t.size}, N)",
            )
        h = t[1:] - t[:-1]
        if not (h > 0).all():
            raise InputError(ErrorCode.INVALID_VALUE, "knot_times must be strictly increasing")
        hh = h[:, None]
        slope = (p[1:] - p[:-1]) / hh
        a_third, a_sixth = a / 3.0, a / 6.0
        #: Shape (3, K, N): positions, velocities, accelerations at the knots (the three are views).
        self.knot_states = states = np.empty((3, *p.shape))
        states[0], states[2] = p, a
        v = states[1]
        np.subtract(slope, hh * (a_third[:-1] + a_sixth[1:]), out=v[:-1])
        np.add(slope[-1], h[-1] * (a_third[-1] + a_sixth[-2]), out=v[-1])
        self.knot_times = t
        self.positions, self.velocities, self.accelerations = states
        self.jerks = (a[1:] - a[:-1]) / hh
        self._h = h
        self._coefficients: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Total time in [s]."""
        return float(self.knot_times[-1])

    @property
    def n_joints(self) -> int:
        return self.positions.shape[1]

    @property
    def intervals(self) -> np.ndarray:
        """Shape (K-1,): knot intervals in [s]."""
        return self._h

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tc = np.clip(t, 0.0, self.knot_times[-1])
        idx = np.searchsorted(self.knot_times, tc, side="right") - 1
        idx = np.clip(idx, 0, self.knot_times.size - 2)
        return idx, tc - self.knot_times[idx]

    def evaluate(self, t: float | np.ndarray) -> States:
        """Position, velocity and acceleration at time(s) ``t`` in [s].

        ``t`` scalar gives arrays of shape (N,); shape (T,) gives (T, N).
        Times are clamped to [0, duration]: before the start and after the
        end the trajectory holds its boundary state.
        """
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        idx, tau = self._locate(tt)
        tau = tau[:, None]
        p0, v0, a0, j0 = (
            self.positions[idx],
            self.velocities[idx],
            self.accelerations[idx],
            self.jerks[idx],
        )
        pos = p0 + tau * (v0 + tau * (a0 / 2.0 + tau * j0 / 6.0))
        vel = v0 + tau * (a0 + tau * j0 / 2.0)
        acc = a0 + tau * j0
        # Past the end the motion is over: hold the end state exactly.
        after = tt > self.knot_times[-1]
        if np.any(after):
            pos[after] = self.positions[-1]
            vel[after] = self.velocities[-1]
            acc[after] = self.accelerations[-1]
        if scalar:
            return States(pos[0], vel[0], acc[0])
        return States(pos, vel, acc)

    def jerk(self, t: float | np.ndarray) -> np.ndarray:
        """Jerk at time(s) ``t``: shape (N,) or (T, N); the right-hand value at knots."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        idx, _ = self._locate(tt)
        out = self.jerks[idx].copy()
        out[(tt < 0) | (tt > self.knot_times[-1])] = 0.0
        return out[0] if scalar else out

    def sample(self, rate_hz: float) -> Samples:
        """Samples at ``rate_hz`` from 0 through the end (the end included)."""
        if not rate_hz > 0:
            raise InputError(ErrorCode.INVALID_VALUE, f"rate_hz must be > 0, got {rate_hz!r}")
        count = int(np.floor(self.duration * rate_hz + 1e-9)) + 1
        times = np.arange(count) / rate_hz
        if times[-1] < self.duration:
            times = np.append(times, self.duration)
        return Samples(times, *self.evaluate(times))

    def polynomial_coefficients(self) -> np.ndarray:
        """Shape (K-1, 4, N): position on interval i is sum_d c[i, d] * tau^d, tau in [0, h_i].

        Computed once per trajectory (read-only): a view of :meth:`pieces`.
        """
        return self.pieces()[:, 0].transpose(1, 0, 2)

    def pieces(self) -> np.ndarray:
        """Shape (4, 2, K-1, N): the power-basis coefficients of every piece, degree first.

        ``[:, 0]`` holds the position pieces (``[d, 0, i, n]`` is
        :meth:`polynomial_coefficients`' ``[i, d, n]``), ``[:, 1]`` the
        velocity pieces ``c1 + 2 c2 tau + 3 c3 tau^2``, i.e. ``(c1, 2 c2, 3 c3, 0)``:
        side by side, one pass of array arithmetic serves both. Read-only,
        computed once.
        """
        if self._coefficients is None:
            c = np.empty((4, 2, *self.jerks.shape))
            c[:3, 0] = self.knot_states[:, :-1]
            c[3, 0] = self.jerks
            c[2:, 0] /= _TAYLOR_DIVISORS
            c[:3, 1] = c[1:, 0] * _DERIVATIVE_FACTORS
            c[3, 1] = 0.0
            c.flags.writeable = False
            self._coefficients = c
        return self._coefficients

    def peaks(self) -> dict[str, list[float]]:
        """Exact per-joint extremes over the whole motion.

        Keys: ``velocity``, ``acceleration``, ``jerk`` (max absolute value),
        ``position_min``, ``position_max``; each a list of N floats.
        """
        lo, hi = _poly_range(self.pieces(), self._h)
        lowest, highest = lo.min(axis=1), hi.max(axis=1)  # (2, N): position, velocity
        # max_i max(|lo_i|, |hi_i|) = max(|min_i lo_i|, |max_i hi_i|), as lo_i <= hi_i
        return {
            "velocity": np.maximum(np.abs(lowest[1]), np.abs(highest[1])).tolist(),
            "acceleration": np.abs(self.accelerations).max(axis=0).tolist(),
            "jerk": np.abs(self.jerks).max(axis=0).tolist(),
            "position_min": lowest[0].tolist(),
            "position_max": highest[0].tolist(),
        }


#: ``c[2:]`` of a position piece: acceleration / 2 and jerk / 6.
_TAYLOR_DIVISORS = np.array([2.0, 6.0])[:, None, None]
#: A velocity piece's first three coefficients from the position piece's last three.
_DERIVATIVE_FACTORS = np.array([1.0, 2.0, 3.0])[:, None, None]
#: Signs of the square root in the two roots of a quadratic.
_ROOT_SIGNS = np.array([1.0, -1.0])
for _constant in (_TAYLOR_DIVISORS, _DERIVATIVE_FACTORS, _ROOT_SIGNS):
    _constant.flags.writeable = False


def _poly_range(coeffs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of cubic pieces over [0, h_i].

    ``coeffs`` shape (4, ..., I, N) in the power basis, degree first
    (:meth:`Trajectory.pieces`); returns two (..., I, N) arrays. Candidates:
    both ends and the real roots of the derivative that fall inside the
    interval (a root outside counts as the start, tau = 0), all four
    evaluated in one (4, ..., I, N) array.
    """
    c0, c1, c2, c3 = coeffs
    hh = h[:, None]
    # derivative: qa tau^2 + qb tau + qc = 3 c3 tau^2 + 2 c2 tau + c1 = 0
    qc, qb, qa = coeffs[1:] * _DERIVATIVE_FACTORS.reshape(3, *(1,) * (coeffs.ndim - 1))
    quad = np.abs(qa) > 1e-300
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        # sqrt(disc < 0) is NaN, and a NaN root is never inside (0, h)
        roots = -qb + np.multiply.outer(_ROOT_SIGNS, np.sqrt(disc))  # (2, ..., I, N)
        roots /= 2.0 * qa
        roots[0] = np.where(quad, roots[0], -qc / qb)
    # (NaN and infinite roots fail the comparisons)
    inside = (roots > 0.0) & (roots < hh)
    inside[0] &= quad | (np.abs(qb) > 1e-300)  # a linear derivative's root: if it has one
    inside[1] &= quad  # only a quadratic has a second
    tau = np.zeros((4, *c0.shape))
    tau[1] = hh
    np.copyto(tau[2:], roots, where=inside)
    val = c0 + tau * (c1 + tau * (c2 + tau * c3))
    return val.min(axis=0), val.max(axis=0)
