"""Independent verification of planned trajectories.

Nothing here reuses the optimiser's constraint code (:mod:`tjd.core.problem`):
peaks come from the trajectory's own polynomials (:meth:`Trajectory.peaks`),
knots and continuity are checked by evaluating the pieces at both ends, and
:func:`dense_check` samples the motion for tests. A failure is a bug in the
planner and raises :class:`~tjd.errors.VerificationError`.
"""

from __future__ import annotations

import numpy as np

from ..errors import VerificationError
from .knots import knot_layout
from .task import Task
from .trajectory import Trajectory

__all__ = ["LIMIT_RTOL", "dense_check", "verify_trajectory"]

# Relative slack for limits: rounding of the power laws and of the spline
# solve, far below anything a controller could notice.
LIMIT_RTOL = 1e-9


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
                f"{name} jumps at knot {i + 1} joint {task.joints[j]!r} by {gap[i, j]:.3g} (relative)",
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
                f"{name} of joint {task.joints[j]!r} is {float(got[j])!r}, expected {float(want[j])!r}",
            )

    short = traj.intervals < task.min_interval * (1.0 - 1e-12)
    if np.any(short):
        i = int(np.argmax(short))
        _fail(
            task,
            f"interval {i} is {float(traj.intervals[i])!r} s, below min_interval {task.min_interval!r} s",
        )

    peaks = traj.peaks()
    lim = task.limits
    checks = [("velocity", lim.velocity), ("acceleration", lim.acceleration)]
    if lim.jerk is not None:
        checks.append(("jerk", lim.jerk))
    for name, limit in checks:
        peak = np.asarray(peaks[name])
        over = peak > limit * (1.0 + rtol)
        if np.any(over):
            j = int(np.argmax(peak / limit))
            _fail(
                task,
                f"joint {task.joints[j]!r}: peak {name} {float(peak[j])!r} exceeds the limit {float(limit[j])!r}",
            )
    span = max(1.0, scale)
    if lim.position_max is not None:
        top = np.asarray(peaks["position_max"])
        if np.any(top > lim.position_max + rtol * span):
            j = int(np.argmax(top - lim.position_max))
            _fail(
                task,
                f"joint {task.joints[j]!r}: position {float(top[j])!r} exceeds position_max {float(lim.position_max[j])!r}",
            )
    if lim.position_min is not None:
        bottom = np.asarray(peaks["position_min"])
        if np.any(bottom < lim.position_min - rtol * span):
            j = int(np.argmax(lim.position_min - bottom))
            _fail(
                task,
                f"joint {task.joints[j]!r}: position {float(bottom[j])!r} is below position_min {float(lim.position_min[j])!r}",
            )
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
        [
            np.linspace(a, b, samples_per_interval)
            for a, b in zip(traj.knot_times[:-1], traj.knot_times[1:])
        ]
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
