"""Independent verification of planned trajectories.

Nothing here reuses the optimiser's constraint code (:mod:`tjd.core.problem`):
peaks come from the trajectory's own polynomials (:meth:`Trajectory.peaks`),
knots and continuity are checked by evaluating the pieces at both ends, and
:func:`dense_check` samples the motion for tests. A failure is a bug in the
planner and raises :class:`~tjd.errors.VerificationError`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from ..errors import VerificationError
from .knots import knot_layout
from .task import Limits, Task
from .trajectory import Trajectory

__all__ = ["LIMIT_RTOL", "LimitViolation", "dense_check", "limit_violations", "verify_trajectory"]

# Relative slack for limits: rounding of the power laws and of the spline
# solve, far below anything a controller could notice.
LIMIT_RTOL = 1e-9


class LimitViolation(NamedTuple):
    """One limit a trajectory breaks: which, for which joint, by how much."""

    limit: str  # velocity, acceleration, jerk, position_min or position_max
    joint_index: int
    joint: str
    value: float  # the trajectory's peak (position_min: its lowest position)
    bound: float  # the limit it breaks

    @property
    def path(self) -> str:
        """JSON pointer of the limit in the task (``/limits/velocity/1``)."""
        return f"/limits/{self.limit}/{self.joint_index}"

    def __str__(self) -> str:
        rel = "<" if self.limit == "position_min" else ">"
        what = "reaches" if self.limit.startswith("position") else "peak"
        return f"{self.path} ({self.joint}): {what} {self.value:.9g} {rel} limit {self.bound:.9g}"


def limit_violations(
    peaks: Mapping[str, Sequence[float]],
    limits: Limits,
    joints: Sequence[str],
    *,
    position_scale: float = 1.0,
    rtol: float = LIMIT_RTOL,
) -> list[LimitViolation]:
    """Every limit that per-joint ``peaks`` (:meth:`Trajectory.peaks`) break, worst joint first.

    The one limit check of tjd (planner, replay, benchmarks). Velocity,
    acceleration and jerk may exceed their limit by the relative slack
    ``rtol``; positions by ``rtol * max(1, position_scale)`` (the task's
    largest waypoint magnitude), a rounding allowance on the scale of the motion.
    """
    slack = rtol * max(1.0, position_scale)
    if _all_within(peaks, limits, slack, rtol):
        return []
    out: list[LimitViolation] = []
    for name in _RATE_LIMITS:
        bound = getattr(limits, name)
        if bound is None:
            continue
        peak = np.asarray(peaks[name], dtype=float)
        over = ~(peak <= bound * (1.0 + rtol))  # NaN breaks the limit too
        if not over.any():
            continue
        for j in np.argsort(-np.nan_to_num(peak / bound, nan=np.inf))[: int(over.sum())]:
            out.append(LimitViolation(name, int(j), joints[j], float(peak[j]), float(bound[j])))
    for name, sign in _POSITION_LIMITS:
        bound = getattr(limits, name)
        if bound is None:
            continue
        excess = sign * (np.asarray(peaks[name], dtype=float) - bound)
        over = ~(excess <= slack)
        if not over.any():
            continue
        for j in np.argsort(-np.nan_to_num(excess, nan=np.inf))[: int(over.sum())]:
            value = float(peaks[name][j])
            out.append(LimitViolation(name, int(j), joints[j], value, float(bound[j])))
    return out


_RATE_LIMITS = ("velocity", "acceleration", "jerk")
_POSITION_LIMITS = (("position_max", 1.0), ("position_min", -1.0))


def _all_within(
    peaks: Mapping[str, Sequence[float]], limits: Limits, slack: float, rtol: float
) -> bool:
    """True when :func:`limit_violations` finds nothing: its comparisons, on Python floats.

    (A few microseconds for the usual answer instead of a dozen numpy calls.)
    False, and the numpy path decides, whenever the peaks are not lists of one number per joint.
    """
    try:
        for name in _RATE_LIMITS:
            bound = getattr(limits, name)
            if bound is None:
                continue
            peak, caps = peaks[name], (bound * (1.0 + rtol)).tolist()
            if type(peak) is not list or len(peak) != len(caps):
                return False
            if not all(float(p) <= c for p, c in zip(peak, caps, strict=True)):
                return False
        for name, sign in _POSITION_LIMITS:
            bound = getattr(limits, name)
            if bound is None:
                continue
            peak, bounds = peaks[name], bound.tolist()
            if type(peak) is not list or len(peak) != len(bounds):
                return False
            if not all(sign * (float(p) - b) <= slack for p, b in zip(peak, bounds, strict=True)):
                return False
    except (TypeError, ValueError):
        return False
    return True


def _fail(task: Task, what: str) -> None:
    raise VerificationError(f"task {task.id!r}: {what}")


def verify_trajectory(
    traj: Trajectory, task: Task, *, rtol: float = LIMIT_RTOL
) -> dict[str, list[float]]:
    """Check ``traj`` against ``task``; return its exact peaks.

    Checks: waypoints hit at their knots, boundary states met, C2 continuity
    at every knot, every interval >= its bound (min_interval; with free knots
    each piece of a split interval its share), and velocity,
    acceleration, jerk and position limits held (relative slack ``rtol``).
    """
    m, n = task.waypoints.shape
    layout = knot_layout(m, task.free_knots)
    if traj.positions.shape != (layout.n_knots, n):
        _fail(task, f"trajectory has shape {traj.positions.shape}, expected {(layout.n_knots, n)}")
    if not np.isfinite(traj.positions).all() or not np.isfinite(traj.accelerations).all():
        _fail(task, "trajectory has non-finite values")
    scale = max(1.0, float(np.abs(task.waypoints).max()))
    miss = np.abs(traj.positions[layout.waypoint_knots] - task.waypoints)
    if miss.max() > 1e-9 * scale:
        i, j = np.unravel_index(int(miss.argmax()), miss.shape)
        _fail(task, f"waypoint {i} joint {task.joints[j]!r} missed by {miss[i, j]:.3g}")
    ends = _check_continuity(traj, task, scale)
    _check_boundary_states(traj, task, ends[1:, -1])
    low = layout.min_intervals(task.min_interval)  # with free knots: each piece's share
    short = traj.intervals < low * (1.0 - 1e-12)
    if short.any():
        i = int(np.argmax(short))
        share = "" if low[i] == task.min_interval else f" / {task.free_knots + 1} (free knots)"
        _fail(
            task,
            f"interval {i} is {float(traj.intervals[i])!r} s, "
            f"below min_interval {task.min_interval!r} s{share}",
        )

    peaks = traj.peaks()
    broken = limit_violations(peaks, task.limits, task.joints, position_scale=scale, rtol=rtol)
    if broken:
        _fail(task, f"joint {broken[0].joint!r} breaks its limit: {broken[0]}")
    return peaks


_CONTINUITY = ("position", "velocity", "acceleration")


def _check_continuity(traj: Trajectory, task: Task, scale: float) -> np.ndarray:
    """C2 continuity: the end of piece i, evaluated from its own polynomial, must
    meet the start of piece i+1 in position, velocity and acceleration.

    Returns the pieces' end states, shape (3, I, N): position, velocity, acceleration.
    """
    n = traj.n_joints
    c0, c1, c2, c3 = traj.pieces()[:, 0]  # the position pieces
    h = traj.intervals[:, None]
    ends = np.empty((3, *c0.shape))
    twice_c2 = 2.0 * c2
    np.add(c0, h * (c1 + h * (c2 + h * c3)), out=ends[0])
    np.add(c1, h * (twice_c2 + 3.0 * h * c3), out=ends[1])
    np.add(twice_c2, 6.0 * h * c3, out=ends[2])
    scales = np.empty((3, 1, n))
    scales[0], scales[1], scales[2] = scale, task.limits.velocity, task.limits.acceleration
    gap = np.abs(ends - traj.knot_states[:, 1:]) / scales
    for k, worst in enumerate(gap.reshape(3, -1).max(axis=1).tolist()):
        if worst > 1e-7:
            i, j = np.unravel_index(int(gap[k].argmax()), gap[k].shape)
            _fail(
                task,
                f"{_CONTINUITY[k]} jumps at knot {i + 1} joint {task.joints[j]!r} "
                f"by {gap[k, i, j]:.3g} (relative)",
            )
    return ends


_BOUNDARY = (  # (name, quantity, end) in the boundary gaps
    ("start velocity", 0, 0),
    ("start acceleration", 1, 0),
    ("end velocity", 0, 1),
    ("end acceleration", 1, 1),
)


def _check_boundary_states(traj: Trajectory, task: Task, last_end: np.ndarray) -> None:
    """The motion starts and ends in the task's states.

    ``last_end`` shape (2, N): the last piece's end velocity and acceleration.
    Gaps are (quantity: velocity, acceleration; end: start, end; joint).
    """
    n = traj.n_joints
    got, want, lim = np.empty((2, 2, n)), np.empty((2, 2, n)), np.empty((2, 1, n))
    got[:, 0], got[:, 1] = traj.knot_states[1:, 0], last_end
    for end, state in ((0, task.start), (1, task.end)):
        if state is None:  # at rest (task.start_state, task.end_state)
            want[:, end] = 0.0
        else:
            want[0, end], want[1, end] = state.velocity, state.acceleration
    lim[0], lim[1] = task.limits.velocity, task.limits.acceleration
    gap = np.abs(got - want) / lim
    worst = gap.max(axis=2).tolist()
    for name, k, end in _BOUNDARY:
        if worst[k][end] > 1e-7:
            j = int(gap[k, end].argmax())
            _fail(
                task,
                f"{name} of joint {task.joints[j]!r} is {float(got[k, end, j])!r}, "
                f"expected {float(want[k, end, j])!r}",
            )


def dense_check(
    traj: Trajectory, task: Task, *, samples_per_interval: int = 200, rtol: float = 1e-9
) -> dict[str, float]:
    """Sample every interval densely and return the worst limit ratio per quantity.

    Independent of :meth:`Trajectory.peaks`: plain evaluation at
    ``samples_per_interval`` points per interval (ends included) plus
    finite-difference jerk. Raises VerificationError when a sampled value
    exceeds a limit by more than ``rtol``.
    """
    ts = np.concatenate(
        [np.linspace(a, b, samples_per_interval) for a, b in itertools.pairwise(traj.knot_times)]
    )
    pos, vel, acc = traj.evaluate(ts)
    lim = task.limits
    worst = {
        "velocity": float(np.max(np.abs(vel) / lim.velocity)),
        "acceleration": float(np.max(np.abs(acc) / lim.acceleration)),
    }
    if lim.jerk is not None:
        mids = 0.5 * (traj.knot_times[:-1] + traj.knot_times[1:])
        worst["jerk"] = float(np.max(np.abs(traj.jerk(mids)) / lim.jerk))
    if lim.position_max is not None:
        worst["position_max"] = float(np.max(pos - lim.position_max))
    if lim.position_min is not None:
        worst["position_min"] = float(np.max(lim.position_min - pos))
    for name in ("velocity", "acceleration", "jerk"):
        if name in worst and worst[name] > 1.0 + rtol:
            _fail(task, f"sampled {name} reaches {worst[name]:.12g} of its limit")
    for name in ("position_max", "position_min"):
        if name in worst and worst[name] > rtol * max(1.0, float(np.max(np.abs(task.waypoints)))):
            _fail(task, f"sampled position beyond {name} by {worst[name]:.3g}")
    return worst
