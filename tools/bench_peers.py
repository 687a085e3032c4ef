#!/usr/bin/env python3
"""Against peers: tjd next to Ruckig and TOPP-RA on the same waypoints and limits.

Everything is measured side by side in one run on this machine; the peers
are benchmark-only dependencies (``pip install ruckig toppra``, the
``bench`` extra) and tjd itself never imports them.

Comparison 1, Ruckig (community version, offline ``calculate``): Ruckig
cannot pass through intermediate waypoints without its cloud/pro API, so it
plans every waypoint-to-waypoint segment from rest to rest (velocity and
acceleration 0 at both ends), all joints time-synchronised (Ruckig's
default), and the segment durations are summed. tjd plans its minimum-time
trajectory under the same velocity, acceleration and jerk limits (weights
time 1, jerk 0, min_interval 0.001 s), flying through the waypoints. Ratio
``tjd/ruckig`` = tjd duration / Ruckig duration: below 1 tjd is faster.
Jerk limits are swept (20 ... 1000 deg/s^3, equal for every joint) on the
paper's task and on seeded random 6-DOF tasks with M = 4..8 waypoints.

Comparison 2, TOPP-RA (velocity and acceleration limits only): the path is
toppra's ``SplineInterpolator`` (scipy not-a-knot cubic) through the
waypoints, path parameter = cumulative chord length (Euclidean norm of the
joint step) normalised to [0, 1] (``--path-parameter uniform`` for 0..M-1
equally spaced); ``JointVelocityConstraint`` + ``JointAccelerationConstraint``,
algorithm ``TOPPRA`` with its automatic grid and solver, and
``compute_trajectory(0, 0)`` (default output ``ParametrizeSpline``: a C2
cubic spline in time through the grid points). Its jerk is the exact third
derivative of that output spline (piecewise constant) and, as a
cross-check, the finite difference of its acceleration sampled at 1 kHz.
Peak velocity and acceleration of the output are reported against the
limits (the spline fitted through the grid can overshoot them), and so is
the acceleration at t = 0 and t = T (TOPP-RA starts and stops at rest in
velocity only). For the paper task the same problem is also solved with
toppra's other output, ``ParametrizeConstAccel`` (its duration and peak
acceleration are printed; its acceleration is piecewise constant, so its
jerk is unbounded). Beside TOPP-RA: tjd minimum time with jerk limit
400 deg/s^3, tjd with the time-jerk trade-off (weights time 1, jerk 0.02,
jerk limit 400), and tjd minimum time with no jerk limit (the
like-for-like case).

Solve time: wall time (time.perf_counter) of one complete solve, median
over repeats after one untimed warm-up (random tasks: ``--random-repeats``
timed runs, no warm-up): ``tjd.plan`` on a validated Task;
Ruckig: building the inputs and ``calculate`` for every segment; TOPP-RA:
building the path, constraints and algorithm (grid choice included) and
``compute_trajectory``. The machine is shared: medians, not means.

Every tjd trajectory is checked by :func:`tjd.core.verify.verify_trajectory` and
:func:`tjd.core.verify.dense_check`; every Ruckig trajectory is sampled (about
1 kHz) and checked against its limits and targets.

    python tools/bench_peers.py              # full run (a few minutes)
    python tools/bench_peers.py --markdown   # the same as markdown for the README
    python tools/bench_peers.py --quick      # smoke run, seconds
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

try:
    import tjd
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import tjd

from tjd.core.solution import Solution
from tjd.core.task import Task, TaskDefaults
from tjd.core.verify import dense_check, verify_trajectory
from tjd.errors import TjdError, VerificationError

__all__ = [
    "JERK_SWEEP",
    "QUICK_JERKS",
    "Case",
    "PeerUnavailable",
    "RuckigResult",
    "ToppraResult",
    "analyse_toppra",
    "check_ruckig",
    "check_tjd",
    "dense_jerk_fd",
    "main",
    "median_ms",
    "paper_case",
    "path_parameter",
    "peers_available",
    "plan_tjd",
    "random_case",
    "ruckig_rest_to_rest",
    "tjd_task",
    "toppra_const_accel",
    "toppra_time_optimal",
]

JERK_SWEEP: tuple[float, ...] = (20.0, 50.0, 100.0, 200.0, 400.0, 1000.0)
QUICK_JERKS: tuple[float, ...] = (50.0, 400.0)
TOPPRA_JERK = 400.0  # tjd's jerk limit in the TOPP-RA comparison [deg/s^3]
TRADE_OFF = 0.02  # jerk weight of the time-jerk trade-off row
MIN_INTERVAL = 0.001  # [s], small so that it never binds a minimum-time plan
BUDGET_MS = 10_000.0  # large enough that no tjd run here is cut short
RANDOM_JOINTS = 6

T = TypeVar("T")


class PeerUnavailable(TjdError):
    """A peer library (ruckig or toppra) is not importable."""


@dataclass(frozen=True)
class Case:
    """One set of waypoints and limits every planner gets.

    ``waypoints`` shape (M, N) in [deg]; ``velocity`` [deg/s] and
    ``acceleration`` [deg/s^2] shape (N,).
    """

    name: str
    waypoints: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @property
    def n_joints(self) -> int:
        return int(self.waypoints.shape[1])

    @property
    def n_waypoints(self) -> int:
        return int(self.waypoints.shape[0])


def paper_case() -> Case:
    """The paper's 3-DOF task (§5, Tables 1-2): 4 waypoints, its velocity and acceleration limits."""
    return Case(
        "paper",
        np.array([[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]], dtype=float),
        np.array([100, 95, 100], dtype=float),
        np.array([70, 75, 75], dtype=float),
    )


def random_case(seed: int, index: int, n_joints: int = RANDOM_JOINTS) -> Case:
    """A seeded random task: M uniform in 4..8 waypoints, ``n_joints`` joints.

    Start uniform in +-90 deg, steps uniform in +-60 deg per joint; per-joint
    limits velocity uniform in [60, 180] deg/s and acceleration in
    [100, 400] deg/s^2 (industrial-arm-like, deliberately unequal so that
    synchronisation matters).
    """
    rng = np.random.default_rng([seed, index, n_joints])
    m = int(rng.integers(4, 9))
    start = rng.uniform(-90.0, 90.0, size=(1, n_joints))
    steps = rng.uniform(-60.0, 60.0, size=(m - 1, n_joints))
    waypoints = np.vstack([start, start + np.cumsum(steps, axis=0)]).round(4)
    return Case(
        f"random-{seed}-{index}",
        waypoints,
        rng.uniform(60.0, 180.0, n_joints).round(2),
        rng.uniform(100.0, 400.0, n_joints).round(2),
    )


def tjd_task(
    case: Case,
    *,
    jerk: float | None,
    weight_jerk: float,
    min_interval: float = MIN_INTERVAL,
    free_knots: int = 0,
) -> Task:
    """The tjd Task for ``case``: jerk limit ``jerk`` [deg/s^3] on every joint (None: no jerk limit),
    weights time 1 and jerk ``weight_jerk``, ``min_interval`` in [s], method sqp, budget 10 s,
    ``free_knots`` per waypoint gap."""
    limits: dict[str, Any] = {
        "velocity": case.velocity.tolist(),
        "acceleration": case.acceleration.tolist(),
    }
    if jerk is not None:
        limits["jerk"] = [float(jerk)] * case.n_joints
    return Task.from_dict(
        {
            "id": f"{case.name}-j{jerk}-w{weight_jerk}",
            "joints": [f"j{i + 1}" for i in range(case.n_joints)],
            "waypoints": case.waypoints.tolist(),
            "limits": limits,
            "weights": {"time": 1.0, "jerk": float(weight_jerk)},
            "min_interval": float(min_interval),
            "method": "sqp",
            "budget_ms": BUDGET_MS,
            "free_knots": free_knots,
        },
        TaskDefaults(max_budget_ms=BUDGET_MS),
    )


def plan_tjd(task: Task) -> Solution:
    """``tjd.plan(task)``; raises TjdError when the plan is not optimal or feasible."""
    sol = tjd.plan(task)
    if not sol.ok:
        raise TjdError(
            f"tjd could not plan task {task.id!r}: status {sol.status!r}, error {sol.error!r}"
        )
    return sol


def check_tjd(sol: Solution, task: Task) -> str:
    """``"yes"`` when ``sol`` passes exact and dense verification against ``task``, else ``"NO: <why>"``."""
    try:
        traj = sol.trajectory()
        verify_trajectory(traj, task)
        dense_check(traj, task)
    except (VerificationError, TjdError) as exc:
        return f"NO: {exc}"
    return "yes"


def _import(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise PeerUnavailable(
            f"{name} is not importable ({exc}); install the bench extra: pip install ruckig toppra"
        ) from exc


def peers_available() -> tuple[bool, str]:
    """Whether ruckig and toppra import, and the reason when not."""
    try:
        _import("ruckig")
        _import("toppra")
    except PeerUnavailable as exc:
        return False, str(exc)
    return True, ""


# ---------------------------------------------------------------- Ruckig


@dataclass(frozen=True)
class RuckigResult:
    """Ruckig rest-to-rest plan of every segment: total ``duration`` in [s],
    ``segments`` the per-segment durations shape (M-1,), ``trajectories`` the ruckig.Trajectory objects."""

    duration: float
    segments: tuple[float, ...]
    trajectories: tuple[Any, ...]


_RUCKIG_CACHE: dict[int, Any] = {}


def ruckig_rest_to_rest(case: Case, jerk: float) -> RuckigResult:
    """Plan every waypoint-to-waypoint segment of ``case`` from rest to rest with Ruckig's offline
    ``calculate`` (time synchronisation, its default), jerk limit ``jerk`` [deg/s^3] on every joint."""
    ruckig = _import("ruckig")
    n = case.n_joints
    otg = _RUCKIG_CACHE.get(n)
    if otg is None:  # one instance per DOF count, as a controller would keep it
        otg = _RUCKIG_CACHE[n] = ruckig.Ruckig(n)
    zeros = [0.0] * n
    vmax, amax, jmax = case.velocity.tolist(), case.acceleration.tolist(), [float(jerk)] * n
    durations, trajs = [], []
    for k in range(case.n_waypoints - 1):
        inp = ruckig.InputParameter(n)
        inp.current_position = case.waypoints[k].tolist()
        inp.current_velocity = zeros
        inp.current_acceleration = zeros
        inp.target_position = case.waypoints[k + 1].tolist()
        inp.target_velocity = zeros
        inp.target_acceleration = zeros
        inp.max_velocity = vmax
        inp.max_acceleration = amax
        inp.max_jerk = jmax
        traj = ruckig.Trajectory(n)
        result = otg.calculate(inp, traj)
        if result != ruckig.Result.Working:
            raise TjdError(
                f"ruckig failed on case {case.name!r} segment {k} (jerk {jerk:g}): {result!r}"
            )
        durations.append(float(traj.duration))
        trajs.append(traj)
    return RuckigResult(float(sum(durations)), tuple(durations), tuple(trajs))


def check_ruckig(
    case: Case, jerk: float, result: RuckigResult, rate_hz: float = 1000.0, rtol: float = 1e-6
) -> str:
    """Sample every Ruckig segment at about ``rate_hz`` [Hz]; ``"yes"`` when velocity, acceleration and
    (finite-difference) jerk stay within the limits and each segment starts and ends at its waypoints at
    rest, else ``"NO: <why>"``. Proves the peer was called right, not that it is optimal."""
    for k, traj in enumerate(result.trajectories):
        ts = np.linspace(0.0, traj.duration, max(3, int(np.ceil(traj.duration * rate_hz)) + 1))
        samples = [traj.at_time(float(t)) for t in ts]
        pos = np.array([s[0] for s in samples])
        vel = np.array([s[1] for s in samples])
        acc = np.array([s[2] for s in samples])
        scale = max(1.0, float(np.max(np.abs(case.waypoints))))
        for what, got, want in (
            ("start position", pos[0], case.waypoints[k]),
            ("end position", pos[-1], case.waypoints[k + 1]),
        ):
            if np.max(np.abs(got - want)) > 1e-6 * scale:
                return f"NO: segment {k} {what} {got.tolist()} != {want.tolist()}"
        for what, got, lim in (
            ("end velocity", vel[-1], case.velocity),
            ("end acceleration", acc[-1], case.acceleration),
        ):
            if np.max(np.abs(got) / lim) > 1e-6:
                return f"NO: segment {k} {what} {got.tolist()} is not 0"
        jer = np.diff(acc, axis=0) / np.diff(ts)[:, None]
        for what, got, lim in (
            ("velocity", vel, case.velocity),
            ("acceleration", acc, case.acceleration),
            ("jerk", jer, np.full(case.n_joints, float(jerk))),
        ):
            worst = float(np.max(np.abs(got) / lim))
            if worst > 1.0 + rtol:
                return f"NO: segment {k} sampled {what} reaches {worst:.6g} of its limit"
    return "yes"


# ---------------------------------------------------------------- TOPP-RA


@dataclass(frozen=True)
class ToppraResult:
    """TOPP-RA result: ``duration`` [s]; ``gridpoints`` used; per joint shape (N,):
    ``peak_velocity`` [deg/s], ``peak_acceleration`` [deg/s^2], ``peak_jerk`` (exact third derivative of
    the output spline) and ``peak_jerk_fd`` (finite differences of acceleration at 1 kHz) [deg/s^3];
    ``end_acceleration`` max |acceleration| over joints at t = 0 and t = T [deg/s^2]; ``trajectory``."""

    duration: float
    gridpoints: int
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray
    peak_jerk: np.ndarray
    peak_jerk_fd: np.ndarray
    end_acceleration: float
    trajectory: Any


def path_parameter(waypoints: np.ndarray, kind: str) -> np.ndarray:
    """Path positions of the waypoints (shape (M,)): ``"chord"`` cumulative chord length normalised to
    [0, 1], or ``"uniform"`` 0, 1, ..., M-1. Raises TjdError for another ``kind`` or repeated waypoints."""
    if kind == "uniform":
        return np.arange(waypoints.shape[0], dtype=float)
    if kind != "chord":
        raise TjdError(f"--path-parameter must be 'chord' or 'uniform', got {kind!r}")
    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if np.any(steps <= 0.0):
        raise TjdError("chord-length path parameter needs distinct consecutive waypoints")
    s = np.concatenate([[0.0], np.cumsum(steps)])
    return s / s[-1]


def _toppra_solve(
    case: Case, kind: str, gridpoints: int | None, parametrizer: str | None = None
) -> tuple[Any, int]:
    ta = _import("toppra")
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ss = path_parameter(case.waypoints, kind)
    path = ta.SplineInterpolator(ss, case.waypoints)
    vlim = np.column_stack([-case.velocity, case.velocity])
    alim = np.column_stack([-case.acceleration, case.acceleration])
    grid = None if gridpoints is None else np.linspace(ss[0], ss[-1], gridpoints)
    inst = algo.TOPPRA(
        [constraint.JointVelocityConstraint(vlim), constraint.JointAccelerationConstraint(alim)],
        path,
        gridpoints=grid,
        parametrizer=parametrizer,
    )
    traj = inst.compute_trajectory(0, 0)
    if traj is None:
        raise TjdError(f"toppra found no parameterisation for case {case.name!r}")
    return traj, len(inst.problem_data.gridpoints)


def toppra_time_optimal(
    case: Case, *, kind: str = "chord", gridpoints: int | None = None
) -> ToppraResult:
    """TOPP-RA time-optimal parameterisation of toppra's spline through ``case``'s waypoints under its
    velocity and acceleration limits (no jerk limit: TOPP-RA has none). ``gridpoints`` None: toppra's
    automatic grid."""
    return analyse_toppra(*_toppra_solve(case, kind, gridpoints))


def toppra_const_accel(
    case: Case, *, kind: str = "chord", gridpoints: int | None = None
) -> tuple[float, np.ndarray]:
    """The same TOPP-RA problem with toppra's other output, ``ParametrizeConstAccel`` (piecewise-constant
    acceleration, so unbounded jerk): its duration [s] and peak |acceleration| / limit per joint, shape (N,)
    (sampled at 1 kHz plus the grid instants)."""
    traj, _ = _toppra_solve(case, kind, gridpoints, parametrizer="ParametrizeConstAccel")
    duration = float(traj.duration)
    ts = np.linspace(0.0, duration, max(3, int(np.ceil(duration * 1000.0)) + 1))
    return duration, np.max(np.abs(traj(ts, 2)), axis=0) / case.acceleration


def analyse_toppra(traj: Any, n_grid: int) -> ToppraResult:
    """Duration, peaks and end accelerations of a TOPP-RA output trajectory ``traj`` (toppra's
    ParametrizeSpline) computed on ``n_grid`` grid points."""
    duration = float(traj.duration)
    # The output is a scipy CubicSpline in time: its third derivative is exact (constant per piece).
    coeffs = traj.cspl.c  # shape (4, pieces, N), highest power first
    peak_jerk = np.max(np.abs(6.0 * coeffs[0]), axis=0)
    ts = np.linspace(0.0, duration, max(3, int(np.ceil(duration * 1000.0)) + 1))
    vel, acc = traj(ts, 1), traj(ts, 2)
    peak_jerk_fd = np.max(np.abs(np.diff(acc, axis=0) / np.diff(ts)[:, None]), axis=0)
    # Velocity/acceleration peaks: dense samples plus the knots (where acceleration peaks for a cubic).
    knots = traj.cspl.x
    vel = np.vstack([vel, traj(knots, 1)])
    acc = np.vstack([acc, traj(knots, 2)])
    end_acc = float(max(np.max(np.abs(traj(0.0, 2))), np.max(np.abs(traj(duration, 2)))))
    return ToppraResult(
        duration,
        n_grid,
        np.max(np.abs(vel), axis=0),
        np.max(np.abs(acc), axis=0),
        peak_jerk,
        peak_jerk_fd,
        end_acc,
        traj,
    )


# ---------------------------------------------------------------- timing and tables


def median_ms(fn: Callable[[], T], repeats: int, warm_up: bool = True) -> tuple[float, T]:
    """Median wall time of ``fn()`` in [ms] over ``repeats`` runs (after one untimed warm-up) and its last result."""
    if warm_up:
        fn()
    times, result = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    assert result is not None
    return statistics.median(times), result


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], markdown: bool) -> str:
    """An aligned table: a markdown pipe table, or plain columns when ``markdown`` is False."""
    cells = [[str(c) for c in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    if markdown:
        fmt = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
        return "\n".join(
            [fmt(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
            + [fmt(r) for r in cells[1:]]
        )
    fmt = lambda r: "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()  # noqa: E731
    return "\n".join(
        [fmt(cells[0]), "  ".join("-" * w for w in widths)] + [fmt(r) for r in cells[1:]]
    )


def _per_joint(values: Sequence[float] | np.ndarray, digits: int = 1) -> str:
    return " / ".join(f"{float(v):.{digits}f}" for v in values)


def _ms(value: float) -> str:
    return f"{value:.3f}" if value < 1.0 else f"{value:.1f}"


def _jerk_label(jerk: float) -> str:
    return f"{jerk:g}"


class _Bench:
    """Runs and memoises every solve, so a case asked for by two tables is solved (and timed) once."""

    def __init__(
        self,
        repeats: int,
        random_repeats: int,
        ruckig_repeats: int,
        kind: str,
        gridpoints: int | None,
        free_knots: int = 0,
    ) -> None:
        self.repeats, self.random_repeats, self.ruckig_repeats = (
            repeats,
            random_repeats,
            ruckig_repeats,
        )
        self.free_knots = free_knots
        self.kind, self.gridpoints = kind, gridpoints
        self._memo: dict[tuple[Any, ...], Any] = {}

    def tjd(
        self, case: Case, jerk: float | None, weight_jerk: float
    ) -> tuple[float, Solution, str]:
        """(median solve ms, solution, verified) for tjd on ``case``."""
        key = ("tjd", case.name, jerk, weight_jerk)
        if key not in self._memo:
            task = tjd_task(case, jerk=jerk, weight_jerk=weight_jerk, free_knots=self.free_knots)
            reps = self.repeats if case.name == "paper" else self.random_repeats
            ms, sol = median_ms(lambda: plan_tjd(task), reps, warm_up=case.name == "paper")
            self._memo[key] = (ms, sol, check_tjd(sol, task))
        return self._memo[key]

    def ruckig(self, case: Case, jerk: float) -> tuple[float, RuckigResult, str]:
        """(median solve ms, result, checked) for Ruckig on ``case``."""
        key = ("ruckig", case.name, jerk)
        if key not in self._memo:
            ms, res = median_ms(lambda: ruckig_rest_to_rest(case, jerk), self.ruckig_repeats)
            self._memo[key] = (ms, res, check_ruckig(case, jerk, res))
        return self._memo[key]

    def toppra(self, case: Case) -> tuple[float, ToppraResult]:
        """(median solve ms, result) for TOPP-RA on ``case``."""
        key = ("toppra", case.name)
        if key not in self._memo:
            reps = self.repeats if case.name == "paper" else self.random_repeats
            ms, (traj, n_grid) = median_ms(
                lambda: _toppra_solve(case, self.kind, self.gridpoints),
                reps,
                warm_up=case.name == "paper",
            )
            self._memo[key] = (ms, analyse_toppra(traj, n_grid))
        return self._memo[key]


def dense_jerk_fd(traj: Any, rate_hz: float = 1000.0) -> np.ndarray:
    """Peak |jerk| per joint, shape (N,), in [deg/s^3] by finite differences of a tjd Trajectory's
    acceleration sampled at ``rate_hz`` [Hz]: the same measurement as for TOPP-RA."""
    ts = np.linspace(0.0, traj.duration, max(3, int(np.ceil(traj.duration * rate_hz)) + 1))
    _, _, acc = traj.evaluate(ts)
    return np.max(np.abs(np.diff(acc, axis=0) / np.diff(ts)[:, None]), axis=0)


def _fmt_ratio(r: float) -> str:
    return f"{r:.3f}"


def _section(title: str, markdown: bool) -> str:
    return f"\n### {title}\n" if markdown else f"\n== {title} =="


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its tables; exit 0, 1 when a tjd or Ruckig trajectory failed its check, 2 when a peer is missing."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: 2 jerk limits, 2 random tasks, 1 repeat"
    )
    parser.add_argument(
        "--markdown", action="store_true", help="print markdown tables (for the README)"
    )
    parser.add_argument(
        "--jerks",
        type=float,
        nargs="+",
        default=None,
        help="jerk limits to sweep in [deg/s^3] (default 20 50 100 200 400 1000)",
    )
    parser.add_argument(
        "--tasks",
        type=int,
        default=None,
        help="number of random 6-DOF tasks (default 20; 2 with --quick)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random tasks (default 0)")
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed runs per paper-task solve (default 5; 1 with --quick)",
    )
    parser.add_argument(
        "--random-repeats", type=int, default=1, help="timed runs per random-task solve (default 1)"
    )
    parser.add_argument(
        "--ruckig-repeats",
        type=int,
        default=None,
        help="timed Ruckig runs per case (default 200; 20 with --quick)",
    )
    parser.add_argument(
        "--path-parameter",
        choices=("chord", "uniform"),
        default="chord",
        help="TOPP-RA path parameter of the waypoints (default chord)",
    )
    parser.add_argument(
        "--toppra-gridpoints",
        type=int,
        default=None,
        help="TOPP-RA grid size (default: toppra's automatic grid)",
    )
    parser.add_argument(
        "--free-knots",
        type=int,
        default=0,
        help="tjd's free knots per waypoint gap (default 0: the paper's model)",
    )
    parser.add_argument(
        "--toppra-jerk",
        type=float,
        default=TOPPRA_JERK,
        help=f"tjd's jerk limit in the TOPP-RA comparison [deg/s^3] (default {TOPPRA_JERK:g})",
    )
    parser.add_argument(
        "--joints",
        type=int,
        default=RANDOM_JOINTS,
        help=f"joints of the random tasks (default {RANDOM_JOINTS})",
    )
    args = parser.parse_args(argv)
    toppra_jerk = args.toppra_jerk

    ok, why = peers_available()
    if not ok:
        print(f"bench_peers: {why}", file=sys.stderr)
        return 2
    quick = args.quick
    jerks = tuple(args.jerks) if args.jerks else (QUICK_JERKS if quick else JERK_SWEEP)
    n_tasks = args.tasks if args.tasks is not None else (2 if quick else 20)
    repeats = args.repeats or (1 if quick else 5)
    ruckig_repeats = args.ruckig_repeats or (20 if quick else 200)
    md = args.markdown
    bench = _Bench(
        repeats,
        max(1, args.random_repeats),
        ruckig_repeats,
        args.path_parameter,
        args.toppra_gridpoints,
        args.free_knots,
    )
    paper = paper_case()
    randoms = [random_case(args.seed, i, args.joints) for i in range(n_tasks)]
    failures: list[str] = []

    title = "tjd against peers (Ruckig, TOPP-RA)" + (" (--quick)" if quick else "")
    print(f"### {title}" if md else f"# {title}")
    versions = ", ".join(
        f"{p} {importlib.metadata.version(p)}" for p in ("ruckig", "toppra", "numpy", "scipy")
    )
    print(
        f"\npython {platform.python_version()}, {versions}, {platform.machine()}, {os.cpu_count()} cpus; "
        f"tjd sqp with {args.free_knots} free knots per gap, min_interval {MIN_INTERVAL} s, budget {BUDGET_MS:g} ms; paper-task solve times: median of "
        f"{repeats} (tjd, TOPP-RA) after a warm-up; Ruckig: median of {ruckig_repeats} after a warm-up, every case; random tasks: seed {args.seed}, "
        f"{n_tasks} tasks, {args.joints} joints, M = 4..8, {args.random_repeats} timed run(s) each."
    )

    # ------------------------------------------------ 1a: Ruckig, paper task
    print(
        _section(
            "Ruckig rest-to-rest at every waypoint vs tjd minimum time (weights 1/0), paper task",
            md,
        )
    )
    rows = []
    for jerk in jerks:
        t_ms, sol, verified = bench.tjd(paper, jerk, 0.0)
        r_ms, rk, checked = bench.ruckig(paper, jerk)
        if verified != "yes":
            failures.append(f"paper jerk {jerk:g}: {verified}")
        if checked != "yes":
            failures.append(f"paper jerk {jerk:g} ruckig: {checked}")
        rows.append(
            [
                f"paper jerk {_jerk_label(jerk)}",
                f"{sol.duration:.4f}",
                f"{rk.duration:.4f}",
                _fmt_ratio(sol.duration / rk.duration),
                "tjd" if sol.duration < rk.duration else "ruckig",
                sol.status,
                verified,
                checked,
                _ms(t_ms),
                _ms(r_ms),
                f"{t_ms / r_ms:.0f}",
            ]
        )
    print(
        table(
            [
                "case",
                "tjd [s]",
                "ruckig [s]",
                "tjd/ruckig",
                "faster",
                "tjd status",
                "tjd verified",
                "ruckig checked",
                "tjd ms",
                "ruckig ms",
                "tjd/ruckig ms",
            ],
            rows,
            md,
        )
    )

    # ------------------------------------------------ 1b: Ruckig, random tasks
    if randoms:
        print(
            _section(
                f"Ruckig vs tjd minimum time on {len(randoms)} random {args.joints}-DOF tasks (M = 4..8)",
                md,
            )
        )
        rows = []
        for jerk in jerks:
            ratios, t_list, r_list, n_verified, n_checked = [], [], [], 0, 0
            for case in randoms:
                t_ms, sol, verified = bench.tjd(case, jerk, 0.0)
                r_ms, rk, checked = bench.ruckig(case, jerk)
                if verified == "yes":
                    n_verified += 1
                else:
                    failures.append(f"{case.name} jerk {jerk:g}: {verified}")
                if checked == "yes":
                    n_checked += 1
                else:
                    failures.append(f"{case.name} jerk {jerk:g} ruckig: {checked}")
                ratios.append(sol.duration / rk.duration)
                t_list.append(t_ms)
                r_list.append(r_ms)
            rows.append(
                [
                    f"random jerk {_jerk_label(jerk)}",
                    len(randoms),
                    _fmt_ratio(statistics.median(ratios)),
                    _fmt_ratio(min(ratios)),
                    _fmt_ratio(max(ratios)),
                    f"{sum(r < 1.0 for r in ratios)}/{len(ratios)}",
                    f"{n_verified}/{len(randoms)}",
                    f"{n_checked}/{len(randoms)}",
                    _ms(statistics.median(t_list)),
                    _ms(statistics.median(r_list)),
                ]
            )
        print(
            table(
                [
                    "case",
                    "tasks",
                    "tjd/ruckig median",
                    "min",
                    "max",
                    "tjd faster",
                    "tjd verified",
                    "ruckig checked",
                    "tjd ms median",
                    "ruckig ms median",
                ],
                rows,
                md,
            )
        )
        by_m: dict[int, list[float]] = {}
        jerk_ref = toppra_jerk if toppra_jerk in jerks else jerks[-1]
        for case in randoms:
            sol = bench.tjd(case, jerk_ref, 0.0)[1]
            by_m.setdefault(case.n_waypoints, []).append(
                sol.duration / bench.ruckig(case, jerk_ref)[1].duration
            )
        print(
            ("\n" if md else "")
            + f"tjd/ruckig median by M at jerk {jerk_ref:g}: "
            + ", ".join(
                f"M={m}: {statistics.median(v):.3f} (n={len(v)})" for m, v in sorted(by_m.items())
            )
        )

    # ------------------------------------------------ 2: TOPP-RA, paper task
    print(_section("TOPP-RA (velocity + acceleration only) vs tjd, paper task", md))
    p_ms, tp = bench.toppra(paper)
    variants = [
        (f"tjd min-time jerk {toppra_jerk:g}", toppra_jerk, 0.0),
        (f"tjd trade-off {TRADE_OFF:g} jerk {toppra_jerk:g}", toppra_jerk, TRADE_OFF),
        ("tjd min-time no jerk limit", None, 0.0),
    ]
    rows = [
        [
            "TOPP-RA",
            f"{tp.duration:.4f}",
            "1.000",
            _per_joint(tp.peak_jerk, 0),
            _per_joint(tp.peak_jerk_fd, 0),
            _per_joint(tp.peak_velocity / paper.velocity, 3),
            _per_joint(tp.peak_acceleration / paper.acceleration, 3),
            f"{tp.end_acceleration:.1f}",
            "-",
            _ms(p_ms),
        ]
    ]
    for label, jerk, wj in variants:
        t_ms, sol, verified = bench.tjd(paper, jerk, wj)
        if verified != "yes":
            failures.append(f"{label}: {verified}")
        traj = sol.trajectory()
        rows.append(
            [
                label,
                f"{sol.duration:.4f}",
                _fmt_ratio(sol.duration / tp.duration),
                _per_joint(sol.peak["jerk"], 0),
                _per_joint(dense_jerk_fd(traj), 0),
                _per_joint(np.asarray(sol.peak["velocity"]) / paper.velocity, 3),
                _per_joint(np.asarray(sol.peak["acceleration"]) / paper.acceleration, 3),
                f"{float(np.max(np.abs(traj.accelerations[[0, -1]]))):.1f}",
                verified,
                _ms(t_ms),
            ]
        )
    print(
        table(
            [
                "planner",
                "duration [s]",
                "/ TOPP-RA",
                "peak jerk (exact)",
                "peak jerk (1 kHz FD)",
                "peak v / limit",
                "peak a / limit",
                "max abs a(0), a(T)",
                "verified",
                "solve ms",
            ],
            rows,
            md,
        )
    )
    print(
        ("\n" if md else "")
        + f"TOPP-RA: path parameter {args.path_parameter}, {tp.gridpoints} grid points, output ParametrizeSpline; "
        f"peaks per joint j1 / j2 / j3 (jerk in deg/s^3)."
    )
    ca_duration, ca_acc = toppra_const_accel(
        paper, kind=args.path_parameter, gridpoints=args.toppra_gridpoints
    )
    print(
        ("\n" if md else "")
        + f"TOPP-RA with output ParametrizeConstAccel instead (same run): duration {ca_duration:.4f} s, "
        f"peak a / limit {_per_joint(ca_acc, 3)}, but its acceleration is piecewise constant (jerk unbounded)."
    )

    # ------------------------------------------------ 2b: TOPP-RA, random tasks
    if randoms:
        print(_section(f"TOPP-RA vs tjd on the {len(randoms)} random {args.joints}-DOF tasks", md))
        per: dict[str, dict[str, list[float]]] = {}
        for case in randoms:
            p_ms_c, tpc = bench.toppra(case)
            entry = per.setdefault("TOPP-RA", {"ratio": [], "jerk": [], "acc": [], "ms": []})
            entry["ratio"].append(1.0)
            entry["jerk"].append(float(np.max(tpc.peak_jerk / toppra_jerk)))
            entry["acc"].append(float(np.max(tpc.peak_acceleration / case.acceleration)))
            entry["ms"].append(p_ms_c)
            for label, jerk, wj in variants:
                t_ms, sol, verified = bench.tjd(case, jerk, wj)
                if verified != "yes":
                    failures.append(f"{case.name} {label}: {verified}")
                entry = per.setdefault(label, {"ratio": [], "jerk": [], "acc": [], "ms": []})
                entry["ratio"].append(sol.duration / tpc.duration)
                entry["jerk"].append(float(np.max(np.asarray(sol.peak["jerk"]) / toppra_jerk)))
                entry["acc"].append(
                    float(np.max(np.asarray(sol.peak["acceleration"]) / case.acceleration))
                )
                entry["ms"].append(t_ms)
        rows = [
            [
                label,
                _fmt_ratio(statistics.median(v["ratio"])),
                _fmt_ratio(min(v["ratio"])),
                _fmt_ratio(max(v["ratio"])),
                f"{statistics.median(v['jerk']):.2f}",
                f"{max(v['acc']):.3f}",
                _ms(statistics.median(v["ms"])),
            ]
            for label, v in per.items()
        ]
        print(
            table(
                [
                    "planner",
                    "duration / TOPP-RA median",
                    "min",
                    "max",
                    f"peak jerk / {toppra_jerk:g} median",
                    "worst peak a / limit",
                    "solve ms median",
                ],
                rows,
                md,
            )
        )

    # ------------------------------------------------ 3: solve times side by side
    print(_section(f"Solve times, same run (jerk limit {toppra_jerk:g} where it applies)", md))
    rows = []
    t_ref = bench.tjd(paper, toppra_jerk, 0.0)[0]
    entries: list[tuple[str, Callable[[Case], float]]] = [
        (f"tjd sqp, min-time jerk {toppra_jerk:g}", lambda c: bench.tjd(c, toppra_jerk, 0.0)[0]),
        (
            f"tjd sqp, trade-off {TRADE_OFF:g} jerk {toppra_jerk:g}",
            lambda c: bench.tjd(c, toppra_jerk, TRADE_OFF)[0],
        ),
        ("tjd sqp, min-time no jerk limit", lambda c: bench.tjd(c, None, 0.0)[0]),
        (f"ruckig, rest-to-rest jerk {toppra_jerk:g}", lambda c: bench.ruckig(c, toppra_jerk)[0]),
        ("toppra, TOPPRA", lambda c: bench.toppra(c)[0]),
    ]
    for label, get in entries:
        p = get(paper)
        rnd = statistics.median(get(c) for c in randoms) if randoms else float("nan")
        rows.append([label, _ms(p), f"{p / t_ref:.3g}", _ms(rnd) if randoms else "-"])
    print(
        table(
            ["solver", "paper median ms", "x tjd min-time", "random median ms (over tasks)"],
            rows,
            md,
        )
    )

    if failures:
        print("\nFAILED verification:\n" + "\n".join(failures), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
