"""Certain infeasibility, decided before any optimiser runs.

A task whose boundary states no motion can meet is answered ``infeasible`` at
once, with the joint, the value and the rule, instead of after a search of
the whole budget that can only say that nothing was found.
"""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError
from .task import BoundaryState, Task

__all__ = [
    "check_boundary_states",
    "excursion_distance",
    "stopping_distance",
    "velocity_overshoot",
]


def check_boundary_states(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """Raise :class:`InfeasibleError` when ``start`` or ``end`` rules out every motion.

    Each boundary velocity and acceleration must be within its limit; with a
    jerk limit, the velocity that a boundary acceleration adds before it can
    be brought to zero too (:func:`_check_velocity_overshoot`); with
    position limits, a boundary velocity toward one needs room to turn round
    in (:func:`_check_braking_room`).
    """
    names, limits = task.joints, task.limits
    # (Python floats: the same comparisons as numpy's, a dozen array calls fewer)
    v_lim = np.asarray(limits.velocity, dtype=float).tolist()
    a_lim = np.asarray(limits.acceleration, dtype=float).tolist()
    for side, state in (("start", start), ("end", end)):
        vel = np.asarray(state.velocity, dtype=float).tolist()
        acc = np.asarray(state.acceleration, dtype=float).tolist()
        for j in range(len(names)):
            if abs(vel[j]) > v_lim[j]:
                raise InfeasibleError(
                    f"joint {names[j]!r}: {side} velocity {vel[j]!r} "
                    f"exceeds the velocity limit {v_lim[j]!r}",
                    f"/{side}/velocity/{j}",
                )
            if abs(acc[j]) > a_lim[j]:
                raise InfeasibleError(
                    f"joint {names[j]!r}: {side} acceleration {acc[j]!r} "
                    f"exceeds the acceleration limit {a_lim[j]!r}",
                    f"/{side}/acceleration/{j}",
                )
    # (both at rest: no boundary acceleration to undo)
    jerk_checks = limits.jerk is not None and not (start.is_zero and end.is_zero)
    if jerk_checks:
        _check_velocity_overshoot(task, start, end)
    if limits.position_min is not None or limits.position_max is not None:
        _check_braking_room(task, start, end)
        if jerk_checks:
            _check_second_turn(task, start, end)


def velocity_overshoot(velocity: float, acceleration: float, j_max: float) -> float:
    """The least peak of ``velocity`` in the sense of ``acceleration`` before that
    acceleration (nonzero) is zero, signed: ``velocity + sign(a) a^2 / (2 J)``.

    Under the jerk limit J the acceleration falls no faster than a(t) = a0 - J t
    (for a0 > 0; mirrored for a0 < 0), so by its first zero the velocity has
    gained at least a0^2 / (2 J).
    """
    return velocity + float(np.sign(acceleration)) * acceleration * acceleration / (2.0 * j_max)


def _check_velocity_overshoot(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """A boundary acceleration must be brought to zero before the velocity exceeds its limit.

    The start acceleration a0 must reach zero (or change sign) within the
    motion unless the end acceleration has the same sign, and until then the
    velocity gains at least :func:`velocity_overshoot`; the end state time
    reversed (velocity negated, acceleration kept) likewise. A necessary
    condition, so the verdict is certain: the fuzz's 3 joints, M = 2, start
    velocity -14.047 and acceleration 175.775 at a jerk limit of 196.486
    (at least 64.58 against a limit of 25.494) searched 2.3 s to find nothing.
    """
    names = task.joints
    v_lim = np.asarray(task.limits.velocity, dtype=float).tolist()
    j_lim = np.asarray(task.limits.jerk, dtype=float).tolist()
    a_start = np.asarray(start.acceleration, dtype=float).tolist()
    a_end = np.asarray(end.acceleration, dtype=float).tolist()
    sides = (
        ("start", np.asarray(start.velocity, dtype=float).tolist(), a_start, a_end, "after"),
        ("end", (-np.asarray(end.velocity, dtype=float)).tolist(), a_end, a_start, "before"),
    )
    for side, vel, acc, other, when in sides:
        for j in range(len(names)):
            if acc[j] == 0.0 or acc[j] * other[j] > 0.0:
                continue  # no acceleration to undo, or it may last the whole motion
            peak = velocity_overshoot(vel[j], acc[j], j_lim[j])
            if abs(peak) > v_lim[j] * (1.0 + 1e-9):
                raise InfeasibleError(
                    f"joint {names[j]!r}: from the {side} velocity "
                    f"{_given_velocity(side, vel[j])!r}, the {side} "
                    f"acceleration {acc[j]!r} takes the velocity to at least {abs(peak):.6g} "
                    f"{when} it (a^2 / 2J = {acc[j] * acc[j] / (2.0 * j_lim[j]):.6g} at the "
                    f"jerk limit {j_lim[j]!r}), beyond the velocity limit {v_lim[j]!r}",
                    f"/{side}/acceleration/{j}",
                )


def stopping_distance(
    speed: float, acceleration: float, a_max: float, j_max: float | None
) -> float:
    """The least distance in which a motion at ``speed`` > 0 can reach zero velocity.

    ``acceleration`` is the current one along the motion (negative: already
    braking), ``a_max`` and ``j_max`` (None: unlimited) the limits. Braking
    as hard as the limits allow, a(t) = max(a0 - J t, -A), is the least
    acceleration at every instant, so its velocity is the least at every
    instant: no motion reaches zero velocity in less distance.
    """
    if j_max is None:
        return speed * speed / (2.0 * a_max)
    a0, jerk = acceleration, j_max
    to_floor = (a0 + a_max) / jerk  # until the acceleration reaches -A
    stop = (a0 + np.sqrt(a0 * a0 + 2.0 * jerk * speed)) / jerk  # v = 0 on the jerk ramp
    if stop <= to_floor:
        return float(speed * stop + a0 * stop**2 / 2.0 - jerk * stop**3 / 6.0)
    v1 = speed + a0 * to_floor - jerk * to_floor**2 / 2.0
    x1 = speed * to_floor + a0 * to_floor**2 / 2.0 - jerk * to_floor**3 / 6.0
    return float(x1 + v1 * v1 / (2.0 * a_max))


def _check_braking_room(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """A boundary velocity toward a position limit needs room to turn round in.

    The start state's motion must stop (:func:`stopping_distance`) before the
    limit it heads for; the end state's, time reversed (velocity negated,
    acceleration kept), before the limit behind the last waypoint. A
    necessary condition, so the verdict is certain; the optimisers searched
    their whole budget to find nothing (N = 7, M = 50, position-limited,
    from such a start: 76 s).
    """
    limits, names = task.limits, task.joints
    jerk = None if limits.jerk is None else np.asarray(limits.jerk, dtype=float)
    sides = (
        ("start", start, task.waypoints[0], 1.0, "leaving the first", "beyond"),
        ("end", end, task.waypoints[-1], -1.0, "arriving at the last", "behind"),
    )
    for side, state, at, sense, moving, where in sides:
        heading = sense * np.asarray(state.velocity, dtype=float)  # > 0: toward the maximum
        for j in np.flatnonzero(heading):
            which = "position_max" if heading[j] > 0 else "position_min"
            bound = getattr(limits, which)
            if bound is None:
                continue
            along = float(state.acceleration[j]) * float(np.sign(heading[j]))
            a_max = float(limits.acceleration[j])
            j_max = None if jerk is None else float(jerk[j])
            needed = stopping_distance(abs(float(heading[j])), along, a_max, j_max)
            room = abs(float(bound[j]) - float(at[j]))
            if needed > room * (1.0 + 1e-9):
                rule = "acceleration limit" if j_max is None else "acceleration and jerk limits"
                raise InfeasibleError(
                    f"joint {names[j]!r}: {moving} waypoint at the {side} velocity "
                    f"{float(state.velocity[j])!r} (acceleration {float(state.acceleration[j])!r})"
                    f" needs at least {needed:.6g} to turn round in at its {rule}, but "
                    f"{which} {float(bound[j])!r} is {room:.6g} {where} it",
                    f"/{side}/velocity/{j}",
                )


def excursion_distance(
    velocity: float, acceleration: float, a_max: float, j_max: float, stops: bool
) -> float:
    """The least distance a motion travels in the sense of its ``acceleration`` (> 0).

    ``velocity`` is along that sense (negative: moving against it, braking).
    Under the jerk limit the acceleration stays at least a0 - J t, so by
    t = a0 / J the motion has moved at least v0 t + a0^3 / 3J^2 that way and
    its velocity that way is at least v0 + a0^2 / 2J; when it ``stops`` later
    (the end velocity is not that way), at least :func:`stopping_distance`
    of that more. 0 when the bound says nothing.
    """
    tau = acceleration / j_max
    moved = velocity * tau + acceleration**3 / (3.0 * j_max * j_max)
    speed = velocity + acceleration * acceleration / (2.0 * j_max)
    if speed <= 0.0:
        return 0.0  # (then moved < 0 too)
    if stops:
        moved += stopping_distance(speed, 0.0, a_max, j_max)
    return max(moved, 0.0)


def _check_second_turn(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """A boundary acceleration carries the motion its way before it can be undone.

    A motion braking toward one position limit at the start (it passed
    :func:`_check_braking_room`) is then carried back toward the other by its
    acceleration (:func:`excursion_distance`), and must stop again before
    that limit; the end state time reversed likewise. Checked where the
    other boundary's acceleration is zero or of the other sign (the
    acceleration must be undone within the motion). A necessary condition.
    """
    limits, names = task.limits, task.joints
    jerk = np.asarray(limits.jerk, dtype=float)
    v0, vE = np.asarray(start.velocity, dtype=float), np.asarray(end.velocity, dtype=float)
    a0, aE = np.asarray(start.acceleration, dtype=float), np.asarray(end.acceleration, dtype=float)
    sides = (
        ("start", v0, a0, vE, aE, task.waypoints[0], "leaving the first"),
        ("end", -vE, aE, -v0, a0, task.waypoints[-1], "arriving at the last"),
    )
    for side, vel, acc, other_vel, other_acc, at, moving in sides:
        for j in np.flatnonzero(acc * other_acc <= 0.0):
            sense = float(np.sign(acc[j]))
            which = "position_max" if sense > 0 else "position_min"
            bound = getattr(limits, which)
            if sense == 0.0 or bound is None:
                continue
            needed = excursion_distance(
                float(vel[j]) * sense,
                abs(float(acc[j])),
                float(limits.acceleration[j]),
                float(jerk[j]),
                stops=float(other_vel[j]) * sense <= 0.0,
            )
            room = abs(float(bound[j]) - float(at[j]))
            if needed > room * (1.0 + 1e-9):
                raise InfeasibleError(
                    f"joint {names[j]!r}: {moving} waypoint at the {side} velocity "
                    f"{float(_given_velocity(side, vel[j]))!r}, the {side} acceleration "
                    f"{float(acc[j])!r} carries the motion at least {needed:.6g} toward "
                    f"{which} {float(bound[j])!r} before the jerk limit {float(jerk[j])!r} "
                    f"can undo it and the motion stop, but that limit is {room:.6g} away"
                    + (" (time reversed)" if side == "end" else ""),
                    f"/{side}/acceleration/{j}",
                )


def _given_velocity(side: str, velocity: float) -> float:
    """The velocity as the task gives it (the end's is negated when time is reversed)."""
    return velocity if side == "start" else -velocity
