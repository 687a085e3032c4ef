"""The symbolic NLP of the simultaneous formulation (see :mod:`.simultaneous` for the
variables and rows), built once per :class:`~.structure.StructureKey`."""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..knots import KnotKind
from .structure import Backend, StructureKey

__all__ = [
    "FREE_KNOT_REGULARISATION",
    "RowCounts",
    "SymbolicNlp",
    "build_model",
    "row_bounds",
    "uses_jerk_fraction",
]

#: The weight, relative to the time weight, of :func:`_spacing_term` in the
#: objective of a free-knot model built with ``regularise`` (docs/solver.md, "Free knots").
FREE_KNOT_REGULARISATION = 1e-4


class RowCounts(NamedTuple):
    """The sizes of g's blocks, in order (the position rows, if any, after them)."""

    n_equalities: int  # C2 continuity and boundary velocities
    n_box_rows: int  # velocity peaks, within +-1
    n_upper_rows: int  # jerk rows, <= 0


class SymbolicNlp(NamedTuple):
    """One structure's NLP: min f(x; p) subject to bounds on x and on the rows g(x; p)."""

    x: Any  # the variables (CasADi SX or MX column)
    p: Any  # the task's parameters
    f: Any  # the objective
    g: Any  # the rows
    rows: RowCounts


class _Parameters(NamedTuple):
    """The task's numbers as symbols, in the order of the parameter vector."""

    q: Any  # waypoints / p_scale, (M, N)
    velocity_limit: Any  # (N,) each
    acceleration_limit: Any
    jerk_limit: Any
    p_scale: Any
    j_ref: Any
    start_velocity: Any
    start_acceleration: Any
    end_velocity: Any
    end_acceleration: Any
    w: Any  # the weights (time, jerk)

    @classmethod
    def symbols(cls, sym: Any, m: int, n: int) -> _Parameters:
        vectors = [sym.sym(name, n) for name in cls._fields[1:-1]]
        return cls(sym.sym("q", m, n), *vectors, sym.sym("w", 2))

    def vector(self) -> Any:
        return ca.vertcat(ca.vec(self.q), *self[1:])


class _Variables(NamedTuple):
    h: Any  # intervals, (I,)
    acc: Any  # interior knot accelerations 1..K-2 / acceleration_limit, (K-2, N)
    free: Any  # virtual and free knot positions / p_scale, (K-M, N)
    eps: Any  # jerk epigraph per joint, (N,) or empty
    u: Any  # jerk fraction per interval and joint (IPOPT), (I, N) or empty


def build_model(
    key: StructureKey,
    continuous_peaks: bool = False,
    *,
    scalar: bool | None = None,
    regularise: bool = False,
    regularisation: float = FREE_KNOT_REGULARISATION,
) -> SymbolicNlp:
    """The symbolic NLP of one structure.

    ``continuous_peaks``: the velocity rows as continuous functions of the
    variables (:func:`_continuous_velocity_rows`, for the interior point's
    merit line search), instead of one row per interval that jumps where an
    acceleration zero leaves the interval through its end.

    Scalar expressions (SX) for small problems, where CasADi evaluates
    them fastest; matrix expressions (MX) for large ones, so that the graph
    and its build time grow with N only, not with M; ``scalar`` overrides
    the choice by the backend. ``regularise`` (free knots only) adds
    :func:`_spacing_term` to the objective, ``regularisation`` times the time
    weight.
    """
    if scalar is None:
        scalar = key.backend is Backend.SQP_QPOASES
    sym = ca.SX if scalar else ca.MX
    m, n = key.n_waypoints, key.n_joints
    # IPOPT: each interval's jerk as a fraction u of its bound (one equality
    # row and a variable bounded by +-1, instead of two inequality rows with
    # a slack each: a KKT system a quarter smaller; docs/solver.md).
    var = _Variables(
        sym.sym("h", key.n_intervals),
        sym.sym("a", key.n_knots - 2, n),
        sym.sym("pf", key.n_free_positions, n),
        sym.sym("s", n) if key.uses_epigraph else sym(0, 1),
        sym.sym("u", key.n_intervals, n) if uses_jerk_fraction(key) else sym(0, 1),
    )
    par = _Parameters.symbols(sym, m, n)
    picks = _knot_picks(key)
    equalities, velocity_rows, upper_rows, position_rows = [], [], [], []
    for j in range(n):
        eqs, velocity, uppers, positions = _joint_rows(key, j, var, par, picks, continuous_peaks)
        equalities += eqs
        velocity_rows.append(velocity)
        upper_rows += uppers
        position_rows += positions
    eq = ca.vertcat(*equalities)
    box = ca.vertcat(*velocity_rows)
    upper = ca.vertcat(*upper_rows) if upper_rows else sym(0, 1)
    x = ca.vertcat(var.h, ca.vec(var.acc), ca.vec(var.free), var.eps, ca.vec(var.u))
    f = par.w[0] * ca.sum1(var.h) + (
        par.w[1] * ca.dot(par.j_ref, var.eps) if key.uses_epigraph else 0
    )
    if regularise and key.free_knots > 0:
        f += regularisation * par.w[0] * _spacing_term(key, var.h)
    # The position rows (key.has_position_limits) come last; their bounds are
    # the task's (tjd.core.solvers.simultaneous), not :func:`row_bounds`.
    g = ca.vertcat(eq, box, upper, *position_rows)
    return SymbolicNlp(x, par.vector(), f, g, RowCounts(eq.shape[0], box.shape[0], upper.shape[0]))


def _spacing_term(key: StructureKey, h: Any) -> Any:
    """Sum over the free knots of (h_before - h_after)^2 / (h_before + h_after) [s].

    A free knot inside a stretch of constant jerk (or of rest, or of
    cruise at the velocity limit) can slide along the same cubic without
    changing the motion: the optimum is not isolated there, and IPOPT's
    end game stalls (N = 7, M = 30 and 50, three seeds each: 3 of 6 runs
    unconverged after 1,500 iterations; docs/solver.md). This small term
    picks the most even spacing among such equal motions; it is zero for
    equal neighbours and has the units of the duration.
    """
    free = [i for i, kind in enumerate(key.layout.kinds) if kind is KnotKind.FREE]
    before, after = h[[i - 1 for i in free]], h[free]
    return ca.sum1((before - after) ** 2 / (before + after))


def _knot_picks(key: StructureKey) -> tuple[Any, Any]:
    """Every knot's position, in layout order, as a selection of waypoints and free positions."""
    layout, m = key.layout, key.n_waypoints
    pick_q = ca.DM(
        ca.Sparsity.triplet(key.n_knots, m, list(layout.waypoint_knots), list(range(m))), 1.0
    )
    free_knots = layout.free_position_knots
    pick_f = ca.DM(
        ca.Sparsity.triplet(
            key.n_knots, len(free_knots), list(free_knots), list(range(len(free_knots)))
        ),
        1.0,
    )
    return pick_q, pick_f


def _joint_rows(
    key: StructureKey,
    j: int,
    var: _Variables,
    par: _Parameters,
    picks: tuple[Any, Any],
    continuous_peaks: bool = False,
) -> tuple[list[Any], Any, list[Any], list[Any]]:
    """Joint ``j``'s rows: (equalities, velocity peaks, upper-bounded jerk rows, position rows)."""
    m, h, q, free = key.n_waypoints, var.h, par.q, var.free
    v_lim, a_lim = par.velocity_limit[j], par.acceleration_limit[j]
    a = ca.vertcat(par.start_acceleration[j], var.acc[:, j] * a_lim, par.end_acceleration[j])
    if key.free_knots == 0:  # the paper's layout, written out (as before free knots existed)
        pos = ca.vertcat(q[0, j], free[0, j], q[1 : m - 1, j], free[1, j], q[m - 1, j])
    else:
        pos = ca.mtimes(picks[0], q[:, j]) + ca.mtimes(picks[1], free[:, j])
    pos = pos * par.p_scale[j]
    slope = (pos[1:] - pos[:-1]) / h
    continuity = (h[:-1] * a[:-2] + 2 * (h[:-1] + h[1:]) * a[1:-1] + h[1:] * a[2:]) - 6 * (
        slope[1:] - slope[:-1]
    )
    v = slope - h * (a[:-1] / 3 + a[1:] / 6)  # at the start of each interval
    v_end = slope[-1] + h[-1] * (a[-1] / 3 + a[-2] / 6)
    equalities = [
        continuity / v_lim,
        (v[0] - par.start_velocity[j]) / v_lim,
        (v_end - par.end_velocity[j]) / v_lim,
    ]
    a0, a1 = a[:-1], a[1:]
    crossing = a0 * a1 < 0
    rise = ca.if_else(crossing, a1 - a0, 1)  # never zero where it is used
    if continuous_peaks:
        velocity = _continuous_velocity_rows(v, h, a0, a1, crossing, rise) / v_lim
    else:
        velocity = ca.if_else(crossing, v - a0 * a0 * h / (2 * rise), v) / v_lim
    step = a1 - a0
    bound = var.eps[j] * par.j_ref[j] if key.uses_epigraph else par.jerk_limit[j]
    upper: list[Any] = []
    if uses_jerk_fraction(key):
        equalities.append((step - var.u[:, j] * bound * h) / a_lim)
    elif key.uses_epigraph or key.has_jerk_limit:
        upper = [step - bound * h, -step - bound * h]
    position = (
        [_position_rows(pos[:-1], v, a0, step / h, h) / par.p_scale[j]]
        if key.has_position_limits
        else []
    )
    return equalities, velocity, upper, position


#: The least discriminant in the position rows' square root [(unit/s^2)^2]:
#: keeps its derivatives finite where the roots are complex.
_TINY_DISCRIMINANT = 1e-30


def _position_rows(p0: Any, v0: Any, a0: Any, jerk: Any, h: Any) -> Any:
    """Per interval two positions whose extremes, with the knots', are the cubic's.

    The cubic p(tau) = p0 + v0 tau + a0 tau^2 / 2 + jerk tau^3 / 6 has its
    interior extrema at the real roots of its velocity v0 + a0 tau + jerk
    tau^2 / 2 inside (0, h): each row is p at one root (the numerically
    stable quadratic formula) clipped into [0, h], or at the quadratic's
    vertex where there is no real root (the cubic is monotone then: any
    point lies between the ends, which the knots' bounds cover). With
    jerk = 0 the second root is at infinity: p0. CasADi evaluates both
    branches of an if_else, so every branch stays finite: the square root
    of a floored discriminant, divisions by a jerk replaced by 1 where zero.
    Returns shape (2 I,): the first roots' rows, then the second's.
    """
    disc = a0 * a0 - 2 * jerk * v0
    root = ca.sqrt(ca.fmax(disc, _TINY_DISCRIMINANT))
    q = -0.5 * (a0 + ca.if_else(a0 >= 0, root, -root))  # |q| >= root / 2 > 0
    has_jerk = jerk != 0
    jerk_safe = ca.if_else(has_jerk, jerk, 1)
    real = disc > 0
    vertex = -a0 / jerk_safe
    rows = []
    for tau in (v0 / q, ca.if_else(has_jerk, 2 * q / jerk_safe, 0)):
        t = ca.fmin(ca.fmax(ca.if_else(real, tau, vertex), 0), h)
        rows.append(p0 + t * (v0 + t * (a0 / 2 + t * jerk / 6)))
    return ca.vertcat(*rows)


def _continuous_velocity_rows(v: Any, h: Any, a0: Any, a1: Any, crossing: Any, rise: Any) -> Any:
    """Every interior knot's velocity, and per interval a value between its extremes.

    Where the acceleration changes sign inside the interval, that value is
    the velocity's extremum; elsewhere the mean of its end velocities
    weighted by the other end's acceleration, (a1 v0 + a0 v1) / (a0 + a1),
    which meets the extremum's value where the zero leaves the interval
    (v0 at a0 = 0, v1 at a1 = 0), so every row is continuous; the knot rows
    bound it. The feasible set is the same as the one-row form's.
    """
    v1 = v + h * (a0 + a1) / 2
    total = a0 + a1
    same_sign = ca.if_else(total != 0, (a1 * v + a0 * v1) / ca.if_else(total != 0, total, 1), v)
    return ca.vertcat(v[1:], ca.if_else(crossing, v - a0 * a0 * h / (2 * rise), same_sign))


def uses_jerk_fraction(key: StructureKey) -> bool:
    """Whether the model carries the jerk-fraction variables u (interior points, a jerk bound)."""
    return key.backend is not Backend.SQP_QPOASES and (key.uses_epigraph or key.has_jerk_limit)


def row_bounds(
    n_equalities: int, n_box_rows: int, n_upper_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """(lbg, ubg) of :func:`build_model`'s rows, each shape (rows,), read-only: equalities
    = 0, velocity rows in [-1, 1], upper rows <= 0. They depend on the structure only."""
    zeros = np.zeros(n_equalities)
    lbg = np.concatenate([zeros, -np.ones(n_box_rows), np.full(n_upper_rows, -np.inf)])
    ubg = np.concatenate([zeros, np.ones(n_box_rows), np.zeros(n_upper_rows)])
    lbg.flags.writeable = ubg.flags.writeable = False
    return lbg, ubg
