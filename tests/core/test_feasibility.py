"""Certain infeasibility before any optimiser: no room to turn round before a position limit,
or a boundary acceleration whose undoing breaks the velocity limit."""

from __future__ import annotations

import numpy as np
import pytest

import tjd
from tjd.core.feasibility import excursion_distance, stopping_distance, velocity_overshoot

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
    # 30 deg/s at 100 deg/s^2 and 2000 deg/s^3 needs 5.23958 deg to stop (below); the
    # limit is 2 deg away. The end
    # velocity 30 arrives from below the last waypoint (0), toward which position_min is.
    # Only the check says "turn round": a search that found nothing says so instead.
    sol = tjd.plan(one_joint(start_velocity, end_velocity, 2.0))
    assert sol.status == "infeasible" and sol.error["path"] == path
    assert all(w in sol.error["message"] for w in ("'j1'", "5.23958", "2", *words))


@pytest.mark.parametrize(("start_velocity", "end_velocity"), [(-30.0, 0.0), (0.0, 30.0)])
def test_enough_room_is_not_refused(start_velocity, end_velocity):
    # The check is necessary only: with 15 % more room than the least turn needs (5.24),
    # the task plans, and the turn uses that room.
    sol = tjd.plan(one_joint(start_velocity, end_velocity, 6.0))
    assert sol.status == "optimal"
    assert -6.0 - 1e-9 <= min(sol.peak["position_min"]) < -5.23958


def test_velocity_away_from_the_limit_needs_no_room():
    sol = tjd.plan(one_joint(30.0, 0.0, 2.0))  # toward the middle of the range
    assert sol.error is None or "turn round" not in sol.error["message"]


@pytest.mark.parametrize(
    ("speed", "acceleration", "a_max", "j_max", "distance"),
    [
        (30.0, 0.0, 100.0, None, 4.5),  # v^2 / 2A
        (30.0, -100.0, 100.0, 2000.0, 4.5),  # braking at the limit already
        # ramp 0.05 s to -A: 27.5 deg/s and 1.458333 deg left, then 27.5^2 / 200
        (30.0, 0.0, 100.0, 2000.0, 1.5 - 2000.0 * 0.05**3 / 6.0 + 27.5**2 / 200.0),
        (30.0, 50.0, 100.0, 2000.0, 2.25 + 28.125**2 / 200.0),  # accelerating toward it
        (1.0, 0.0, 100.0, 2000.0, 2.0 / 3.0 * np.sqrt(0.001)),  # stops on the ramp
    ],
)
def test_stopping_distance_by_hand(speed, acceleration, a_max, j_max, distance):
    assert stopping_distance(speed, acceleration, a_max, j_max) == pytest.approx(distance, 1e-12)


def test_stopping_distance_grows_as_the_limits_tighten():
    rng = np.random.default_rng(7)
    for _ in range(200):
        a_max, j_max, speed = rng.uniform(10, 500), rng.uniform(20, 5000), rng.uniform(0.1, 100)
        a0 = rng.uniform(-a_max, a_max)
        d = stopping_distance(speed, a0, a_max, j_max)
        assert d >= speed**2 / (2 * a_max) * (1 - 1e-12)  # a jerk limit only lengthens it
        assert stopping_distance(speed, a0, a_max, 0.5 * j_max) >= d
        assert stopping_distance(speed, min(a0 + 1.0, a_max), a_max, j_max) >= d


def accelerating(start: dict, end: dict) -> dict:
    """One joint from 0 to 20, no position limits: velocity 50, acceleration 100, jerk 1000."""
    return {
        "id": "overshoot",
        "joints": ["j1"],
        "waypoints": [[0.0], [20.0]],
        "limits": {"velocity": [50.0], "acceleration": [100.0], "jerk": [1000.0]},
        "start": start,
        "end": end,
        "budget_ms": BUDGET_MS,
    }


@pytest.mark.parametrize(
    ("velocity", "acceleration", "j_max", "peak"),
    [
        (40.0, 100.0, 1000.0, 45.0),  # 100^2 / 2000 gained before a = 0
        (40.0, -100.0, 1000.0, 35.0),  # braking: the velocity falls by as much
        (-46.0, -100.0, 1000.0, -51.0),
        (-14.047, 175.775, 196.486, -14.047 + 175.775**2 / (2 * 196.486)),  # the fuzz's 64.58
    ],
)
def test_velocity_overshoot_by_hand(velocity, acceleration, j_max, peak):
    assert velocity_overshoot(velocity, acceleration, j_max) == pytest.approx(peak, 1e-12)


@pytest.mark.parametrize(
    ("start", "end", "path", "words"),
    [
        # 46 + 100^2 / 2000 = 51 > 50 after the start
        ({"velocity": [46.0], "acceleration": [100.0]}, {}, "/start/acceleration/0", ("46.0",)),
        # time reversed: arriving at -46 while braking at +100 was at -51 or below before
        ({}, {"velocity": [-46.0], "acceleration": [100.0]}, "/end/acceleration/0", ("-46.0",)),
    ],
)
def test_a_boundary_acceleration_that_overshoots_the_velocity_limit_is_infeasible_at_once(
    start, end, path, words
):
    sol = tjd.plan(accelerating(start, end))
    assert sol.status == "infeasible" and sol.error["path"] == path
    assert all(w in sol.error["message"] for w in ("'j1'", "51", "50.0", "1000.0", *words))


def test_an_overshoot_within_the_velocity_limit_is_not_refused():
    # 44 + 5 = 49: the check is necessary only; the plan exists and its velocity peak
    # is at least the 49 the bound says
    sol = tjd.plan(accelerating({"velocity": [44.0], "acceleration": [100.0]}, {}))
    assert sol.status == "optimal"
    assert 49.0 * (1 - 1e-9) <= sol.peak["velocity"][0] <= 50.0 * (1 + 1e-9)


def braking(velocity: float, position_min: float, side: str = "start") -> dict:
    """One joint from 0 to 10 (``side`` "end": from 10 to 0) at the boundary acceleration -100
    (velocity 50, acceleration 100, jerk 1000); position_min as given, position_max 20."""
    waypoints = [[0.0], [10.0]] if side == "start" else [[10.0], [0.0]]
    return {
        "id": "second-turn",
        "joints": ["j1"],
        "waypoints": waypoints,
        "limits": {
            "velocity": [50.0],
            "acceleration": [100.0],
            "jerk": [1000.0],
            "position_min": [position_min],
            "position_max": [20.0],
        },
        side: {"velocity": [velocity], "acceleration": [-100.0]},
        "budget_ms": BUDGET_MS,
    }


@pytest.mark.parametrize(
    ("velocity", "acceleration", "stops", "distance"),
    [
        # 0.1 s until a = 0: 100^3 / (3 1000^2) = 1/3 and 5 of speed, which stops in 1/3 more
        (0.0, 100.0, True, 2.0 / 3.0),
        (0.0, 100.0, False, 1.0 / 3.0),  # the end velocity that way: it need not stop
        # against it at 3: -0.3 + 1/3, then 2 of speed, stopping on the jerk ramp
        (-3.0, 100.0, True, 1.0 / 30.0 + 2.0 * np.sqrt(0.004) - 1000.0 * 0.004**1.5 / 6.0),
        (-10.0, 100.0, True, 0.0),  # it never turns within 0.1 s: no bound
    ],
)
def test_excursion_distance_by_hand(velocity, acceleration, stops, distance):
    got = excursion_distance(velocity, acceleration, 100.0, 1000.0, stops)
    assert got == pytest.approx(distance, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(
    ("side", "path"), [("start", "/start/acceleration/0"), ("end", "/end/acceleration/0")]
)
def test_a_boundary_acceleration_toward_a_near_limit_is_infeasible_at_once(side, path):
    # at rest but accelerating at -100 toward position_min 0.6 away: the motion goes
    # at least 2/3 that way before it can turn (time reversed for the end state)
    sol = tjd.plan(braking(0.0, -0.6, side))
    assert sol.status == "infeasible" and sol.error["path"] == path
    assert all(w in sol.error["message"] for w in ("'j1'", "0.666667", "position_min -0.6"))


@pytest.mark.parametrize(("velocity", "position_min"), [(0.0, -0.7), (3.0, -0.6)])
def test_room_for_the_acceleration_is_not_refused(velocity, position_min):
    # 5 % more room than the 2/3 needed; or moving up at 3, which needs only 0.118
    sol = tjd.plan(braking(velocity, position_min))
    assert sol.status == "optimal"
    assert sol.peak["position_min"][0] >= position_min * (1 + 1e-9)
