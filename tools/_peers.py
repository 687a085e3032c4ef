"""tools/bench_peers.py's cases and its peers: the waypoints and limits every planner gets, tjd
on them, Ruckig (rest to rest at every waypoint) and TOPP-RA (velocity and acceleration only),
and the checks that each was called right. The peers are imported only when called
(``pip install ruckig toppra``, the ``bench`` extra); tjd itself never imports them.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

import tjd
from tjd.core.solution import Solution
from tjd.core.task import Task, TaskDefaults
from tjd.core.verify import dense_check, verify_trajectory
from tjd.errors import TjdError, VerificationError

__all__ = [
    "BUDGET_MS",
    "MIN_INTERVAL",
    "RANDOM_JOINTS",
    "Case",
    "PeerUnavailable",
    "RuckigResult",
    "ToppraResult",
    "analyse_toppra",
    "check_ruckig",
    "check_tjd",
    "dense_jerk_fd",
    "paper_case",
    "path_parameter",
    "peers_available",
    "plan_tjd",
    "random_case",
    "ruckig_rest_to_rest",
    "tjd_task",
    "toppra_const_accel",
    "toppra_solve",
    "toppra_time_optimal",
]

MIN_INTERVAL = 0.001  # [s], small so that it never binds a minimum-time plan
BUDGET_MS = 10_000.0  # large enough that no tjd run here is cut short
RANDOM_JOINTS = 6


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
    """The paper's 3-DOF task (§5, Tables 1-2): 4 waypoints, its velocity and acceleration
    limits."""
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
    """The tjd Task for ``case``: jerk limit ``jerk`` [deg/s^3] on every joint (None: no jerk
    limit), weights time 1 and jerk ``weight_jerk``, ``min_interval`` in [s], method sqp, budget 10
    s, ``free_knots`` per waypoint gap."""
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
    """``"yes"`` when ``sol`` passes exact and dense verification against ``task``,
    else ``"NO: <why>"``."""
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
    """Ruckig rest-to-rest plan of every segment: total ``duration`` in [s], ``segments`` the
    per-segment durations shape (M-1,), ``trajectories`` the ruckig.Trajectory objects."""

    duration: float
    segments: tuple[float, ...]
    trajectories: tuple[Any, ...]


_RUCKIG_CACHE: dict[int, Any] = {}


def ruckig_rest_to_rest(case: Case, jerk: float) -> RuckigResult:
    """Plan every waypoint-to-waypoint segment of ``case`` from rest to rest with Ruckig's offline
    ``calculate`` (time synchronisation, its default), jerk limit ``jerk`` [deg/s^3] on every
    joint."""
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
    """Sample every Ruckig segment at about ``rate_hz`` [Hz]; ``"yes"`` when velocity, acceleration
    and (finite-difference) jerk stay within the limits and each segment starts and ends at its
    waypoints at rest, else ``"NO: <why>"``. Proves the peer was called right, not that it is
    optimal."""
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
    ``peak_velocity`` [deg/s], ``peak_acceleration`` [deg/s^2], ``peak_jerk`` (exact third
    derivative of the output spline) and ``peak_jerk_fd`` (finite differences of acceleration at 1
    kHz) [deg/s^3]; ``end_acceleration`` max |acceleration| over joints at t = 0 and t = T
    [deg/s^2]; ``trajectory``."""

    duration: float
    gridpoints: int
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray
    peak_jerk: np.ndarray
    peak_jerk_fd: np.ndarray
    end_acceleration: float
    trajectory: Any


def path_parameter(waypoints: np.ndarray, kind: str) -> np.ndarray:
    """Path positions of the waypoints (shape (M,)): ``"chord"`` cumulative chord length normalised
    to [0, 1], or ``"uniform"`` 0, 1, ..., M-1. Raises TjdError for another ``kind`` or repeated
    waypoints."""
    if kind == "uniform":
        return np.arange(waypoints.shape[0], dtype=float)
    if kind != "chord":
        raise TjdError(f"--path-parameter must be 'chord' or 'uniform', got {kind!r}")
    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if np.any(steps <= 0.0):
        raise TjdError("chord-length path parameter needs distinct consecutive waypoints")
    s = np.concatenate([[0.0], np.cumsum(steps)])
    return s / s[-1]


def toppra_solve(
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
    """TOPP-RA time-optimal parameterisation of toppra's spline through ``case``'s waypoints under
    its velocity and acceleration limits (no jerk limit: TOPP-RA has none). ``gridpoints`` None:
    toppra's automatic grid."""
    return analyse_toppra(*toppra_solve(case, kind, gridpoints))


def toppra_const_accel(
    case: Case, *, kind: str = "chord", gridpoints: int | None = None
) -> tuple[float, np.ndarray]:
    """The same TOPP-RA problem with toppra's other output, ``ParametrizeConstAccel``
    (piecewise-constant acceleration, so unbounded jerk): its duration [s] and peak |acceleration| /
    limit per joint, shape (N,) (sampled at 1 kHz plus the grid instants)."""
    traj, _ = toppra_solve(case, kind, gridpoints, parametrizer="ParametrizeConstAccel")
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
    # Velocity/acceleration peaks: dense samples plus the knots (a cubic's acceleration peaks there)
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


def dense_jerk_fd(traj: Any, rate_hz: float = 1000.0) -> np.ndarray:
    """Peak |jerk| per joint, shape (N,), in [deg/s^3] by finite differences of a tjd Trajectory's
    acceleration sampled at ``rate_hz`` [Hz]: the same measurement as for TOPP-RA."""
    ts = np.linspace(0.0, traj.duration, max(3, int(np.ceil(traj.duration * rate_hz)) + 1))
    _, _, acc = traj.evaluate(ts)
    return np.max(np.abs(np.diff(acc, axis=0) / np.diff(ts)[:, None]), axis=0)
