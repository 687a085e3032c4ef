"""The JSON Schemas in schemas/ reject broken messages: one broken value or member each."""

from __future__ import annotations

from typing import Any

import pytest

jsonschema = pytest.importorskip("jsonschema")

from tests._schema_examples import (  # noqa: E402
    REJECTED,
    REJECTED_SOLUTION,
    SETPOINT,
    SOLUTION,
    STATUS,
    TASK,
    with_value,
    without,
)
from tjd import schemas  # noqa: E402

BAD_TASKS = [
    ("missing id", without(TASK, "/id")),
    ("missing limits", without(TASK, "/limits")),
    ("missing velocity limit", without(TASK, "/limits/velocity")),
    ("extra root key", dict(TASK, speed=3)),
    ("extra limits key", with_value(TASK, "/limits/torque", [1, 2, 3])),
    ("extra weights key", with_value(TASK, "/weights/energy", 1.0)),
    ("extra start key", dict(TASK, start={"velocity": [0, 0, 0], "position": [0, 0, 0]})),
    ("empty id", dict(TASK, id="")),
    ("long id", dict(TASK, id="x" * 257)),
    ("id not string", dict(TASK, id=42)),
    ("no joints", dict(TASK, joints=[])),
    ("duplicate joints", dict(TASK, joints=["j1", "j1", "j3"])),
    ("empty joint name", dict(TASK, joints=["j1", "", "j3"])),
    ("one waypoint", dict(TASK, waypoints=[[0, 0, 0]])),
    ("empty waypoint row", dict(TASK, waypoints=[[0, 0, 0], []])),
    ("string in waypoint", with_value(TASK, "/waypoints/1/2", "20")),
    ("bool in waypoint", with_value(TASK, "/waypoints/1/2", True)),
    ("zero velocity", with_value(TASK, "/limits/velocity/1", 0)),
    ("negative acceleration", with_value(TASK, "/limits/acceleration/0", -1)),
    ("zero jerk", with_value(TASK, "/limits/jerk/2", 0)),
    ("negative weight", with_value(TASK, "/weights/time", -0.1)),
    ("zero min_interval", dict(TASK, min_interval=0)),
    ("zero budget", dict(TASK, budget_ms=0)),
    ("wrong method", dict(TASK, method="slsqp")),
    ("wrong mode", dict(TASK, mode="append")),
    ("negative seed", dict(TASK, seed=-1)),
    ("float seed", dict(TASK, seed=1.5)),
    ("not an object", [TASK]),
]


@pytest.mark.parametrize("message", [m for _, m in BAD_TASKS], ids=[n for n, _ in BAD_TASKS])
def test_bad_tasks_fail(message: Any) -> None:
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("task", message)


BAD_SOLUTIONS = [
    ("wrong status", dict(SOLUTION, status="done")),
    ("missing key", without(SOLUTION, "/knot_accelerations")),
    ("extra key", dict(SOLUTION, cost=1.0)),
    ("optimal with error", dict(SOLUTION, error={"code": "internal", "message": "x", "path": ""})),
    ("optimal without intervals", dict(SOLUTION, intervals=None)),
    ("rejected without error", dict(REJECTED_SOLUTION, error=None)),
    ("infeasible without error", dict(REJECTED_SOLUTION, status="infeasible", error=None)),
    ("rejected with trajectory", dict(REJECTED_SOLUTION, intervals=[1.0, 1.0, 1.0])),
    ("unknown error code", with_value(REJECTED_SOLUTION, "/error/code", "bad_request")),
    ("error missing path", without(REJECTED_SOLUTION, "/error/path")),
    ("error extra key", with_value(REJECTED_SOLUTION, "/error/detail", "x")),
    ("peak missing jerk", without(SOLUTION, "/peak/jerk")),
    ("peak extra key", with_value(SOLUTION, "/peak/torque", [1, 2, 3])),
    ("non-integer iterations", dict(SOLUTION, iterations=1.5)),
    ("string start stamp", dict(SOLUTION, start_stamp_ns="now")),
    ("negative interval", with_value(SOLUTION, "/intervals/0", -0.5)),
    ("task_id number", dict(SOLUTION, task_id=42)),
]


@pytest.mark.parametrize(
    "message", [m for _, m in BAD_SOLUTIONS], ids=[n for n, _ in BAD_SOLUTIONS]
)
def test_bad_solutions_fail(message: Any) -> None:
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("solution", message)


BAD_OTHERS = [
    ("setpoint", "negative seq", dict(SETPOINT, seq=-1)),
    ("setpoint", "float stamp", dict(SETPOINT, stamp_ns=1.5)),
    ("setpoint", "missing t", without(SETPOINT, "/t")),
    ("setpoint", "extra key", dict(SETPOINT, jerk=[0, 0, 0])),
    ("setpoint", "string in position", with_value(SETPOINT, "/position/0", "1")),
    ("status", "wrong state", dict(STATUS, state="running")),
    ("status", "missing version", without(STATUS, "/version")),
    ("status", "negative queued", dict(STATUS, queued=-1)),
    ("status", "negative lateness", dict(STATUS, max_lateness_us=-3.0)),
    ("status", "recording number", dict(STATUS, recording=3)),
    ("rejected", "missing key", without(REJECTED, "/key")),
    ("rejected", "not base64", dict(REJECTED, payload_base64="{not json")),
    ("rejected", "unknown code", with_value(REJECTED, "/error/code", "garbage")),
    ("rejected", "error missing message", without(REJECTED, "/error/message")),
]


@pytest.mark.parametrize(
    "name, message", [(n, m) for n, _, m in BAD_OTHERS], ids=[f"{n}-{d}" for n, d, _ in BAD_OTHERS]
)
def test_bad_other_messages_fail(name: str, message: Any) -> None:
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate(name, message)
