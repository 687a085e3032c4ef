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
    out: list[LimitViolation] = []
    for name in ("velocity", "acceleration", "jerk"):
        bound = getattr(limits, name)
        if bound is None:
            continue
        peak = np.asarray(peaks[name], dtype=float)
        over = ~(peak <= bound * (1.0 + rtol))  # NaN breaks the limit too
        if not over.any():
            continue
        for j in np.argsort(-np.nan_to_num(peak / bound, nan=np.inf))[: int(over.sum())]:
            out.append(LimitViolation(name, int(j), joints[j], float(peak[j]), float(bound[j])))
    slack = rtol * max(1.0, position_scale)
    for name, sign in (("position_max", 1.0), ("position_min", -1.0)):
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


def _fail(task: Task, what: str) -> None:
    raise VerificationError(f"task {task.id!r}: {what}")


def verify_trajectory(
    traj: Trajectory, task: Task, *, rtol: float = LIMIT_RTOL
) -> dict[str, list[float]]:
    """Check ``traj`` against ``task``; return its exact peaks.

    Checks: waypoints hit at their knots, boundary states met, C2 continuity
    at every knot, every interval >= min_interval, and velocity,
    acceleration, jerk and position limits held (relative slack ``rtol``).
    """
    m, n = task.waypoints.shape
    layout = knot_layout(m, task.free_knots)
    if traj.positions.shape != (layout.n_knots, n):
        _fail(task, f"trajectory has shape {traj.positions.shape}, expected {(layout.n_knots, n)}")
    if not np.all(np.isfinite(traj.positions)) or not np.all(np.isfinite(traj.accelerations)):
        _fail(task, "trajectory has non-finite values")
    scale = max(1.0, float(np.max(np.abs(task.waypoints))))
    miss = np.abs(traj.positions[layout.waypoint_knots] - task.waypoints)
    if miss.max() > 1e-9 * scale:
        i, j = np.unravel_index(int(miss.argmax()), miss.shape)
        _fail(task, f"waypoint {i} joint {task.joints[j]!r} missed by {miss[i, j]:.3g}")

    # Continuity: the end of piece i, evaluated from its own polynomial, must
    # meet the start of piece i+1 in position, velocity and acceleration.
    coeffs = traj.polynomial_coefficients()  # (I, 4, N)
    h = traj.intervals[:, None]
    end_pos = coeffs[:, 0] + h * (coeffs[:, 1] + h * (coeffs[:, 2] + h * coeffs[:, 3]))
    end_vel = coeffs[:, 1] + h * (2.0 * coeffs[:, 2] + 3.0 * h * coeffs[:, 3])
    end_acc = 2.0 * coeffs[:, 2] + 6.0 * h * coeffs[:, 3]
    for name, left, right, lim in (
        ("position", end_pos, traj.positions[1:], scale),
        ("velocity", end_vel, traj.velocities[1:], task.limits.velocity),
        ("acceleration", end_acc, traj.accelerations[1:], task.limits.acceleration),
    ):
        gap = np.abs(left - right) / lim
        if gap.max() > 1e-7:
            i, j = np.unravel_index(int(gap.argmax()), gap.shape)
            _fail(
                task,
                f"{name} jumps at knot {i + 1} joint {task.joints[j]!r} "
                f"by {gap[i, j]:.3g} (relative)",
            )

    start, end = task.start_state, task.end_state
    for name, got, want, lim in (
        ("start velocity", traj.velocities[0], start.velocity, task.limits.velocity),
        ("start acceleration", traj.accelerations[0], start.acceleration, task.limits.acceleration),
        ("end velocity", end_vel[-1], end.velocity, task.limits.velocity),
        ("end acceleration", end_acc[-1], end.acceleration, task.limits.acceleration),
    ):
        gap = np.abs(got - want) / lim
        if gap.max() > 1e-7:
            j = int(gap.argmax())
            _fail(
                task,
                f"{name} of joint {task.joints[j]!r} is {float(got[j])!r}, "
                f"expected {float(want[j])!r}",
            )

    short = traj.intervals < task.min_interval * (1.0 - 1e-12)
    if np.any(short):
        i = int(np.argmax(short))
        _fail(
            task,
            f"interval {i} is {float(traj.intervals[i])!r} s, "
            f"below min_interval {task.min_interval!r} s",
        )

    peaks = traj.peaks()
    broken = limit_violations(peaks, task.limits, task.joints, position_scale=scale, rtol=rtol)
    if broken:
        _fail(task, f"joint {broken[0].joint!r} breaks its limit: {broken[0]}")
    return peaks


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
