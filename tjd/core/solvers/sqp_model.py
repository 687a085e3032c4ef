"""The CasADi Functions of :mod:`.sqp`, built once per :class:`~.structure.StructureKey`.

Every SQP iteration linearises the simultaneous model (:mod:`.model`) at x.
Its equality rows (each joint's C2 continuity and boundary velocities) are
linear in the eliminated variables y, the interior knot accelerations and
the two virtual knots' positions, one square block per joint, so the
linearised rows ``J_E d = -E`` give ``d_y = Y d_r + y0`` for the other
variables r (intervals, epigraphs, free knots' positions). The QP left is
over d_r only, dense and small (the paper task: 8 variables and 57 rows
instead of 26 and 63 with the equalities): the inequality rows and the
bounds of the knot accelerations as rows, the bounds of r as bounds.

Two scalar-expression Functions do the rest of an iteration in one call each:
``prepare`` (derivatives, the elimination, the QP's data, the convergence
measures) and ``finish`` (the full step and multipliers back from the QP's
answer, and the l1 merit at the line search's three trial steps). Both are
called through zero-copy buffers (:class:`~.watch.Buffered`).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from .model import build_model
from .outcome import BuiltSizes
from .structure import StructureKey
from .watch import Buffered, silent_stdout

__all__ = ["TRIAL_STEPS", "Iterate", "SqpModel", "build_sqp", "new_qp"]

#: The line search's step lengths: CasADi sqpmethod's backtracking (beta 0.8,
#: at most three trials, the last one taken when none passes).
TRIAL_STEPS = (1.0, 0.8, 0.64)


class Iterate(NamedTuple):
    """The arrays an iteration works on in place (bound to the Functions' inputs)."""

    x: np.ndarray  # (n_x,)
    p: np.ndarray  # the task's parameters
    lam_g: np.ndarray  # (n_g,) row multipliers
    lam_x: np.ndarray  # (n_x,) bound multipliers
    lbz: np.ndarray  # (n_x + n_g,) bounds of x, then of the rows
    ubz: np.ndarray
    sigma: np.ndarray  # (1,) the merit's penalty


@dataclass
class SqpModel(BuiltSizes):
    """One structure's Functions, QP solver and sizes (``lock`` serialises solves).

    ``r_index`` shape (n_r,): the QP's variables as indices into x. The
    Functions are wired to each other's arrays: ``prepare`` reads
    ``iterate``, the QP reads ``prepare``'s results, ``finish`` both.
    """

    r_index: np.ndarray
    n_qp_rows: int  # the inequality rows and the bounds of the bounded eliminated variables
    iterate: Iterate
    prepare: Buffered  # iterate -> _prepare_outputs
    qp: Buffered  # qpOASES on the reduced QP (dense): (x, cost, lam_a, lam_x)
    finish: Buffered  # (x, p, dr, lam_r, lam_a, sigma, lbz, ubz, *carried) -> _finish_outputs
    trial: Buffered  # (x, p, d, sigma, lbz, ubz, t) -> the merit at x + t d
    lock: threading.Lock

    def renew_qp(self) -> None:
        """A new qpOASES (:func:`new_qp`) on the same arrays."""
        with silent_stdout():  # qpOASES's banner, printed when its memory is set up
            self.qp = self.qp.renewed(_qpoases(self.r_index.size, self.n_qp_rows))


def eliminated_variables(key: StructureKey) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, of which bounded, r) as indices into the simultaneous model's x.

    y per joint: its K-2 interior knot accelerations (bounded by +-1) and its
    two virtual knots' positions, as many as the joint's K equality rows; the
    positions are bounded too with position limits (the QP gets the bounded
    ones' bounds as rows).
    """
    n, k = key.n_joints, key.n_knots
    n_i, n_f = key.n_intervals, key.n_free_positions
    acc = n_i + np.arange((k - 2) * n)
    free = key.layout.free_position_knots
    virtual = [int(np.flatnonzero(free == v)[0]) for v in key.layout.virtual_knots]
    positions = np.array(
        [n_i + (k - 2) * n + j * n_f + v for j in range(n) for v in virtual], dtype=int
    )
    y = np.sort(np.concatenate([acc, positions]))
    r = np.setdiff1d(np.arange(key.n_variables), y)
    return y, (y if key.has_position_limits else acc), r


def build_sqp(key: StructureKey) -> SqpModel:
    """The Functions for ``key``'s structure (scalar expressions, one-row velocity peaks)."""
    x, p, f, g, row_counts = build_model(key)
    n_eq = row_counts.n_equalities
    n_x, n_g = x.shape[0], g.shape[0]
    y_index, bounded_index, r_index = eliminated_variables(key)
    lam_g, lam_x = ca.SX.sym("lam_g", n_g), ca.SX.sym("lam_x", n_x)
    lbz, ubz = ca.SX.sym("lbz", n_x + n_g), ca.SX.sym("ubz", n_x + n_g)
    lin = _Linearised((x, f, g), lam_g, n_eq, (y_index, r_index))
    bounded = bounded_index.tolist()
    prepare = ca.Function(
        "tjd_sqp_prepare",
        [x, p, lam_g, lam_x, lbz, ubz],
        _prepare_outputs(lin, lam_g, lam_x, lbz, ubz, bounded),
        {"cse": True},
    )
    dr, lam_r = ca.SX.sym("dr", r_index.size), ca.SX.sym("lam_r", r_index.size)
    n_rows = n_g - n_eq + bounded_index.size
    lam_a, sigma = ca.SX.sym("lam_a", n_rows), ca.SX.sym("sigma")
    carried = _Carried.symbols(lin)
    finish = ca.Function(
        "tjd_sqp_finish",
        [x, p, dr, lam_r, lam_a, sigma, lbz, ubz, *carried],
        _finish_outputs(lin, p, (dr, lam_r, lam_a, sigma), (lbz, ubz), carried, bounded),
        {"cse": True},
    )
    d, t = ca.SX.sym("d", n_x), ca.SX.sym("t")
    trial = ca.Function(
        "tjd_sqp_trial", [x, p, d, sigma, lbz, ubz, t], [_merit(lin, p, d, sigma, (lbz, ubz), t)]
    )
    iterate = Iterate(
        *(np.zeros(size) for size in (n_x, p.shape[0], n_g, n_x, n_x + n_g, n_x + n_g, 1))
    )
    prepared = Buffered(prepare, bind=iterate[:6])
    qp = new_qp(r_index.size, n_rows, prepared.res[2:9])
    it, q = iterate, qp.res  # q: x, cost, lam_a, lam_x
    wired = [it.x, it.p, q[0], q[3], q[2], it.sigma, it.lbz, it.ubz, *prepared.res[9:]]
    finished = Buffered(finish, bind=wired)
    step = np.zeros(1)
    at_step = Buffered(trial, bind=[it.x, it.p, finished.res[0], it.sigma, it.lbz, it.ubz, step])
    return SqpModel(
        key=key,
        n_x=n_x,
        n_g=n_g,
        rows=row_counts,
        r_index=r_index,
        n_qp_rows=n_rows,
        iterate=iterate,
        prepare=prepared,
        qp=qp,
        finish=finished,
        trial=at_step,
        lock=threading.Lock(),
    )


def new_qp(
    n_variables: int,
    n_rows: int,
    data: Sequence[np.ndarray],
) -> Buffered:
    """qpOASES for the dense QP of ``n_variables`` and ``n_rows``, with a memory of its own,
    reading ``data`` (H, g, A, lbx, ubx, lba, uba) and writing new arrays (x, cost, lam_a,
    lam_x); :meth:`SqpModel.renew_qp` binds a new one to the same arrays.

    A new Function, not a new buffer of the old one: a buffer reuses the
    memory the last one released, and a qpOASES memory whose hot start once
    failed fails every QP after it (solving one QP twice in a row is enough).
    """
    with silent_stdout():  # qpOASES's banner, printed when its memory is set up
        inputs = ("h", "g", "a", "lbx", "ubx", "lba", "uba")
        return Buffered(_qpoases(n_variables, n_rows), inputs=inputs, bind=data)


@lru_cache(maxsize=64)
def _dense_qp(n_variables: int, n_rows: int) -> dict[str, ca.Sparsity]:
    """The sparsity of a dense QP's Hessian and rows (immutable: shared)."""
    return {
        "h": ca.Sparsity.dense(n_variables, n_variables),
        "a": ca.Sparsity.dense(n_rows, n_variables),
    }


def _qpoases(n_variables: int, n_rows: int) -> ca.Function:
    """A new qpOASES Function for the dense QP of ``n_variables`` and ``n_rows``."""
    options = {"printLevel": "none", "error_on_fail": False}
    return ca.conic("tjd_sqp_qp", "qpoases", _dense_qp(n_variables, n_rows), options)


class _Linearised:
    """The model's derivatives at the symbolic x and the elimination of y."""

    def __init__(self, nlp: tuple[Any, Any, Any], lam_g: Any, n_eq: int, key_index: tuple) -> None:
        x, f, g = nlp
        y_index, r_index = key_index
        y, r = y_index.tolist(), r_index.tolist()
        self.x, self.f, self.g, self.n_eq, self.y, self.r = x, f, g, n_eq, y, r
        self.jac = ca.jacobian(g, x)
        self.grad_f = ca.gradient(f, x)
        self.hess = ca.hessian(f + ca.dot(lam_g, g), x)[0]
        jac_e = self.jac[:n_eq, :]
        self.jac_ey = jac_e[:, y]  # block diagonal by joint: CasADi solves it block by block
        solved = ca.solve(self.jac_ey, ca.horzcat(jac_e[:, r], g[:n_eq]))
        n_x, n_r = x.shape[0], len(r)
        z = ca.SX.zeros(n_x, n_r)
        z[r, :] = ca.SX.eye(n_r)
        z[y, :] = -solved[:, :n_r]
        z0 = ca.SX.zeros(n_x)
        z0[y] = -solved[:, n_r]
        self.z, self.z0 = z, z0  # d = Z d_r + z0 meets the linearised equalities


def _violation(z: Any, lbz: Any, ubz: Any) -> Any:
    return ca.fmax(0, ca.fmax(lbz - z, z - ubz))


class _Carried(NamedTuple):
    """What ``finish`` takes from ``prepare`` (its last outputs), not computed twice."""

    f: Any  # the objective at x
    l1_infeasibility: Any  # the sum of x's bound and row violations
    grad_f: Any  # (n_x,)
    z: Any  # (n_x, n_r): d = Z d_r + z0
    z0: Any  # (n_x,)
    hess_y: Any  # the Hessian's rows of y, (n_y, n_x), sparse
    jac_ey: Any  # the equality rows' Jacobian in y, (n_eq, n_y), sparse
    jac_iy: Any  # the inequality rows' Jacobian in y, (n_ineq, n_y), sparse

    @classmethod
    def expressions(cls, lin: _Linearised, l1_infeasibility: Any) -> _Carried:
        n_eq, y = lin.n_eq, lin.y
        return cls(
            lin.f,
            l1_infeasibility,
            lin.grad_f,
            ca.densify(lin.z),
            ca.densify(lin.z0),
            lin.hess[y, :],
            lin.jac_ey,
            lin.jac[n_eq:, y],
        )

    @classmethod
    def symbols(cls, lin: _Linearised) -> _Carried:
        """Symbols of the same shapes and sparsity as :meth:`expressions`."""
        values = cls.expressions(lin, ca.SX.sym("l1"))
        return cls(
            *(
                ca.SX.sym(name, value.sparsity())
                for name, value in zip(cls._fields, values, strict=True)
            )
        )


def _prepare_outputs(
    lin: _Linearised, lam_g: Any, lam_x: Any, lbz: Any, ubz: Any, bounded: list[int]
) -> list[Any]:
    """[max violation, |grad L|_inf, H_r, g_r, A, lbr, ubr, lba, uba, *_Carried].

    The QP: min 1/2 d_r' H_r d_r + g_r' d_r, lbr <= d_r <= ubr, lba <= A d_r <= uba.
    """
    x, g, n_eq, r = lin.x, lin.g, lin.n_eq, lin.r
    z = ca.vertcat(x, g)
    violation = _violation(z, lbz, ubz)
    grad_l = lin.grad_f + ca.mtimes(lin.jac.T, lam_g) + lam_x
    zt, z0 = lin.z, lin.z0
    jac_i = lin.jac[n_eq:, :]
    h_r = ca.mtimes([zt.T, lin.hess, zt])
    g_r = ca.mtimes(zt.T, lin.grad_f + ca.mtimes(lin.hess, z0))
    a = ca.vertcat(ca.mtimes(jac_i, zt), zt[bounded, :])
    offset = ca.vertcat(ca.mtimes(jac_i, z0), z0[bounded])
    lower, upper = lbz - z, ubz - z  # the step's bounds, rows after x's
    n_x = x.shape[0]
    rows = list(range(n_x + n_eq, z.shape[0])) + bounded
    return [
        ca.mmax(violation),
        ca.norm_inf(grad_l),
        ca.densify(h_r),
        ca.densify(g_r),
        ca.densify(a),
        lower[r],
        upper[r],
        lower[rows] - offset,
        upper[rows] - offset,
        *_Carried.expressions(lin, ca.sum1(violation)),
    ]


def _finish_outputs(
    lin: _Linearised,
    p: Any,
    qp: tuple[Any, Any, Any, Any],
    bounds: tuple[Any, Any],
    carried: _Carried,
    bounded: list[int],
) -> list[Any]:
    """[d, lam_x, lam_g, sigma, l1 merit at x, Armijo slope, l1 merit at x + d].

    The QP's multipliers give those of x's bounds (r's bounds, the knot
    accelerations' rows); the equality rows' follow from stationarity in y:
    (H d + grad f)_y + J_y' lam + lam_x,y = 0. ``sigma`` is the merit's
    penalty, raised to 1.01 |lam|_inf as CasADi sqpmethod does.
    """
    dr, lam_r, lam_a, sigma = qp
    x, g, n_eq, y, r = lin.x, lin.g, lin.n_eq, lin.y, lin.r
    n_x, n_g = x.shape[0], g.shape[0]
    d = ca.mtimes(carried.z, dr) + carried.z0
    n_ineq = n_g - n_eq
    lam_x = ca.SX.zeros(n_x)
    lam_x[r] = lam_r
    lam_x[bounded] = lam_a[n_ineq:]
    lam_i = lam_a[:n_ineq]
    stationary_y = (
        ca.mtimes(carried.hess_y, d)
        + carried.grad_f[y]
        + ca.mtimes(carried.jac_iy.T, lam_i)
        + lam_x[y]
    )
    lam_e = -ca.solve(carried.jac_ey.T, stationary_y)
    lam_g = ca.vertcat(lam_e, lam_i)
    sigma_new = ca.fmax(sigma, 1.01 * ca.norm_inf(ca.vertcat(lam_x, lam_g)))
    merit = carried.f + sigma_new * carried.l1_infeasibility
    slope = ca.dot(d, carried.grad_f) - sigma_new * carried.l1_infeasibility
    return [d, lam_x, lam_g, sigma_new, merit, slope, _merit(lin, p, d, sigma_new, bounds, 1.0)]


def _merit(lin: _Linearised, p: Any, d: Any, sigma: Any, bounds: tuple[Any, Any], t: Any) -> Any:
    """The l1 merit f + sigma * (sum of violations) at x + t d."""
    x_t = lin.x + t * d
    f_t, g_t = ca.Function("fg", [lin.x, p], [lin.f, lin.g])(x_t, p)
    return f_t + sigma * ca.sum1(_violation(ca.vertcat(x_t, g_t), *bounds))
