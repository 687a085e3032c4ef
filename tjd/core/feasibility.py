"""Certain infeasibility, decided before any optimiser runs.

A task whose boundary states no motion can meet is answered ``infeasible`` at
once, with the joint, the value and the rule, instead of after a search of
the whole budget that can only say that nothing was found.
"""

from __future__ import annotations

import numpy as np

from ..errors import InfeasibleError
from .task import BoundaryState, Task

__all__ = ["check_boundary_states"]


def check_boundary_states(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """Raise :class:`InfeasibleError` when ``start`` or ``end`` rules out every motion.

    Each boundary velocity and acceleration must be within its limit; with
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
    if limits.position_min is not None or limits.position_max is not None:
        _check_braking_room(task, start, end)


def _check_braking_room(task: Task, start: BoundaryState, end: BoundaryState) -> None:
    """A boundary velocity toward a position limit needs room to turn round in.

    Whatever the jerk, a motion with |acceleration| <= A that moves at v
    travels at least v^2 / (2 A) before its velocity is zero: beyond the
    first waypoint in the start velocity's direction, and (time reversed)
    behind the last one against the end velocity's. A necessary condition,
    so the verdict is certain; the optimisers searched their whole budget to
    find nothing (N = 7, M = 50, position-limited, from such a start: 76 s).
    """
    limits, names = task.limits, task.joints
    a_lim = np.asarray(limits.acceleration, dtype=float)
    sides = (
        ("start", start, task.waypoints[0], 1.0, "leaving the first", "beyond"),
        ("end", end, task.waypoints[-1], -1.0, "arriving at the last", "behind"),
    )
    for side, state, at, sense, moving, where in sides:
        heading = sense * np.asarray(state.velocity, dtype=float)  # > 0: toward the maximum
        needed = heading**2 / (2.0 * a_lim)
        for j in np.flatnonzero(heading):
            which = "position_max" if heading[j] > 0 else "position_min"
            bound = getattr(limits, which)
            if bound is None:
                continue
            room = abs(float(bound[j]) - float(at[j]))
            if needed[j] > room * (1.0 + 1e-9):
                raise InfeasibleError(
                    f"joint {names[j]!r}: {moving} waypoint at the {side} velocity "
                    f"{float(state.velocity[j])!r} needs at least {needed[j]:.6g} to turn round "
                    f"in at the acceleration limit {float(a_lim[j])!r} (v^2 / 2a), but "
                    f"{which} {float(bound[j])!r} is {room:.6g} {where} it",
                    f"/{side}/velocity/{j}",
                )
