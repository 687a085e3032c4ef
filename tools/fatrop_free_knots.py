#!/usr/bin/env python3
"""Probe: tjd's free-knot problem as an optimal-control problem, solved by fatrop.

One stage per knot. State per joint: position / p_scale, velocity / v_lim,
acceleration / a_lim, the jerk epigraph s (carried as a constant state, s
j_ref is the joint's jerk bound), plus the previous interval (for the
knot-spacing term). Control per stage: the interval h and per joint the
jerk as a fraction u in [-1, 1] of the bound s j_ref (or of the jerk
limit without a jerk weight). Dynamics: the cubic's exact propagation
(C2 continuity is then automatic). Waypoint knots fix the position by
equal bounds; the boundary states fix velocity and acceleration at the
ends. Path rows per stage: tjd's continuous velocity rows
(:func:`tjd.core.solvers.model._continuous_velocity_rows`' interval row;
the knot velocities are state bounds). Objective: w_time sum h + w_jerk
sum_n j_ref s_n + the spacing term of :mod:`tjd.core.solvers.model`.

Compares against IPOPT's free-knot refinement (tjd.core.free_knots) from
the same start (the k = 0 optimum subdivided):

    python tools/fatrop_free_knots.py --paper            # Table 3 ratios, k = 2
    python tools/fatrop_free_knots.py --random 7 50 0    # random_task(7, 50, 0), k = 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _planner_cases import TABLE3_RATIOS, paper_task, random_task

import tjd
from tjd.core.free_knots import refine_with_free_knots, subdivide
from tjd.core.knots import KnotKind, knot_layout
from tjd.core.problem import LIMIT_MARGIN, Problem
from tjd.core.solvers.model import FREE_KNOT_REGULARISATION
from tjd.core.solvers.simultaneous import EPIGRAPH_START

__all__ = ["FatropModel", "build", "solve"]


class FatropModel:
    """The built solver for one shape (K knots, N joints, epigraph or not)."""

    def __init__(self, n_waypoints: int, free_knots: int, n_joints: int, epigraph: bool, options):
        self.layout = knot_layout(n_waypoints, free_knots)
        self.n_knots, self.n_joints, self.epigraph = len(self.layout.kinds), n_joints, epigraph
        n, n_knots = n_joints, self.n_knots
        self.nx = 4 * n + 1  # P, V, A, S (per joint), previous h
        self.nu = n + 1  # h, U (per joint)
        self.ng = n  # the interval velocity row per joint
        x, p, f, g = _nlp(self, self.layout.kinds)
        stages = n_knots - 1
        opts = {
            "structure_detection": "manual",
            "N": stages,
            "nx": [self.nx] * n_knots,
            "nu": [self.nu] * stages + [0],
            "ng": [self.ng] * stages + [0],
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "fatrop": options,
        }
        self.solver = ca.nlpsol("fatrop_tjd", "fatrop", {"x": x, "p": p, "f": f, "g": g}, opts)
        self.n_x, self.n_g = x.shape[0], g.shape[0]


def _nlp(model: FatropModel, kinds):
    """x, p, f, g: variables x_0, u_0, x_1, u_1, ..., x_{K-1}; rows per stage:
    dynamics (x_{k+1} - F(x_k, u_k)), then the velocity rows."""
    n = model.n_joints
    # parameters: v_lim, a_lim, p_scale, j_ref, j_lim, w_time, w_jerk
    par = ca.SX.sym("par", 5 * n + 2)
    v_lim, a_lim, p_scale, j_ref, j_lim = (par[i * n : (i + 1) * n] for i in range(5))
    w_time, w_jerk = par[5 * n], par[5 * n + 1]
    xs = [ca.SX.sym(f"x{k}", model.nx) for k in range(model.n_knots)]
    us = [ca.SX.sym(f"u{k}", model.nu) for k in range(model.n_knots - 1)]
    w, g = [], []
    f = w_jerk * ca.dot(j_ref, xs[0][3 * n : 4 * n]) if model.epigraph else 0
    for k, u in enumerate(us):
        xk, xn = xs[k], xs[k + 1]
        pos, vel, acc, eps = (xk[i * n : (i + 1) * n] for i in range(4))
        h, frac = u[0], u[1:]
        jerk = frac * (eps * j_ref if model.epigraph else j_lim)
        p = pos * p_scale
        v = vel * v_lim
        a = acc * a_lim
        p1 = p + h * (v + h * (a / 2 + h * jerk / 6))
        v1 = v + h * (a + h * jerk / 2)
        a1 = a + h * jerk
        nxt = ca.vertcat(p1 / p_scale, v1 / v_lim, a1 / a_lim, eps, h)
        g.append(xn - nxt)
        g.append(_velocity_row(v, v1, a, a1, h) / v_lim)
        f += w_time * h
        if kinds[k] is KnotKind.FREE:
            hp = xk[4 * n]
            f += FREE_KNOT_REGULARISATION * w_time * (hp - h) ** 2 / (hp + h)
        w += [xk, u]
    w.append(xs[-1])
    return ca.vertcat(*w), par, f, ca.vertcat(*g)


def _velocity_row(v0, v1, a0, a1, h):
    """tjd's continuous interval row (model._continuous_velocity_rows)."""
    crossing = a0 * a1 < 0
    rise = ca.if_else(crossing, a1 - a0, 1)
    total = a0 + a1
    same = ca.if_else(total != 0, (a1 * v0 + a0 * v1) / ca.if_else(total != 0, total, 1), v0)
    return ca.if_else(crossing, v0 - a0 * a0 * h / (2 * rise), same)


def inputs(model: FatropModel, problem: Problem, start) -> dict:
    """x0, bounds and parameters for ``problem`` from knot states ``start``."""
    n, k_n = model.n_joints, model.n_knots
    p_scale = np.maximum(np.abs(problem.waypoints).max(axis=0), 1.0)
    jerk0 = np.abs(start.jerk).max(axis=0)
    j_ref = np.where(jerk0 > 0.0, jerk0, 1.0)
    lim = problem.limits
    if lim.jerk is not None:
        j_ref = np.minimum(j_ref, lim.jerk)
    shrink = 1.0 - LIMIT_MARGIN
    v_lim, a_lim = lim.velocity * shrink, lim.acceleration * shrink
    j_lim = lim.jerk * shrink if lim.jerk is not None else np.ones(n)
    layout = model.layout
    eps0 = jerk0 * EPIGRAPH_START / j_ref
    eps_hi = j_lim / j_ref if lim.jerk is not None else np.full(n, np.inf)
    bound = eps0 * j_ref if model.epigraph else j_lim
    with np.errstate(divide="ignore", invalid="ignore"):
        frac0 = np.where(bound > 0, start.jerk / bound, 0.0)
    x0, lbx, ubx = [], [], []
    for k in range(k_n):
        xk = np.concatenate(
            [
                start.position[k] / p_scale,
                start.velocity[k] / v_lim,
                start.acceleration[k] / a_lim,
                eps0,
                [start.intervals[k - 1] if k > 0 else start.intervals[0]],
            ]
        )
        lo = np.concatenate([np.full(n, -np.inf), -np.ones(n), -np.ones(n), np.zeros(n), [0.0]])
        hi = np.concatenate([np.full(n, np.inf), np.ones(n), np.ones(n), eps_hi, [np.inf]])
        if not model.epigraph:
            lo[3 * n : 4 * n] = hi[3 * n : 4 * n] = 0.0
            xk[3 * n : 4 * n] = 0.0
        if k == 0:
            lo[4 * n] = hi[4 * n] = xk[4 * n]
        if k in layout.waypoint_knots:
            lo[:n] = hi[:n] = xk[:n]
        if k in (0, k_n - 1):
            ends = problem.start if k == 0 else problem.end
            lo[n : 2 * n] = hi[n : 2 * n] = xk[n : 2 * n] = ends.velocity / v_lim
            lo[2 * n : 3 * n] = hi[2 * n : 3 * n] = xk[2 * n : 3 * n] = ends.acceleration / a_lim
        x0.append(xk), lbx.append(lo), ubx.append(hi)
        if k < k_n - 1:
            x0.append(np.concatenate([[start.intervals[k]], frac0[k]]))
            lbx.append(np.concatenate([[problem.min_interval], -np.ones(n)]))
            ubx.append(np.concatenate([[np.inf], np.ones(n)]))
            if not model.epigraph and lim.jerk is None:  # jerk unbounded: the fraction is the jerk
                lbx[-1][1:], ubx[-1][1:] = -np.inf, np.inf
    x0, lbx, ubx = (np.concatenate(v) for v in (x0, lbx, ubx))
    stage_rows = model.nx + model.ng
    lbg = np.tile(np.concatenate([np.zeros(model.nx), -np.ones(n)]), k_n - 1)
    ubg = np.tile(np.concatenate([np.zeros(model.nx), np.ones(n)]), k_n - 1)
    assert lbg.size == (k_n - 1) * stage_rows == model.n_g
    par = np.concatenate(
        [v_lim, a_lim, p_scale, j_ref, j_lim, [problem.weights.time, problem.weights.jerk]]
    )
    return {
        "x0": np.clip(x0, lbx, ubx),
        "lbx": lbx,
        "ubx": ubx,
        "lbg": lbg,
        "ubg": ubg,
        "p": par,
    }, p_scale


def point(model: FatropModel, problem: Problem, x: np.ndarray, p_scale: np.ndarray):
    """Intervals (K-1,) and knot positions (K, N) from fatrop's x."""
    n, stride = model.n_joints, model.nx + model.nu
    h = np.array([x[k * stride + model.nx] for k in range(model.n_knots - 1)])
    pos = np.array([x[k * stride : k * stride + n] for k in range(model.n_knots)]) * p_scale
    pos[model.layout.waypoint_knots] = problem.waypoints
    return np.maximum(h, problem.min_interval), pos


_BUILT: dict = {}

#: The options that did best here (docs/solver.md, "fatrop on free knots"): tol 1e-10
#: stops most runs unconverged a few iterations short (mu near 1e-11); the default
#: mu_init (1e-1) gave other, worse local optima on 7 of the 9 Table 3 ratios.
DEFAULT_OPTIONS = {"tol": 1e-8, "mu_init": 1e-2, "max_iter": 1000, "print_level": 0}


def build(problem: Problem, free_knots: int, options: dict) -> FatropModel:
    """The model for ``problem``'s shape with ``free_knots`` per gap (cached)."""
    m, epigraph = problem.waypoints.shape[0], problem.weights.jerk > 0
    key = (m, free_knots, problem.n_joints, epigraph, tuple(sorted(options.items())))
    if key not in _BUILT:
        _BUILT[key] = FatropModel(m, free_knots, problem.n_joints, epigraph, options)
    return _BUILT[key]


def solve(problem: Problem, base_h: np.ndarray, free_knots: int, options: dict) -> dict:
    """fatrop from the k = 0 optimum ``base_h`` subdivided; the answer evaluated by tjd."""
    start = subdivide(problem, problem.states(base_h), free_knots)
    t0 = time.perf_counter()
    model = build(problem, free_knots, options)
    build_s = time.perf_counter() - t0
    args, p_scale = inputs(model, problem, start)
    t0 = time.perf_counter()
    out = model.solver(**args)
    solve_ms = (time.perf_counter() - t0) * 1e3
    stats = model.solver.stats()
    h, pos = point(model, problem, np.array(out["x"]).ravel(), p_scale)
    ev = problem.evaluate(h, pos)
    objective = ev.objective
    if not ev.feasible and problem.rests_at_ends:
        hs = problem.scale_to_feasible(h, False, pos)
        ev2 = problem.evaluate(hs, pos)
        objective = ev2.objective if ev2.feasible else np.nan
    start_ev = problem.evaluate(start.intervals, start.position)
    return {
        "success": bool(stats.get("success", False)),
        "status": stats.get("return_status", ""),
        "iterations": int(stats.get("iter_count", -1)),
        "ms": solve_ms,
        "build_s": build_s,
        "objective": objective,
        "violation": ev.violation,
        "start_objective": start_ev.objective,
        "f": float(out["f"]),
    }


def ipopt(problem: Problem, base_h: np.ndarray, free_knots: int) -> dict:
    t0 = time.perf_counter()
    plan = refine_with_free_knots(problem, base_h, free_knots)
    return {
        "ms": (time.perf_counter() - t0) * 1e3,
        "objective": plan.objective,
        "iterations": plan.iterations,
        "converged": plan.converged,
    }


def compare(task, free_knots: int, options: dict, repeats: int = 1) -> None:
    base = tjd.plan(task.with_changes(free_knots=0))
    problem = Problem(task)
    ips = [ipopt(problem, base.intervals, free_knots) for _ in range(repeats)]
    ip = dict(ips[-1], ms=float(np.median([r["ms"] for r in ips])))
    fa = [solve(problem, base.intervals, free_knots, options) for _ in range(repeats)]
    ms = float(np.median([r["ms"] for r in fa]))
    r = fa[0]
    rel = (r["objective"] - ip["objective"]) / abs(ip["objective"])
    per_it = ms / max(r["iterations"], 1)
    print(
        f"{task.id:>28s} k0 {base.objective:.6f} | ipopt {ip['objective']:.8f} "
        f"it {ip['iterations']} {ip['ms']:.0f} ms | fatrop {r['objective']:.8f} "
        f"({r['status']}, it {r['iterations']}, "
        f"{ms:.1f} ms, {per_it:.2f} ms/it, build {r['build_s']:.1f} s, viol {r['violation']:.1e}) "
        f"rel {rel:+.2e}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--paper", action="store_true")
    ap.add_argument("--random", nargs=3, type=int, metavar=("N", "M", "SEED"))
    ap.add_argument("-k", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--opt", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    args = ap.parse_args()
    options = dict(DEFAULT_OPTIONS)
    for name, value in args.opt:
        try:
            options[name] = int(value) if value.lstrip("-").isdigit() else float(value)
        except ValueError:
            options[name] = value
    if args.paper:
        for ratio in TABLE3_RATIOS:
            task = paper_task(ratio).with_changes(free_knots=args.k)
            compare(task.with_changes(id=f"paper-{ratio:g}"), args.k, options, args.repeats)
    if args.random:
        n, m, seed = args.random
        compare(
            random_task(n, m, seed, 120_000.0).with_changes(free_knots=args.k),
            args.k,
            options,
            args.repeats,
        )


if __name__ == "__main__":
    main()
