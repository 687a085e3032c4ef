"""One decode path (tjd.core.decode): the daemon's intake and plan_payload read a task alike."""

from __future__ import annotations

import json
from unittest import mock

import pytest

import tjd
from tjd import resources
from tjd.config.loader import DAEMON_MAX_BUDGET_MS, Config
from tjd.core.decode import decode_task, task_id_of
from tjd.core.solution import SolutionStatus
from tjd.core.task import MAX_BUDGET_MS, MAX_ID_LENGTH, Task, TaskDefaults
from tjd.errors import ErrorCode

TASK = {
    "id": "d1",
    "joints": ["a"],
    "waypoints": [[0], [1]],
    "limits": {"velocity": [1], "acceleration": [2]},
}


def encode(obj: object) -> bytes:
    return json.dumps(obj).encode()


def test_a_valid_task_decodes_to_a_task() -> None:
    got = decode_task(encode(TASK))
    assert isinstance(got.task, Task) and got.rejection is None
    assert got.value == TASK and got.task_id == "d1" and got.method == "sqp"


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (b"{broken", ErrorCode.INVALID_JSON),
        (b"\xff\xfe{}", ErrorCode.INVALID_JSON),
        (b"[" * 900, ErrorCode.INVALID_JSON),
        (b'{"id": "x", "pad": "' + b"x" * 2000 + b'"}', ErrorCode.TOO_LARGE),
    ],
)
def test_an_unreadable_payload_is_rejected_with_no_value(payload: bytes, code: ErrorCode) -> None:
    got = decode_task(payload, TaskDefaults(max_payload_bytes=1000))
    assert got.task is None and got.value is None and got.task_id is None
    assert got.rejection is not None and got.rejection.status is SolutionStatus.REJECTED
    assert got.rejection.error is not None and got.rejection.error["code"] == code


def test_an_invalid_task_echoes_its_id_only_when_the_id_is_valid() -> None:
    bad = {**TASK, "limits": {"velocity": [-1], "acceleration": [2]}}
    got = decode_task(encode(bad))
    assert got.rejection is not None and got.rejection.task_id == "d1"
    assert got.rejection.error == {
        "code": "invalid_value",
        "message": got.rejection.error["message"],
        "path": "/limits/velocity/0",
    }
    for tid in ("", "x" * (MAX_ID_LENGTH + 1), 7):
        got = decode_task(encode({**bad, "id": tid}))
        assert got.rejection is not None and got.rejection.task_id is None, tid
    assert task_id_of({"id": "x" * MAX_ID_LENGTH}) == "x" * MAX_ID_LENGTH
    assert task_id_of(["id"]) is None


def test_a_validator_bug_is_an_internal_rejection_not_an_exception() -> None:
    with mock.patch.object(Task, "from_dict", side_effect=KeyError("boom")):
        got = decode_task(encode(TASK))
    assert got.task is None and isinstance(got.failure, KeyError)
    assert got.rejection is not None and got.rejection.task_id == "d1"
    assert got.rejection.error is not None and got.rejection.error["code"] == "internal"
    assert got.rejection.error["message"] == "task validation failed: KeyError: 'boom'"


def test_plan_payload_rejects_as_decode_task_plus_method_and_solve_ms() -> None:
    bad = encode({**TASK, "method": "ga", "waypoints": [[0]]})
    own = decode_task(bad).rejection
    sol = tjd.plan_payload(bad)
    assert own is not None and own.method is None and own.solve_ms is None
    assert (sol.task_id, sol.status, sol.error) == (own.task_id, own.status, own.error)
    assert sol.method == "ga" and sol.solve_ms is not None and sol.solve_ms >= 0
    assert tjd.plan_payload(encode(TASK)).ok


def test_the_id_rule_is_the_schemas() -> None:
    schema = json.loads(resources.schema_file("task").read_text())
    assert schema["properties"]["id"]["maxLength"] == MAX_ID_LENGTH


def test_daemon_defaults_come_from_the_core_but_its_budget_cap() -> None:
    core, daemon = TaskDefaults(), Config().task_defaults()
    for name in ("method", "budget_ms", "weight_time", "weight_jerk", "min_interval"):
        assert getattr(daemon, name) == getattr(core, name), name
    for name in ("max_joints", "max_waypoints", "max_payload_bytes", "free_knots", "max_knots"):
        assert getattr(daemon, name) == getattr(core, name), name
    assert core.max_budget_ms == MAX_BUDGET_MS == 10_000.0
    assert daemon.max_budget_ms == DAEMON_MAX_BUDGET_MS == 2000.0
