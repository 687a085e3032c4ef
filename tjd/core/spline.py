"""The cubic-spline model of the paper (§2) with two free virtual knots.

Knots are indexed 0..K-1 with K = M + 2 for M waypoints: knot 0 is the first
waypoint, knot 1 the first virtual knot, knots 2..K-3 the interior waypoints,
knot K-2 the second virtual knot and knot K-1 the last waypoint. There are
K - 1 = M + 1 intervals h_0..h_{K-2} in [s].

Per joint the trajectory is the C2 piecewise cubic whose knot accelerations
("moments") a_k solve the velocity-continuity equations

    h_{k-1} a_{k-1} + 2 (h_{k-1} + h_k) a_k + h_k a_{k+1}
        = 6 [(p_{k+1} - p_k) / h_k - (p_k - p_{k-1}) / h_{k-1}],   k = 1..K-2

with the virtual positions eliminated through the boundary conditions
(paper eqs. 4-5, see docs/errata.md), with v_s, a_s the start and v_e, a_e
the end velocity and acceleration:

    p_1     = p_0     + h_0 v_s     + h_0^2 a_s / 3     + h_0^2 a_1 / 6
    p_{K-2} = p_{K-1} - h_{K-2} v_e + h_{K-2}^2 a_e / 3 + h_{K-2}^2 a_{K-2} / 6.

That leaves a tridiagonal (not symmetric) system in a_1..a_{K-2}, shared by
all joints: one banded O(M) solve per evaluation. :func:`evaluate_knots`
optionally returns the exact derivatives of every knot quantity with respect
to the intervals (implicit differentiation of the same system), which the
optimisers use as analytic gradients.

This module is pure numpy/scipy: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgtsv

from ..errors import ErrorCode, InputError

__all__ = [
    "KnotSensitivities",
    "KnotStates",
    "SplineEnds",
    "dense_knot_accelerations",
    "evaluate_knots",
    "evaluate_spline",
    "spline_states",
    "waypoints_to_knots",
]


@dataclass(frozen=True)
class KnotSensitivities:
    """Derivatives of the knot states with respect to the intervals.

    Each array has shape (K, K-1, N) (``jerk``: (K-1, K-1, N)): entry
    ``[k, i, n]`` is d(quantity at knot k of joint n) / d h_i.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


@dataclass(frozen=True)
class KnotStates:
    """The spline at its knots.

    ``intervals`` shape (K-1,) in [s]; ``position``, ``velocity``,
    ``acceleration`` shape (K, N); ``jerk`` shape (K-1, N), constant on each
    interval. ``sensitivities`` is set when derivatives were requested.
    """

    intervals: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    sensitivities: KnotSensitivities | None = None

    @property
    def knot_times(self) -> np.ndarray:
        """Shape (K,): cumulative times of the knots in [s], starting at 0."""
        return np.concatenate(([0.0], np.cumsum(self.intervals)))


def waypoints_to_knots(waypoints: np.ndarray) -> np.ndarray:
    """Knot positions with the virtual knots set to zero, shape (M+2, N).

    ``waypoints`` has shape (M, N); rows 1 and M of the result are the
    virtual knots (filled in by :func:`evaluate_knots`).
    """
    m, n = waypoints.shape
    knots = np.zeros((m + 2, n))
    knots[0] = waypoints[0]
    knots[2:m] = waypoints[1 : m - 1]
    knots[m + 1] = waypoints[m - 1]
    return knots


def _boundary(n: int, *states: np.ndarray | None) -> list[np.ndarray]:
    """Boundary states as float arrays of shape (N,), zero where None."""
    return [np.zeros(n) if x is None else np.asarray(x, dtype=float) for x in states]


#: End intervals below this [s] square without overflow (the at-rest shortcut's condition).
_SAFE_INTERVAL = 1e150


class SplineEnds(NamedTuple):
    """The start and end velocity and acceleration, shape (N,) each, arranged for the solve.

    ``signed_velocity`` is ``[v_s, -v_e]`` and ``acceleration`` ``[a_s, a_e]``
    (shape (2, N)): the virtual knots then read ``p + h v + h^2 a / 3 + ...``
    at both ends, one array expression for the two. A problem builds this once
    (:meth:`of`) for all its spline solves.
    """

    start_velocity: np.ndarray
    start_acceleration: np.ndarray
    end_velocity: np.ndarray
    end_acceleration: np.ndarray
    signed_velocity: np.ndarray
    acceleration: np.ndarray
    zero: bool  # no entry is nonzero (rest to rest)
    at_rest: bool  # every entry is +0.0 (not -0.0, not NaN)

    @classmethod
    def of(cls, n: int, *states: np.ndarray | None) -> SplineEnds:
        """From start velocity, start acceleration, end velocity, end acceleration (None: zero)."""
        if all(x is None for x in states):  # at rest: no need to look
            raw = np.zeros((4, n))  # v_s, v_e, a_s, a_e
            return cls(raw[0], raw[2], raw[1], raw[3], raw[:2] * _END_SIGNS, raw[2:], True, True)
        sv, sa, ev, ea = _boundary(n, *states)
        raw = np.empty((4, n))
        raw[0], raw[1], raw[2], raw[3] = sv, ev, sa, ea
        zero = not raw.any()
        at_rest = zero and not np.signbit(raw).any()
        return cls(sv, sa, ev, ea, raw[:2] * _END_SIGNS, raw[2:], zero, at_rest)


#: Row signs making ``[v_s, v_e]`` into :attr:`SplineEnds.signed_velocity` (x * -1 is -x exactly).
_END_SIGNS = np.array([[1.0], [-1.0]])
_END_SIGNS.flags.writeable = False


def evaluate_knots(
    intervals: np.ndarray,
    waypoints: np.ndarray,
    *boundary: np.ndarray | None,
    derivatives: bool = False,
) -> KnotStates:
    """The paper's case of :func:`evaluate_spline`: knots at the waypoints and the two virtual ones.

    ``intervals`` shape (M+1,) in [s], all > 0; ``waypoints`` shape (M, N);
    ``boundary``: start velocity, start acceleration, end velocity, end
    acceleration, each shape (N,), zero when None or left out.
    """
    knots = waypoints_to_knots(np.asarray(waypoints, dtype=float))
    return evaluate_spline(intervals, knots, *boundary, derivatives=derivatives)


def evaluate_spline(
    intervals: np.ndarray,
    knot_positions: np.ndarray,
    start_velocity: np.ndarray | None = None,
    start_acceleration: np.ndarray | None = None,
    end_velocity: np.ndarray | None = None,
    end_acceleration: np.ndarray | None = None,
    *,
    derivatives: bool = False,
) -> KnotStates:
    """Solve the spline through fixed knot positions, the two virtual ones solved for.

    ``knot_positions`` shape (K, N): every knot's position; rows 1 and K-2
    (the virtual knots) are ignored and come out of the boundary conditions.
    ``intervals`` shape (K-1,) in [s]. This is the model with free knots
    whose positions are given (:mod:`tjd.core.knots`); :func:`evaluate_knots` is
    the paper's case.
    """
    ends = SplineEnds.of(
        np.shape(knot_positions)[1],
        start_velocity,
        start_acceleration,
        end_velocity,
        end_acceleration,
    )
    return spline_states(intervals, knot_positions, ends, derivatives=derivatives)


def spline_states(
    intervals: np.ndarray,
    knot_positions: np.ndarray,
    ends: SplineEnds,
    *,
    derivatives: bool = False,
) -> KnotStates:
    """:func:`evaluate_spline` with the boundary states as :class:`SplineEnds`.

    Rows ``[::K-1]`` of the knot arrays are the two ends and rows
    ``[1:K-1:K-3]`` the two virtual knots, so each boundary term is one
    (2, N) expression.
    """
    h = np.asarray(intervals, dtype=float)
    k_count, n = np.shape(knot_positions)
    if h.shape != (k_count - 1,):
        raise InputError(
            ErrorCode.INVALID_VALUE,
            f"intervals must have shape ({k_count - 1},) for {k_count} knots, got {h.shape}",
        )
    last = k_count - 1  # index of the final knot
    vlast = k_count - 2  # index of the second virtual knot (= last interval index)
    virtual = slice(1, last, vlast - 1)  # rows 1 and vlast
    h0, hl = float(h[0]), float(h[vlast])
    hc = h[:, None]
    # At rest with sane end intervals every boundary term is h * (+0) = +0 exactly:
    # adding it only turns a -0 into +0, subtracting it changes nothing.
    rest = ends.at_rest and 0.0 < h0 < _SAFE_INTERVAL and 0.0 < hl < _SAFE_INTERVAL

    p = np.array(knot_positions, dtype=float)
    # Virtual knots as c + d * a (the a-independent part goes into the RHS).
    if rest:
        c_virtual = p[::last] + 0.0
    else:
        h_ends = np.array([[h0], [hl]])
        c_virtual = (
            p[::last] + h_ends * ends.signed_velocity + h_ends * h_ends * ends.acceleration / 3.0
        )
    d_first = h0 * h0 / 6.0
    d_last = hl * hl / 6.0
    p[virtual] = c_virtual

    # Rows r = 0..L-1 stand for the continuity equation at knot k = r + 1.
    slope = (p[1:] - p[:-1]) / hc  # (K-1, N)
    rhs = 6.0 * (slope[1:] - slope[:-1])  # (L, N)
    if not rest:
        rhs[:: vlast - 1] -= h_ends * ends.acceleration  # rows 0 and L-1

    banded = _continuity_matrix(h, d_first, d_last)
    moments = _solve_tridiagonal(banded, rhs)

    a = np.empty((k_count, n))
    a[1:last] = moments
    a[::last] = ends.acceleration
    np.add(c_virtual, np.array([[d_first], [d_last]]) * a[virtual], out=p[virtual])

    slope = (p[1:] - p[:-1]) / hc
    a_third, a_sixth = a / 3.0, a / 6.0
    v = np.empty((k_count, n))
    np.subtract(slope, hc * (a_third[:-1] + a_sixth[1:]), out=v[:last])
    np.add(slope[-1], hl * (a_third[last] + a_sixth[vlast]), out=v[last])
    jerk = (a[1:] - a[:-1]) / hc

    sens = None
    if derivatives:
        sens = _sensitivities(
            h, p, a, v, jerk, ends.start_velocity, ends.end_velocity, d_first, d_last, banded
        )
    return KnotStates(h, p, v, a, jerk, sens)


def _continuity_matrix(h: np.ndarray, d_first: float, d_last: float) -> np.ndarray:
    """The continuity system in a_1..a_{K-2}, LAPACK's banded layout, shape (3, K-2).

    ``d_first``, ``d_last``: how the virtual knots' positions depend on a_1 and a_{K-2}.
    """
    vlast = h.shape[0] - 1
    banded = np.zeros((3, vlast))
    banded[0, 1:] = h[1:-1]  # upper: A[r, r+1] = h_{r+1}
    banded[2, :-1] = h[1:-1]  # lower: A[r+1, r] = h_{r+1}
    diag = banded[1]  # A[r, r] = 2 (h_r + h_{r+1})
    np.add(h[:-1], h[1:], out=diag)
    diag *= 2.0
    # Coefficients of p_1 in rows k=1, 2 and of p_{K-2} in rows k=K-2, K-3.
    h0, h1, hl, hl1 = float(h[0]), float(h[1]), float(h[vlast]), float(h[vlast - 1])
    diag[0] += 6.0 * (1.0 / h0 + 1.0 / h1) * d_first
    banded[2, 0] += -6.0 / h1 * d_first
    diag[-1] += 6.0 * (1.0 / hl + 1.0 / hl1) * d_last
    banded[0, -1] += -6.0 / hl1 * d_last
    return banded


def _solve_tridiagonal(banded: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the tridiagonal system in LAPACK's banded layout, shape (3, L), for ``rhs`` (L, R).

    LAPACK's dgtsv directly: the system is tiny for small tasks, where
    scipy's general banded wrapper costs ten times the arithmetic.
    """
    _, _, _, solution, info = dgtsv(banded[2, :-1], banded[1], banded[0, 1:], rhs)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular spline system (dgtsv info {info})")
    return solution


def _sensitivities(
    h: np.ndarray,
    p: np.ndarray,
    a: np.ndarray,
    v: np.ndarray,
    jerk: np.ndarray,
    start_velocity: np.ndarray,
    end_velocity: np.ndarray,
    d_first: float,
    d_last: float,
    banded: np.ndarray,
) -> KnotSensitivities:
    """d(knot states)/d h by implicit differentiation of the continuity system."""
    k_count, n = p.shape
    n_int = k_count - 1
    last, vlast = k_count - 1, k_count - 2
    rows = k_count - 2
    r = np.arange(rows)
    k = r + 1  # the knot of each row

    # Partial derivatives of the residual G_k (with p_1, p_{K-2} substituted)
    # with respect to h at fixed moments: shape (rows, n_int, N).
    dg = np.zeros((rows, n_int, n))
    dg[r, k - 1] += a[k - 1] + 2.0 * a[k] - 6.0 * (p[k] - p[k - 1]) / (h[k - 1] ** 2)[:, None]
    dg[r, k] += 2.0 * a[k] + a[k + 1] + 6.0 * (p[k + 1] - p[k]) / (h[k] ** 2)[:, None]
    dp1_dh0 = start_velocity + 2.0 * h[0] * a[0] / 3.0 + h[0] * a[1] / 3.0
    dpl_dhl = -end_velocity + 2.0 * h[vlast] * a[last] / 3.0 + h[vlast] * a[vlast] / 3.0
    dg[0, 0] += 6.0 * (1.0 / h[0] + 1.0 / h[1]) * dp1_dh0
    dg[1, 0] += -6.0 / h[1] * dp1_dh0
    dg[rows - 1, vlast] += 6.0 * (1.0 / h[vlast] + 1.0 / h[vlast - 1]) * dpl_dhl
    dg[rows - 2, vlast] += -6.0 / h[vlast - 1] * dpl_dhl

    dmom = -_solve_tridiagonal(banded, dg.reshape(rows, n_int * n))
    da = np.zeros((k_count, n_int, n))
    da[1:last] = dmom.reshape(rows, n_int, n)

    dp = np.zeros((k_count, n_int, n))
    dp[1] = d_first * da[1]
    dp[1, 0] += dp1_dh0
    dp[vlast] = d_last * da[vlast]
    dp[vlast, vlast] += dpl_dhl

    i = np.arange(n_int)
    hh = h[:, None, None]
    dslope = (dp[1:] - dp[:-1]) / hh  # (n_int, n_int, N)
    slope = (p[1:] - p[:-1]) / h[:, None]
    dslope[i, i] -= slope / h[:, None]
    dv = np.zeros((k_count, n_int, n))
    dv[:last] = dslope - hh * (da[:-1] / 3.0 + da[1:] / 6.0)
    dv[i, i] -= a[:-1] / 3.0 + a[1:] / 6.0
    # The end velocity is fixed by construction; its derivative is zero.
    dj = (da[1:] - da[:-1]) / hh
    dj[i, i] -= jerk / h[:, None]
    return KnotSensitivities(dp, dv, da, dj)


def dense_knot_accelerations(
    intervals: np.ndarray,
    waypoints: np.ndarray,
    start_velocity: np.ndarray | None = None,
    start_acceleration: np.ndarray | None = None,
    end_velocity: np.ndarray | None = None,
    end_acceleration: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Reference solve of the full 2K-unknown system with a dense matrix.

    Unknowns: all K knot accelerations and all K knot positions, the known
    ones pinned by identity rows, with the raw continuity and boundary
    equations and no elimination. O(M^3); used by tests to check
    :func:`evaluate_knots`.
    Returns (positions (K, N), accelerations (K, N)).
    """
    h = np.asarray(intervals, dtype=float)
    q = np.asarray(waypoints, dtype=float)
    m, n = q.shape
    k_count = m + 2
    start_velocity, start_acceleration, end_velocity, end_acceleration = _boundary(
        n, start_velocity, start_acceleration, end_velocity, end_acceleration
    )
    p_known = waypoints_to_knots(q)
    last, vlast = k_count - 1, k_count - 2
    # Unknown vector: [a_0..a_{K-1}, p_0..p_{K-1}] with the knowns pinned by
    # identity rows, so the equations read exactly as in the module docstring.
    size = 2 * k_count
    pos_out = np.empty((k_count, n))
    acc_out = np.empty((k_count, n))
    for j in range(n):
        mat = np.zeros((size, size))
        rhs = np.zeros(size)
        row = 0
        ia = lambda idx: idx  # noqa: E731 - column of a_idx
        ip = lambda idx: k_count + idx  # noqa: E731 - column of p_idx
        for kk in range(1, k_count - 1):
            mat[row, ia(kk - 1)] = h[kk - 1]
            mat[row, ia(kk)] = 2.0 * (h[kk - 1] + h[kk])
            mat[row, ia(kk + 1)] = h[kk]
            mat[row, ip(kk + 1)] = -6.0 / h[kk]
            mat[row, ip(kk)] = 6.0 / h[kk] + 6.0 / h[kk - 1]
            mat[row, ip(kk - 1)] = -6.0 / h[kk - 1]
            row += 1
        # Start velocity: v_0 = (p_1 - p_0)/h_0 - h_0 a_0/3 - h_0 a_1/6.
        mat[row, ip(1)], mat[row, ip(0)] = 1.0 / h[0], -1.0 / h[0]
        mat[row, ia(0)], mat[row, ia(1)] = -h[0] / 3.0, -h[0] / 6.0
        rhs[row] = start_velocity[j]
        row += 1
        # End velocity: end_velocity = (p_L - p_{L-1})/h + h a_L/3 + h a_{L-1}/6.
        hl = h[vlast]
        mat[row, ip(last)], mat[row, ip(vlast)] = 1.0 / hl, -1.0 / hl
        mat[row, ia(last)], mat[row, ia(vlast)] = hl / 3.0, hl / 6.0
        rhs[row] = end_velocity[j]
        row += 1
        for col, value in ((ia(0), start_acceleration[j]), (ia(last), end_acceleration[j])):
            mat[row, col] = 1.0
            rhs[row] = value
            row += 1
        for kk in range(k_count):
            if kk in (1, vlast):
                continue
            mat[row, ip(kk)] = 1.0
            rhs[row] = p_known[kk, j]
            row += 1
        sol = np.linalg.solve(mat, rhs)
        acc_out[:, j] = sol[:k_count]
        pos_out[:, j] = sol[k_count:]
    return pos_out, acc_out
