"""The derivatives and the sparse KKT solve of the simultaneous model, for
:mod:`.interior`: CasADi Functions built once per :class:`~.structure.StructureKey`.

The interior point's Newton system, with the slacks of the inequality rows
eliminated, is

    [ H + diag(sigma)   J^T       ] [dx]   [-r_x]
    [ J                -diag(d)   ] [dy] = [-r_c]

(H the Hessian of the Lagrangian f + y^T g, J the constraint Jacobian,
sigma the bound terms plus the primal regularisation, d the inverse slack
terms on inequality rows and the dual regularisation on equality rows). One
CasADi Function evaluates its non-zeros, the objective, its gradient, the
Lagrangian's gradient and the constraints in one call (matrix expressions:
about 2.6 ms at N = 7, M = 200); a second factors and solves it with
CasADi's sparse ``ldl`` (a fill-reducing ordering and the symbolic analysis
once, from the sparsity; about 1.6 ms for 8,657 unknowns, where MUMPS
through the same interface takes about 30 ms: docs/solver.md).

Both are called through CasADi's zero-copy buffers on preallocated numpy
arrays: an ordinary call converts every numpy argument element by element
and builds a DM for every result (13 ms instead of 2.6 ms for the first
Function at that size).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import build_model
from .outcome import BuiltSizes
from .structure import StructureKey
from .watch import Buffered

__all__ = ["KktModel", "build_kkt"]


@dataclass
class KktModel(BuiltSizes):
    """One structure's Functions and row counts (``lock`` serialises solves)."""

    values: Buffered  # (x, p) -> (f, g)
    newton: Buffered  # (x, p, y, sigma, d) -> (K nz, f, grad f, grad L, g)
    linear_solve: Buffered  # (K nz, rhs) -> (solution,)
    diagonal: np.ndarray  # index of each diagonal entry (x, then rows) among K's non-zeros
    sparsity: ca.Sparsity  # K's
    linsol: ca.Linsol  # the same LDL as an object: it also counts negative pivots
    lock: threading.Lock

    def negative_eigenvalues(self, k: np.ndarray) -> int | None:
        """K's number of negative eigenvalues (None: the factorisation failed).

        Slow (the non-zeros become a DM element by element; from a list of
        floats, the same values, in less than half the time of the array's:
        N = 7, M = 200, with the factorisation, 4.5 ms against 10.7), so
        :mod:`.interior` asks only when the cheap curvature test fails.
        """
        matrix = ca.DM(self.sparsity, k.tolist())
        try:
            self.linsol.nfact(matrix)
            return int(self.linsol.neig(matrix))
        except RuntimeError:
            return None

    def evaluate(self, x: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        """The objective and the constraint rows at ``x``."""
        f, g = self.values(x, p)
        return float(f[0]), g

    def linearise(
        self, x: np.ndarray, p: np.ndarray, y: np.ndarray, sigma: np.ndarray, d: np.ndarray
    ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
        """(K's non-zeros, f, grad f, grad of the Lagrangian, g) at ``x`` with multipliers ``y``."""
        k, f, grad_f, grad_l, g = self.newton(x, p, y, sigma, d)
        return k, float(f[0]), grad_f, grad_l, g

    def shifted(self, k: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """K's non-zeros ``k`` plus ``diag(shift)`` (shape (n_x + n_g,))."""
        out = k.copy()
        out[self.diagonal] += shift
        return out

    def solve(self, k: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve ``K z = rhs`` (shape (n_x + n_g,)) for K's non-zeros ``k``."""
        return self.linear_solve(k, rhs)[0]


def build_kkt(key: StructureKey) -> KktModel:
    """The Functions for ``key``'s structure (matrix expressions, jerk-fraction
    variables, continuous velocity rows)."""
    x, p, f, g, row_counts = build_model(key, continuous_peaks=True)
    n_x, n_g = x.shape[0], g.shape[0]
    y = ca.MX.sym("y", n_g)
    sigma = ca.MX.sym("sigma", n_x)
    d = ca.MX.sym("d", n_g)
    hessian = ca.hessian(f + ca.dot(y, g), x)[0]
    jac = ca.jacobian(g, x)
    k = ca.blockcat([[hessian + ca.diag(sigma), jac.T], [jac, -ca.diag(d)]])
    grad_f = ca.gradient(f, x)
    newton = ca.Function(
        "tjd_kkt", [x, p, y, sigma, d], [k, f, grad_f, grad_f + ca.mtimes(jac.T, y), g]
    )
    k_sym = ca.MX.sym("k", k.sparsity())
    rhs = ca.MX.sym("rhs", n_x + n_g)
    linear_solve = ca.Function("tjd_ldl", [k_sym, rhs], [ca.solve(k_sym, rhs, "ldl")])
    rows, cols = (np.asarray(v) for v in k.sparsity().get_triplet())
    on_diagonal = np.flatnonzero(rows == cols)
    diagonal = on_diagonal[np.argsort(rows[on_diagonal])]
    assert diagonal.size == n_x + n_g  # sigma and d put every diagonal entry in the pattern
    linsol = ca.Linsol("tjd_ldl_inertia", "ldl", k.sparsity())
    linsol.sfact(ca.DM(k.sparsity(), 1.0))
    return KktModel(
        key=key,
        n_x=n_x,
        n_g=n_g,
        rows=row_counts,
        values=Buffered(ca.Function("tjd_fg", [x, p], [f, g])),
        newton=Buffered(newton, shared_first=True),
        linear_solve=Buffered(linear_solve),
        diagonal=diagonal,
        sparsity=k.sparsity(),
        linsol=linsol,
        lock=threading.Lock(),
    )
