"""Certain infeasibility before any optimiser: no room to turn round before a position limit."""

from __future__ import annotations

import pytest

import tjd

BUDGET_MS = 10_000.0  # the default cap: far more than any case here needs


def one_joint(start_velocity: float, end_velocity: float, room: float) -> dict:
    """One joint from 0 to 10 and back to 0; position limits ``room`` outside that range."""
    return {
        "id": "room",
        "joints": ["j1"],
        "waypoints": [[0.0], [10.0], [0.0]],
        "limits": {
            "velocity": [50.0],
            "acceleration": [100.0],
            "jerk": [2000.0],
            "position_min": [-room],
            "position_max": [10.0 + room],
        },
        "start": {"velocity": [start_velocity]},
        "end": {"velocity": [end_velocity]},
        "budget_ms": BUDGET_MS,
    }


@pytest.mark.parametrize(
    ("start_velocity", "end_velocity", "path", "words"),
    [
        (-30.0, 0.0, "/start/velocity/0", ("leaving the first", "position_min", "-30.0")),
        (0.0, 30.0, "/end/velocity/0", ("arriving at the last", "position_min", "30.0")),
    ],
)
def test_a_boundary_velocity_without_room_to_turn_round_is_infeasible_at_once(
    start_velocity, end_velocity, path, words
):
    # 30 deg/s at 100 deg/s^2 needs 4.5 deg to stop; the limit is 2 deg away. The end
    # velocity 30 arrives from below the last waypoint (0), toward which position_min is.
    # Only the check says "turn round": a search that found nothing says so instead.
    sol = tjd.plan(one_joint(start_velocity, end_velocity, 2.0))
    assert sol.status == "infeasible" and sol.error["path"] == path
    assert all(w in sol.error["message"] for w in ("'j1'", "4.5", "2", *words))


@pytest.mark.parametrize(("start_velocity", "end_velocity"), [(-30.0, 0.0), (0.0, 30.0)])
def test_enough_room_is_not_refused(start_velocity, end_velocity):
    # The check is necessary only: with room for the turn and then some, the task plans.
    sol = tjd.plan(one_joint(start_velocity, end_velocity, 9.0))
    assert sol.status == "optimal"
    peaks = sol.peak
    assert min(peaks["position_min"]) >= -9.0 - 1e-9
    assert min(peaks["position_min"]) < -4.5 * 0.5  # it did turn round outside the range


def test_velocity_away_from_the_limit_needs_no_room():
    sol = tjd.plan(one_joint(30.0, 0.0, 2.0))  # toward the middle of the range
    assert sol.error is None or "turn round" not in sol.error["message"]
