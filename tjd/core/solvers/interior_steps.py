"""The iterates, the filter line search and the step lengths of :mod:`.interior`
(pure numpy around :class:`~.kkt.KktModel`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kkt import KktModel

__all__ = ["Bounds", "Direction", "Filter", "Linearisation", "Nlp", "State", "filter_search"]

#: IPOPT's filter constants (gamma_theta, gamma_phi, s_phi, s_theta, delta).
GAMMA_THETA, GAMMA_PHI, S_PHI, S_THETA, DELTA = 1e-5, 1e-8, 2.3, 1.1, 1.0
#: The largest constraint violation a step may reach, relative to the start's
#: (at least 1). IPOPT: 1e4, with a restoration phase to recover from steps
#: that go that far; without one, 10 (seeded tasks from moving starts: 4 of 51
#: stalled with 1e4 or 1e2, none with 10; docs/solver.md).
THETA_MAX = 10.0
#: IPOPT's kappa_Sigma: a bound multiplier stays within this factor of mu / gap.
KAPPA_SIGMA = 1e10
#: Step lengths below this end the line search (the solve failed).
MIN_STEP = 1e-14
#: Halvings of the step length at most.
MAX_BACKTRACKS = 40


class Bounds:
    """Finite lower and upper bounds of a vector (masks; gaps are 1 where unbounded)."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray) -> None:
        self.lower, self.upper = lower, upper
        self.has_l, self.has_u = np.isfinite(lower), np.isfinite(upper)
        self.lower_0 = np.where(self.has_l, lower, 0.0)
        self.upper_0 = np.where(self.has_u, upper, 0.0)

    def gaps(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.where(self.has_l, v - self.lower_0, 1.0),
            np.where(self.has_u, self.upper_0 - v, 1.0),
        )

    def pushed(self, v: np.ndarray, push: float) -> np.ndarray:
        """``v`` moved strictly inside the bounds (IPOPT's bound_push and bound_frac)."""
        width = np.where(self.has_l & self.has_u, self.upper_0 - self.lower_0, np.inf)
        p_l = np.minimum(push * np.maximum(1.0, np.abs(self.lower_0)), push * width)
        p_u = np.minimum(push * np.maximum(1.0, np.abs(self.upper_0)), push * width)
        v = np.where(self.has_l, np.maximum(v, self.lower_0 + p_l), v)
        return np.where(self.has_u, np.minimum(v, self.upper_0 - p_u), v)


@dataclass
class State:
    """An iterate: primal w = (x, s), multipliers y of the rows and z of the bounds."""

    x: np.ndarray
    s: np.ndarray
    y: np.ndarray
    zl: np.ndarray  # of w's lower bounds (0 where unbounded)
    zu: np.ndarray


class Nlp:
    """The NLP's data for one solve: the model, parameters, bounds and row split."""

    def __init__(self, model: KktModel, inputs: dict[str, np.ndarray]) -> None:
        self.model, self.p = model, inputs["p"]
        lbg, ubg = inputs["lbg"], inputs["ubg"]
        self.eq = lbg == ubg
        self.ineq = np.flatnonzero(~self.eq)
        self.rhs_eq = np.where(self.eq, lbg, 0.0)
        self.n_x, self.n_g = model.n_x, model.n_g
        self.bounds = Bounds(
            np.concatenate([inputs["lbx"], lbg[self.ineq]]),
            np.concatenate([inputs["ubx"], ubg[self.ineq]]),
        )

    def residual(self, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Constraint violation c(x, s), shape (n_g,)."""
        c = g - self.rhs_eq
        c[self.ineq] -= s
        return c

    def barrier(self, f: float, w: np.ndarray, mu: float) -> float:
        """The barrier objective at ``w`` (inf outside the bounds)."""
        gl, gu = self.bounds.gaps(w)
        b = self.bounds
        if np.any(gl[b.has_l] <= 0.0) or np.any(gu[b.has_u] <= 0.0):
            return np.inf
        return f - mu * float(np.sum(np.log(gl[b.has_l])) + np.sum(np.log(gu[b.has_u])))


@dataclass
class Linearisation:
    """The linearisation at an iterate, and what the step and its line search need."""

    k: np.ndarray  # the KKT matrix's non-zeros
    f: float
    grad_f: np.ndarray
    dual_x: np.ndarray  # grad f + J^T y
    c: np.ndarray
    gl: np.ndarray
    gu: np.ndarray
    sigma_s: np.ndarray


@dataclass
class Direction:
    """A Newton step and what its line search and second-order correction need."""

    dw: np.ndarray  # (dx, ds)
    dy: np.ndarray
    dzl: np.ndarray
    dzu: np.ndarray
    r_x: np.ndarray  # the barrier problem's Lagrangian gradient, for the second-order correction
    r_s: np.ndarray
    sigma_s: np.ndarray  # regularised
    curvature: float  # dw^T (W + Sigma) dw
    k: np.ndarray  # the regularised KKT matrix's non-zeros


def max_step(v: np.ndarray, dv: np.ndarray, has: np.ndarray, tau: float) -> float:
    """The largest alpha in (0, 1] with v + alpha dv >= (1 - tau) v where ``has`` (v > 0)."""
    shrinking = has & (dv < 0.0)
    if not np.any(shrinking):
        return 1.0
    return float(min(1.0, np.min(-tau * v[shrinking] / dv[shrinking])))


def _second_order(
    prob: Nlp, lin: Linearisation, d: Direction, c_trial: np.ndarray, alpha: float
) -> np.ndarray | None:
    """The second-order correction: the step for the rows' residual alpha c + c(w + alpha dw)."""
    n_x = prob.n_x
    rhs = np.concatenate([-d.r_x, -(alpha * lin.c + c_trial)])
    rhs[n_x + prob.ineq] -= d.r_s / d.sigma_s
    sol = prob.model.solve(d.k, rhs)
    ds = (sol[n_x:][prob.ineq] - d.r_s) / d.sigma_s
    dw = np.concatenate([sol[:n_x], ds])
    return dw if np.all(np.isfinite(dw)) else None


def _accepted(
    prob: Nlp, state: State, d: Direction, w_t: np.ndarray, alpha: float, tau: float, mu: float
) -> State:
    """The state at the accepted primal point, the multipliers stepped, z kept near mu / gap."""
    b = prob.bounds
    alpha_z = min(max_step(state.zl, d.dzl, b.has_l, tau), max_step(state.zu, d.dzu, b.has_u, tau))
    gl, gu = b.gaps(w_t)
    zl = state.zl + alpha_z * d.dzl
    zu = state.zu + alpha_z * d.dzu
    zl = np.where(b.has_l, np.clip(zl, mu / (KAPPA_SIGMA * gl), KAPPA_SIGMA * mu / gl), 0.0)
    zu = np.where(b.has_u, np.clip(zu, mu / (KAPPA_SIGMA * gu), KAPPA_SIGMA * mu / gu), 0.0)
    n_x = prob.n_x
    return State(w_t[:n_x], w_t[n_x:], state.y + alpha * d.dy, zl, zu)


@dataclass
class Filter:
    """IPOPT's filter: pairs (constraint violation, barrier objective) no trial may match.

    Cleared whenever mu falls (a new barrier problem).
    """

    theta_max: float
    theta_min: float
    entries: list[tuple[float, float]]

    @classmethod
    def starting(cls, theta0: float) -> Filter:
        return cls(THETA_MAX * max(1.0, theta0), 1e-4 * max(1.0, theta0), [])

    def acceptable(self, theta: float, phi: float) -> bool:
        return theta <= self.theta_max and all(theta < t or phi < p for t, p in self.entries)


@dataclass
class _Trial:
    """A trial point: primal w, row residual c, violation theta and barrier objective phi."""

    w: np.ndarray
    c: np.ndarray
    theta: float
    phi: float


def filter_search(
    prob: Nlp,
    state: State,
    lin: Linearisation,
    d: Direction,
    mu: float,
    flt: Filter,
    armijo: float,
    tau: float,
) -> State | None:
    """Backtracking with IPOPT's filter acceptance test and one second-order
    correction; the next state, or None when the step length falls below
    :data:`MIN_STEP`."""
    n_x, b = prob.n_x, prob.bounds
    w = np.concatenate([state.x, state.s])
    grad_phi = np.concatenate([lin.grad_f, np.zeros(prob.ineq.size)])
    grad_phi -= np.where(b.has_l, mu / lin.gl, 0.0) - np.where(b.has_u, mu / lin.gu, 0.0)
    slope = float(grad_phi @ d.dw)
    theta = float(np.sum(np.abs(lin.c)))
    phi = prob.barrier(lin.f, w, mu)

    def longest(step: np.ndarray) -> float:
        return min(max_step(lin.gl, step, b.has_l, tau), max_step(lin.gu, -step, b.has_u, tau))

    def trial(step: np.ndarray, a: float) -> _Trial:
        w_t = w + a * step
        f_t, g_t = prob.model.evaluate(w_t[:n_x], prob.p)
        c_t = prob.residual(g_t, w_t[n_x:])
        return _Trial(w_t, c_t, float(np.sum(np.abs(c_t))), prob.barrier(f_t, w_t, mu))

    def kind(a: float, t: _Trial) -> bool | None:
        """True: accepted, an f-type step; False: accepted, h-type; None: rejected."""
        if not (np.isfinite(t.phi) and flt.acceptable(t.theta, t.phi)):
            return None
        if theta <= flt.theta_min and slope < 0 and a * (-slope) ** S_PHI > DELTA * theta**S_THETA:
            return True if t.phi <= phi + armijo * a * slope else None
        if t.theta <= (1 - GAMMA_THETA) * theta or t.phi <= phi - GAMMA_PHI * theta:
            return False
        return None

    alpha = longest(d.dw)
    for k in range(MAX_BACKTRACKS):
        t = trial(d.dw, alpha)
        accepted = kind(alpha, t)
        if accepted is None and k == 0 and t.theta >= theta:
            soc = _second_order(prob, lin, d, t.c, alpha)
            if soc is not None:
                t_soc = trial(soc, longest(soc))
                accepted_soc = kind(alpha, t_soc)
                if accepted_soc is not None:
                    t, accepted = t_soc, accepted_soc
        if accepted is not None:
            if not accepted:
                flt.entries.append(((1 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta))
            return _accepted(prob, state, d, t.w, alpha, tau, mu)
        alpha *= 0.5
        if alpha < MIN_STEP:
            break
    return None
