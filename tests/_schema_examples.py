"""The wire contract's example messages (docs/contracts.md), one per schema in schemas/, and
copies of them with one value changed or removed: shared by test_schemas.py and
test_schemas_bad_messages.py."""

from __future__ import annotations

import base64
import copy
from typing import Any

# docs/contracts.md examples (the setpoint's "..." filled in).
TASK = {
    "id": "pick-42",
    "joints": ["j1", "j2", "j3"],
    "waypoints": [[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]],
    "limits": {
        "velocity": [100, 95, 100],
        "acceleration": [70, 75, 75],
        "jerk": [400, 400, 400],
        "position_min": [-170, -120, -170],
        "position_max": [170, 120, 170],
    },
    "weights": {"time": 1.0, "jerk": 0.02},
    "min_interval": 0.01,
    "method": "sqp",
    "budget_ms": 100,
    "mode": "queue",
}

SOLUTION = {
    "task_id": "pick-42",
    "status": "optimal",
    "error": None,
    "joints": ["j1", "j2", "j3"],
    "intervals": [0.761, 1.9649, 1.8686, 1.6248, 1.031],
    "knot_times": [0, 0.761, 2.7259, 4.5945, 6.2193, 7.2503],
    "knots": [
        [120, -10, 0],
        [118.716, -4.986, -1.937],
        [90, 60, -20],
        [45, 40, 30],
        [4.451, 91.745, 66.616],
        [0, 100, 70],
    ],
    "knot_accelerations": [
        [0, 0, 0],
        [-10.1, 25.3, -7.4],
        [-20.5, 12.0, 5.2],
        [3.3, -40.1, 20.0],
        [15.0, -30.2, -12.1],
        [0, 0, 0],
    ],
    "duration": 7.2503,
    "objective": 9.6671,
    "peak": {
        "velocity": [29.474, 42.776, 33.979],
        "acceleration": [25.123, 64.291, 35.385],
        "jerk": [24.368, 68.249, 28.222],
    },
    "method": "sqp",
    "iterations": 17,
    "solve_ms": 0.9,
    "start_stamp_ns": None,
}

REJECTED_SOLUTION = {
    "task_id": "pick-42",
    "status": "rejected",
    "error": {
        "code": "invalid_value",
        "message": "must be > 0, got -1.0",
        "path": "/limits/velocity/1",
    },
    "joints": ["j1", "j2", "j3"],
    "intervals": None,
    "knot_times": None,
    "knots": None,
    "knot_accelerations": None,
    "duration": None,
    "objective": None,
    "peak": None,
    "method": None,
    "iterations": None,
    "solve_ms": None,
    "start_stamp_ns": None,
}

SETPOINT = {
    "seq": 1234,
    "stamp_ns": 1765000000000000000,
    "task_id": "pick-42",
    "t": 0.124,
    "joints": ["j1", "j2", "j3"],
    "position": [119.9, -9.8, -0.1],
    "velocity": [-1.5, 3.0, -1.1],
    "acceleration": [-12.0, 24.1, -9.0],
}

STATUS = {
    "stamp_ns": 1765000000000000000,
    "state": "moving",
    "active_task": "pick-42",
    "queued": 1,
    "tasks_received": 3,
    "tasks_rejected": 1,
    "tasks_completed": 1,
    "setpoints_published": 12345,
    "deadline_misses": 0,
    "max_lateness_us": 412.5,
    "recording": "/var/lib/tjd/recordings/tjd-20261212T132700Z.mcap",
    "recording_error": None,
    "version": "0.1.0",
}

REJECTED = {
    "stamp_ns": 1765000000000000000,
    "key": "tjd/arm/task",
    "payload_base64": base64.b64encode(b"{not json").decode("ascii"),
    "error": {"code": "invalid_json", "message": "Expecting property name at char 1", "path": ""},
}


def with_value(message: dict[str, Any], pointer: str, value: Any) -> dict[str, Any]:
    """A deep copy of ``message`` with the JSON pointer ``pointer`` set to ``value``."""
    out = copy.deepcopy(message)
    parts = pointer.strip("/").split("/")
    node: Any = out
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


def without(message: dict[str, Any], pointer: str) -> dict[str, Any]:
    """A deep copy of ``message`` without the member at the JSON pointer ``pointer``."""
    out = copy.deepcopy(message)
    parts = pointer.strip("/").split("/")
    node: Any = out
    for part in parts[:-1]:
        node = node[part]
    del node[parts[-1]]
    return out
