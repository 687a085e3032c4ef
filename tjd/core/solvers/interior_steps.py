"""The iterates, the filter line search and the step lengths of :mod:`.interior`
(pure numpy around :class:`~.kkt.KktModel`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kkt import KktModel

__all__ = [
    "Bounds",
    "Direction",
    "Filter",
    "Linearisation",
    "Nlp",
    "State",
    "dot",
    "filter_search",
]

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
    """The finite lower and upper bounds of w = (x, s), as index sets.

    Bound multipliers and gaps are kept for the bounded entries only
    (compressed): the iteration's numpy work is over those, not masks of
    the whole vector.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray) -> None:
        self.size = lower.size
        self.il, self.iu = np.flatnonzero(np.isfinite(lower)), np.flatnonzero(np.isfinite(upper))
        self.lower, self.upper = lower[self.il], upper[self.iu]

    def gaps(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances to the lower and upper bounds (compressed)."""
        return w[self.il] - self.lower, self.upper - w[self.iu]

    def net(self, lower_part: np.ndarray, upper_part: np.ndarray) -> np.ndarray:
        """The full-length vector ``lower_part`` at il minus ``upper_part`` at iu."""
        out = np.zeros(self.size)
        out[self.il] = lower_part
        out[self.iu] -= upper_part
        return out

    def pushed(self, w: np.ndarray, push: float) -> np.ndarray:
        """``w`` moved strictly inside the bounds (IPOPT's bound_push and bound_frac)."""
        lower, upper = np.full(self.size, -np.inf), np.full(self.size, np.inf)
        lower[self.il], upper[self.iu] = self.lower, self.upper
        width = upper - lower  # inf where either side is unbounded
        finite_l = np.where(np.isfinite(lower), np.abs(lower), 0.0)
        finite_u = np.where(np.isfinite(upper), np.abs(upper), 0.0)
        p_l = np.minimum(push * np.maximum(1.0, finite_l), push * width)
        p_u = np.minimum(push * np.maximum(1.0, finite_u), push * width)
        return np.minimum(np.maximum(w, lower + p_l), upper - p_u)


@dataclass
class State:
    """An iterate: primal w = (x, s), multipliers y of the rows and z of the bounds."""

    x: np.ndarray
    s: np.ndarray
    y: np.ndarray
    zl: np.ndarray  # of w's lower bounds, compressed (Bounds.il)
    zu: np.ndarray  # of its upper bounds (Bounds.iu)


class Nlp:
    """The NLP's data for one solve: the model, parameters, bounds and row split."""

    def __init__(self, model: KktModel, inputs: dict[str, np.ndarray]) -> None:
        self.model, self.p = model, inputs["p"]
        lbg, ubg = inputs["lbg"], inputs["ubg"]
        self.eq = lbg == ubg
        self.n_x, self.n_g = model.n_x, model.n_g
        # The model's rows: equalities first, then the inequalities (slices, not index arrays)
        n_eq = int(np.count_nonzero(self.eq))
        assert np.all(self.eq[:n_eq]), "equality rows must come first"
        self.n_ineq = self.n_g - n_eq
        self.ineq, self.ineq_k = slice(n_eq, self.n_g), slice(self.n_x + n_eq, self.n_x + self.n_g)
        self.rhs_eq = np.where(self.eq, lbg, 0.0)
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
        if np.min(gl, initial=1.0) <= 0.0 or np.min(gu, initial=1.0) <= 0.0:
            return np.inf
        return f - mu * float(np.sum(np.log(gl)) + np.sum(np.log(gu)))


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


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` without BLAS: OpenBLAS threads a long dot product, and its
    threads spin after the work, taking the second core from the solver on
    a 2-core machine (N = 7, M = 1000: 0.7 s more CPU than wall time per solve)."""
    return float(np.multiply(a, b).sum())


def max_step(v: np.ndarray, dv: np.ndarray, tau: float) -> float:
    """The largest alpha in (0, 1] with v + alpha dv >= (1 - tau) v (v > 0)."""
    shrinking = dv < 0.0
    if not np.any(shrinking):
        return 1.0
    return float(min(1.0, -tau * np.max(v[shrinking] / dv[shrinking])))


def _second_order(
    prob: Nlp, lin: Linearisation, d: Direction, c_trial: np.ndarray, alpha: float
) -> np.ndarray | None:
    """The second-order correction: the step for the rows' residual alpha c + c(w + alpha dw)."""
    n_x = prob.n_x
    rhs = np.concatenate([-d.r_x, -(alpha * lin.c + c_trial)])
    rhs[prob.ineq_k] -= d.r_s / d.sigma_s
    sol = prob.model.solve(d.k, rhs)
    ds = (sol[n_x:][prob.ineq] - d.r_s) / d.sigma_s
    dw = np.concatenate([sol[:n_x], ds])
    return dw if np.all(np.isfinite(dw)) else None


def _accepted(
    prob: Nlp, state: State, d: Direction, w_t: np.ndarray, alpha: float, tau: float, mu: float
) -> State:
    """The state at the accepted primal point, the multipliers stepped, z kept near mu / gap."""
    alpha_z = min(max_step(state.zl, d.dzl, tau), max_step(state.zu, d.dzu, tau))
    gl, gu = prob.bounds.gaps(w_t)
    zl = np.clip(state.zl + alpha_z * d.dzl, mu / (KAPPA_SIGMA * gl), KAPPA_SIGMA * mu / gl)
    zu = np.clip(state.zu + alpha_z * d.dzu, mu / (KAPPA_SIGMA * gu), KAPPA_SIGMA * mu / gu)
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
    grad_phi = np.concatenate([lin.grad_f, np.zeros(prob.n_ineq)])
    grad_phi -= b.net(mu / lin.gl, mu / lin.gu)
    slope = dot(grad_phi, d.dw)
    theta = float(np.sum(np.abs(lin.c)))
    phi = prob.barrier(lin.f, w, mu)

    def longest(step: np.ndarray) -> float:
        return min(max_step(lin.gl, step[b.il], tau), max_step(lin.gu, -step[b.iu], tau))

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
