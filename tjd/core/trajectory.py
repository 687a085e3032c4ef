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

import numpy as np

__all__ = ["Trajectory"]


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
            raise ValueError(f"knot_times must have shape (K,) with K >= 2, got {t.shape}")
        if p.shape != a.shape or p.ndim != 2 or p.shape[0] != t.size:
            raise ValueError(
                f"positions {p.shape} and accelerations {a.shape} must both be ({t.size}, N)"
            )
        h = t[1:] - t[:-1]
        if not np.all(h > 0):
            raise ValueError("knot_times must be strictly increasing")
        slope = (p[1:] - p[:-1]) / h[:, None]
        v = np.empty_like(p)
        v[:-1] = slope - h[:, None] * (a[:-1] / 3.0 + a[1:] / 6.0)
        v[-1] = slope[-1] + h[-1] * (a[-1] / 3.0 + a[-2] / 6.0)
        self.knot_times = t
        self.positions = p
        self.velocities = v
        self.accelerations = a
        self.jerks = (a[1:] - a[:-1]) / h[:, None]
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

    def evaluate(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
            return pos[0], vel[0], acc[0]
        return pos, vel, acc

    def jerk(self, t: float | np.ndarray) -> np.ndarray:
        """Jerk at time(s) ``t``: shape (N,) or (T, N); the right-hand value at knots."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        idx, _ = self._locate(tt)
        out = self.jerks[idx].copy()
        out[(tt < 0) | (tt > self.knot_times[-1])] = 0.0
        return out[0] if scalar else out

    def sample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Samples at ``rate_hz`` from 0 through the end (the end included).

        Returns ``(times (T,), position (T, N), velocity (T, N), acceleration (T, N))``.
        """
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        count = int(np.floor(self.duration * rate_hz + 1e-9)) + 1
        times = np.arange(count) / rate_hz
        if times[-1] < self.duration:
            times = np.append(times, self.duration)
        pos, vel, acc = self.evaluate(times)
        return times, pos, vel, acc

    def polynomial_coefficients(self) -> np.ndarray:
        """Shape (K-1, 4, N): position on interval i is sum_d c[i, d] * tau^d, tau in [0, h_i].

        Computed once per trajectory (read-only).
        """
        if self._coefficients is None:
            coefficients = np.stack(
                [
                    self.positions[:-1],
                    self.velocities[:-1],
                    self.accelerations[:-1] / 2.0,
                    self.jerks / 6.0,
                ],
                axis=1,
            )
            coefficients.flags.writeable = False
            self._coefficients = coefficients
        return self._coefficients

    def peaks(self) -> dict[str, list[float]]:
        """Exact per-joint extremes over the whole motion.

        Keys: ``velocity``, ``acceleration``, ``jerk`` (max absolute value),
        ``position_min``, ``position_max``; each a list of N floats.
        """
        coeffs = self.polynomial_coefficients()  # (I, 4, N)
        vel_coeffs = np.stack(
            [coeffs[:, 1], 2.0 * coeffs[:, 2], 3.0 * coeffs[:, 3], np.zeros_like(coeffs[:, 0])],
            axis=1,
        )
        # Position and velocity pieces side by side (I, 4, 2N): one pass, the same
        # element-wise arithmetic as two.
        n = self.n_joints
        lo, hi = _poly_range(np.concatenate([coeffs, vel_coeffs], axis=2), self._h)
        pos_lo, pos_hi, vel_lo, vel_hi = lo[:, :n], hi[:, :n], lo[:, n:], hi[:, n:]
        return {
            "velocity": np.maximum(np.abs(vel_lo), np.abs(vel_hi)).max(axis=0).tolist(),
            "acceleration": np.abs(self.accelerations).max(axis=0).tolist(),
            "jerk": np.abs(self.jerks).max(axis=0).tolist(),
            "position_min": pos_lo.min(axis=0).tolist(),
            "position_max": pos_hi.max(axis=0).tolist(),
        }


def _poly_range(coeffs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of cubic pieces over [0, h_i].

    ``coeffs`` shape (I, 4, N) in the power basis; returns two (I, N)
    arrays. Candidates: both ends and the real roots of the derivative that
    fall inside the interval.
    """
    c0, c1, c2, c3 = coeffs[:, 0], coeffs[:, 1], coeffs[:, 2], coeffs[:, 3]
    hh = h[:, None]

    def value(tau: np.ndarray) -> np.ndarray:
        return c0 + tau * (c1 + tau * (c2 + tau * c3))

    candidates = [value(np.zeros_like(c0)), value(np.broadcast_to(hh, c0.shape))]
    # derivative: 3 c3 tau^2 + 2 c2 tau + c1 = 0
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
        quad = np.abs(qa) > 1e-300
        roots = [
            np.where(quad, (-qb + sq) / (2.0 * qa), -qc / qb),
            np.where(quad, (-qb - sq) / (2.0 * qa), np.nan),
        ]
        real = np.where(quad, disc >= 0.0, np.abs(qb) > 1e-300)
    for tau in roots:
        inside = real & np.isfinite(tau) & (tau > 0.0) & (tau < hh)
        val = value(np.where(inside, tau, 0.0))
        candidates.append(np.where(inside, val, candidates[0]))
    stack = np.stack(candidates)
    return stack.min(axis=0), stack.max(axis=0)
