"""A primal-dual interior-point method for the simultaneous model (numpy around
CasADi's derivatives and sparse LDL, :mod:`.kkt`).

The problem ``min f(x)`` s.t. ``g_E(x) = b_E``, ``l_I <= g_I(x) <= u_I``,
``l_x <= x <= u_x`` becomes, with slacks ``s = g_I(x)``, a sequence of
barrier problems solved by Newton's method on the primal-dual equations
(the scheme of IPOPT, Waechter & Biegler 2006, without its filter and
restoration phase):

- the barrier parameter mu falls monotonically (Fiacco-McCormick) once the
  barrier problem's error is below ``kappa_eps * mu``;
- each step solves the slack-eliminated KKT system, one sparse LDL
  factorisation, with the primal regularisation raised until the inertia is
  right (n_x positive and n_g negative pivots: the step is a descent
  direction of the barrier problem in the constraints' null space);
- fraction-to-the-boundary step lengths, separate for primal and bound
  multipliers;
- a backtracking line search on the l1 exact-penalty merit function, with
  one second-order correction (against the Maratos effect) before the first
  backtrack.

Every operation is deterministic, and the deadline is checked between
iterations: an iteration (2-6 ms at N = 7, M = 200) is the longest time the
solver runs past its last check. The caller makes the iterates feasible in
closed form (rest-to-rest tasks), so a run cut short still has answers.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .interior_steps import Direction, Filter, Linearisation, Nlp, State, dot, filter_search
from .kkt import KktModel
from .outcome import LoopOutcome

__all__ = ["InteriorOptions", "solve_interior"]

#: On the equality rows' diagonal: the LDL (no pivoting) needs a quasi-definite K.
DUAL_REGULARISATION = 1e-9
#: The least curvature of a step, relative to its squared length, taken as the right inertia.
CURVATURE = 1e-10


@dataclass(frozen=True)
class InteriorOptions:
    """The method's constants (IPOPT's defaults unless noted)."""

    tol: float = 1e-10  # on the scaled KKT error, as the IPOPT backend's tol
    max_iterations: int = 300
    mu_init: float = 1e-2  # a warm start: docs/solver.md
    kappa_eps: float = 10.0
    kappa_mu: float = 0.2
    theta_mu: float = 1.5
    tau_min: float = 0.99
    bound_push: float = 1e-2
    armijo: float = 1e-4
    recent: int = 2  # iterates kept for a run cut short (each offered costs a scaling)


def solve_interior(
    model: KktModel,
    inputs: dict[str, np.ndarray],
    *,
    deadline: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    options: InteriorOptions | None = None,
) -> LoopOutcome:
    """Minimise from ``inputs`` (CasADi nlpsol's x0, p, lbx, ubx, lbg, ubg) until
    converged, failed or ``deadline`` (a value of ``clock()``) is near."""
    opt = options or InteriorOptions()
    prob = Nlp(model, inputs)
    last_tick = clock()
    state = _initial_state(prob, inputs["x0"], opt)
    mu, reg_last = opt.mu_init, 0.0
    lin = _linearise(prob, state)
    flt = Filter.starting(float(np.sum(np.abs(lin.c))))
    recent: deque[np.ndarray] = deque(maxlen=opt.recent)
    now = clock()
    step_s, last_tick = now - last_tick, now  # the set-up: an iteration's cost, roughly

    def result(converged: bool, deadline_hit: bool, iterations: int, why: str) -> LoopOutcome:
        return LoopOutcome(state.x, converged, deadline_hit, iterations, why, list(recent))

    for iteration in range(opt.max_iterations):
        if iteration > 0:
            lin = _linearise(prob, state)
        error = _errors(prob, state, lin)
        while error(mu) <= opt.kappa_eps * mu and mu > opt.tol / 10:
            mu = max(opt.tol / 10, min(opt.kappa_mu * mu, mu**opt.theta_mu))
            flt.entries.clear()  # a new barrier problem
        if error(0.0) <= opt.tol:
            return result(True, False, iteration, "converged")
        # Stop when the next iteration, as long as the last, would end past the deadline.
        if deadline is not None and clock() + step_s > deadline:
            return result(False, True, iteration, "deadline")
        step = _newton_step(prob, state, lin, mu, reg_last)
        if step is None:
            return result(False, False, iteration, "no step with the right inertia")
        direction, reg_last = step
        tau = max(opt.tau_min, 1.0 - mu)  # fraction to the boundary
        accepted = filter_search(prob, state, lin, direction, mu, flt, opt.armijo, tau)
        if accepted is None:
            return result(False, False, iteration, "line search failed")
        state = accepted
        recent.append(state.x)
        now = clock()
        step_s, last_tick = now - last_tick, now
    return result(False, False, opt.max_iterations, "iteration limit")


def _initial_state(prob: Nlp, x0: np.ndarray, opt: InteriorOptions) -> State:
    """x0 pushed inside its bounds, slacks from g, z centred at mu_init, y least squares."""
    model, n_x, b = prob.model, prob.n_x, prob.bounds
    x = b.pushed(np.concatenate([x0, np.zeros(prob.n_ineq)]), opt.bound_push)[:n_x]
    _, g = model.evaluate(x, prob.p)
    w = b.pushed(np.concatenate([x, g[prob.ineq]]), opt.bound_push)
    gl, gu = b.gaps(w)
    zl, zu = opt.mu_init / gl, opt.mu_init / gu
    # Least-squares multipliers: [[I, J^T], [J, -D]] [w; y] = [-a; 0; -b], with D
    # 1 on inequality rows (their slacks' dual rows) and the regularisation on equalities.
    d = np.full(prob.n_g, DUAL_REGULARISATION)
    d[prob.ineq] = 1.0
    k, _, _, dual_x, _ = model.linearise(x, prob.p, np.zeros(prob.n_g), np.ones(n_x), d)
    z_net = b.net(zl, zu)
    rhs = np.zeros(n_x + prob.n_g)
    rhs[:n_x] = z_net[:n_x] - dual_x
    rhs[prob.ineq_k] = z_net[n_x:]
    y = model.solve(k, rhs)[n_x:]
    if not np.all(np.isfinite(y)) or np.max(np.abs(y), initial=0.0) > 1e3:
        y = np.zeros(prob.n_g)
    return State(x, w[n_x:], y, zl, zu)


def _linearise(prob: Nlp, state: State) -> Linearisation:
    """Derivatives and the KKT matrix (without regularisation) at ``state``."""
    b = prob.bounds
    gl, gu = b.gaps(np.concatenate([state.x, state.s]))
    sigma = np.zeros(b.size)
    sigma[b.il] = state.zl / gl
    sigma[b.iu] += state.zu / gu
    sigma_s = sigma[prob.n_x :]
    d = np.full(prob.n_g, DUAL_REGULARISATION)
    d[prob.ineq] = 1.0 / sigma_s
    k, f, grad_f, dual_x, g = prob.model.linearise(state.x, prob.p, state.y, sigma[: prob.n_x], d)
    return Linearisation(k, f, grad_f, dual_x, prob.residual(g, state.s), gl, gu, sigma_s)


def _errors(prob: Nlp, state: State, lin: Linearisation) -> Callable[[float], float]:
    """The scaled KKT error of the barrier problem, as a function of mu (IPOPT's E_mu)."""
    dual = np.concatenate([lin.dual_x, -state.y[prob.ineq]]) - prob.bounds.net(state.zl, state.zu)
    comp_l, comp_u = lin.gl * state.zl, lin.gu * state.zu
    n_z = max(comp_l.size + comp_u.size, 1)
    z_sum = float(np.sum(state.zl) + np.sum(state.zu))
    s_d = max(100.0, (float(np.sum(np.abs(state.y))) + z_sum) / (prob.n_g + n_z)) / 100.0
    s_c = max(100.0, z_sum / n_z) / 100.0
    primal_dual = max(float(np.max(np.abs(dual))) / s_d, float(np.max(np.abs(lin.c), initial=0.0)))
    c_lo = min(np.min(comp_l, initial=np.inf), np.min(comp_u, initial=np.inf))
    c_hi = max(np.max(comp_l, initial=-np.inf), np.max(comp_u, initial=-np.inf))

    def error(mu: float) -> float:
        complementarity = max(abs(c_hi - mu), abs(c_lo - mu)) if n_z > 0 else 0.0
        return max(primal_dual, complementarity / s_c)

    return error


def _newton_step(
    prob: Nlp, state: State, lin: Linearisation, mu: float, reg_last: float
) -> tuple[Direction, float] | None:
    """The Newton direction, with the inertia corrected; (direction, regularisation used)."""
    n_x = prob.n_x
    r_w = np.concatenate([lin.dual_x, -state.y[prob.ineq]]) - prob.bounds.net(
        mu / lin.gl, mu / lin.gu
    )
    r_x, r_s = r_w[:n_x], r_w[n_x:]
    reg = 0.0
    for _ in range(40):
        sigma_s = lin.sigma_s + reg
        if reg == 0.0:
            k = lin.k
        else:
            shift = np.zeros(n_x + prob.n_g)
            shift[:n_x] = reg
            # the rows' diagonal is -d, d = 1 / sigma_s on inequality rows
            shift[prob.ineq_k] = 1.0 / lin.sigma_s - 1.0 / sigma_s
            k = prob.model.shifted(lin.k, shift)
        rhs = np.concatenate([-r_x, -lin.c])
        rhs[prob.ineq_k] -= r_s / sigma_s
        direction = _solved(prob, state, lin, k, rhs, r_x, r_s, sigma_s, mu)
        # The step must have positive curvature in the regularised barrier
        # Hessian (cheap), or else K the right inertia (n_g negative
        # eigenvalues: a factorisation more); otherwise regularise more.
        dw = direction.dw
        if np.all(np.isfinite(dw)) and (
            direction.curvature >= CURVATURE * dot(dw, dw)
            or prob.model.negative_eigenvalues(k) == prob.n_g
        ):
            break
        reg = (max(1e-20, reg_last / 3.0) if reg_last > 0 else 1e-4) if reg == 0.0 else reg * 8.0
        if reg > 1e40:
            return None
    else:
        return None
    return direction, (reg if reg > 0 else reg_last)


def _solved(
    prob: Nlp,
    state: State,
    lin: Linearisation,
    k: np.ndarray,
    rhs: np.ndarray,
    r_x: np.ndarray,
    r_s: np.ndarray,
    sigma_s: np.ndarray,
    mu: float,
) -> Direction:
    """The full direction from one solve with K's non-zeros ``k``."""
    n_x, b = prob.n_x, prob.bounds
    sol = prob.model.solve(k, rhs)
    dx, dy = sol[:n_x], sol[n_x:]
    ds = (dy[prob.ineq] - r_s) / sigma_s
    dw = np.concatenate([dx, ds])
    dzl = mu / lin.gl - state.zl - state.zl / lin.gl * dw[b.il]
    dzu = mu / lin.gu - state.zu + state.zu / lin.gu * dw[b.iu]
    j_dx = rhs[n_x:] + DUAL_REGULARISATION * dy  # J dx, from the rows' equations
    j_dx[prob.ineq] = -lin.c[prob.ineq] + ds
    curvature = dot(ds, dy[prob.ineq] - r_s) - dot(dx, r_x) - dot(j_dx, dy)
    return Direction(dw, dy, dzl, dzu, r_x, r_s, sigma_s, curvature, k)
