"""Sequential quadratic programming for small problems (numpy around :mod:`.sqp_model`).

The method is CasADi sqpmethod's, the one this backend ran before: exact
Hessian of the Lagrangian, one QP per iteration, a backtracking line search
on the l1 exact-penalty merit (Armijo constant 1e-4, steps 1, 0.8, 0.64,
the last one taken when none passes), multipliers moved by the same step,
converged when the largest bound or row violation and the Lagrangian's
gradient are both below 1e-10. What is ours is the QP:

- the linearised equality rows are eliminated (:mod:`.sqp_model`), so
  qpOASES solves a dense QP a third the size, in about 15-40 us;
- qpOASES hot-starts each QP from the working set and factorisations of the
  one before, which is what makes an SQP iteration cheap, but CasADi keeps
  that state across solves: the same task, planned after another one, could
  take 194 iterations or 471 and end elsewhere. Every solve here gets a
  qpOASES of its own (about 70 us: a new CasADi Function, since a new
  buffer reuses the memory of the last one; a reset QP leaves the
  factorisations' history, and tasks whose SQP wanders amplify those ulps
  into 11 or 14 iterations), so a solve's iterates depend on its task only;
- a QP step of negative curvature, which qpOASES returns where the reduced
  Hessian is indefinite, is no descent direction of the merit: the Hessian
  is shifted until the step's curvature is positive (:func:`_convex_step`).
  Without it 24 of 108 seeded small tasks ran to the iteration limit;
- on request (:attr:`SqpOptions.first_step_proximal`), the first QP, an LP
  at the start, gets a proximal term (:func:`_proximal_first_step`).

One iteration is three calls (prepare, QP, finish) and a few numpy
operations: 50-70 us on the paper task, where sqpmethod took ~150 us. The
deadline is checked between iterations.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .outcome import LoopOutcome
from .sqp_model import TRIAL_STEPS, SqpModel
from .watch import silent_stdout

__all__ = ["SqpOptions", "solve_sqp_model"]

#: The least curvature of a step, relative to its squared length.
CURVATURE = 1e-8

#: :attr:`SqpOptions.first_step_proximal` where the planner asks for it (docs/solver.md,
#: "Session 12": of 0.1, 0.3, 0.5 and 1 the fewest iterations on the same-answers corpus).
FIRST_STEP_PROXIMAL = 0.3


@dataclass(frozen=True)
class SqpOptions:
    """The method's constants (CasADi sqpmethod's defaults unless noted)."""

    tol_primal: float = 1e-10  # as the backend had (sqpmethod's default: 1e-6)
    tol_dual: float = 1e-10
    max_iterations: int = 100
    min_step: float = 1e-10
    armijo: float = 1e-4
    #: Added to the first QP's Hessian diagonal (ours; 0: off): :func:`_proximal_first_step`.
    first_step_proximal: float = 0.0


def solve_sqp_model(
    model: SqpModel,
    inputs: dict[str, np.ndarray],
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    options: SqpOptions | None = None,
) -> LoopOutcome:
    """Minimise from ``inputs`` (CasADi nlpsol's x0, p, lbx, ubx, lbg, ubg) until
    converged, failed or ``deadline`` (a value of ``clock()``) is near.

    Not thread-safe per model: callers hold ``model.lock``.
    """
    opt = options or SqpOptions()
    it = model.iterate
    it.x[:], it.p[:] = inputs["x0"], inputs["p"]
    n_x = model.n_x
    it.lbz[:n_x], it.lbz[n_x:] = inputs["lbx"], inputs["lbg"]
    it.ubz[:n_x], it.ubz[n_x:] = inputs["ubx"], inputs["ubg"]
    it.lam_g[:], it.lam_x[:], it.sigma[:] = 0.0, 0.0, 0.0
    step_norm, step_s, last_tick = np.inf, 0.0, clock()

    def outcome(converged: bool, deadline_hit: bool, iterations: int, why: str) -> LoopOutcome:
        # (no recent iterates: SQP's are answers only once converged; the planner offers none)
        return LoopOutcome(it.x.copy(), converged, deadline_hit, iterations, why)

    with silent_stdout():  # qpOASES reports failed QPs on stdout whatever its print level
        model.renew_qp()  # a qpOASES of its own: see the module's docstring
        for iteration in range(opt.max_iterations + 1):
            model.prepare.trigger()
            primal, dual = model.prepare.res[0][0], model.prepare.res[1][0]
            if primal < opt.tol_primal and dual < opt.tol_dual:
                return outcome(True, False, iteration, "converged")
            if iteration == opt.max_iterations:
                break
            if iteration > 0 and step_norm <= opt.min_step:
                return outcome(False, False, iteration, "search direction too small")
            # Stop when the next iteration, as long as the last, would end past the deadline.
            if deadline is not None and clock() + step_s > deadline:
                return outcome(False, True, iteration, "deadline")
            if iteration == 0:
                _proximal_first_step(model, opt.first_step_proximal)
            if not _solve_qp(model) or not _convex_step(model):
                return outcome(False, False, iteration, "QP failed")
            model.finish.trigger()
            d, dlam_x, dlam_g, sigma, merit, slope, full_step = model.finish.res
            it.sigma[:] = sigma
            t = _step_length(model, float(merit[0]), float(slope[0]), full_step[0], opt.armijo)
            for lam, dlam in ((it.lam_x, dlam_x), (it.lam_g, dlam_g)):
                lam *= 1.0 - t
                lam += t * dlam
            it.x[:] += t * d
            step_norm = t * float(np.abs(d).max())
            now = clock()
            step_s, last_tick = now - last_tick, now
    return outcome(False, False, opt.max_iterations, "iteration limit")


def _step_length(
    model: SqpModel, merit: float, slope: float, full_step: float, armijo: float
) -> float:
    """The first trial step with sufficient decrease of the merit, else the last.

    ``full_step``: the merit at t = 1, which ``finish`` computed.
    """
    if full_step <= merit + armijo * slope:
        return 1.0
    step = model.trial.args[-1]
    for t in TRIAL_STEPS[1:]:
        step[0] = t
        model.trial.trigger()
        if model.trial.res[0][0] <= merit + t * armijo * slope:
            return t
    return TRIAL_STEPS[-1]


def _proximal_first_step(model: SqpModel, weight: float) -> None:
    """Add ``weight`` times the identity to the first QP's Hessian (in place).

    At the start no multiplier is known and the objective is linear, so the
    first QP is an LP: its step runs to a vertex of the linearised rows, far
    outside where they hold (on the paper task the largest row violation
    goes from 0 to 2-8), and two or three iterations go to coming back. A
    proximal term keeps that step near the start, as a trust region would.
    The variables are scaled to about 1 (intervals in [s], knot
    accelerations per limit, epigraphs per reference jerk), hence one weight
    for all. It also keeps the solve in the start's basin, which the far
    jump sometimes leaves for a better one: the planner asks for it only
    where one start stands for three (docs/solver.md, "Session 12").
    """
    if weight > 0.0:
        n_r = model.r_index.size
        model.prepare.res[2].reshape(n_r, n_r).flat[:: n_r + 1] += weight


def _solve_qp(model: SqpModel) -> bool:
    """Solve the QP that ``prepare`` set up; whether it succeeded.

    A failed hot start leaves qpOASES unable to solve anything (:func:`new_qp`):
    the QP is solved again, from a cold start, by a new qpOASES.
    """
    if model.qp.trigger() == 0:
        return True
    model.renew_qp()
    model.qp.trigger()
    # As CasADi sqpmethod: a QP that stopped short (e.g. at qpOASES's limit on
    # working-set changes) still gives a step; only a non-finite one ends the solve.
    return bool(np.all(np.isfinite(model.qp.res[0])))


def _convex_step(model: SqpModel, tries: int = 8) -> bool:
    """Make the QP's step one of positive curvature; whether that succeeded.

    qpOASES solves QPs with an indefinite reduced Hessian to a point where the
    Hessian is positive on its working set's null space; a step with negative
    curvature is then no descent direction of the merit, and the SQP wanders
    (seeded small tasks: 24 of 108 ran to the iteration limit). The Hessian
    is shifted by a multiple of the identity just enough to make the step's
    curvature positive, doubled until it is.
    """
    n_r = model.r_index.size
    hessian = model.prepare.res[2].reshape(n_r, n_r)  # the QP's input, in place
    shift = 0.0
    for _ in range(tries):
        dr = model.qp.res[0]
        length2 = float(dr @ dr)
        curvature = float(dr @ hessian @ dr)
        # (a step whose squared length underflows to zero is no step: nothing to shift)
        if curvature >= -CURVATURE * length2 or length2 == 0.0:
            return True
        added = max(2.0 * (CURVATURE * length2 - curvature) / length2, shift)
        hessian.flat[:: n_r + 1] += added
        shift += added
        if not _solve_qp(model):
            return False
    return False
