"""Task validation: one test per rule, asserting the error code and JSON pointer."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import PAPER_TASK

from tjd import InputError, Task, TaskDefaults
from tjd.core.planner import plan_payload


def task(**changes):
    data = copy.deepcopy(PAPER_TASK)
    for key, value in changes.items():
        data[key] = value
    return data


def rejects(data, code, path, defaults=None):
    with pytest.raises(InputError) as info:
        Task.from_dict(data, defaults)
    assert (info.value.code, info.value.path) == (code, path), info.value.message
    return info.value


def test_paper_task_reads_with_defaults_filled():
    t = Task.from_dict(PAPER_TASK)
    assert t.waypoints.shape == (4, 3)
    assert t.method == "sqp" and t.mode == "queue"
    assert t.rests_at_ends
    round_trip = Task.from_dict(t.to_dict())
    assert round_trip.to_dict() == t.to_dict()


def test_defaults_come_from_settings():
    data = copy.deepcopy(PAPER_TASK)
    del data["weights"], data["min_interval"], data["budget_ms"]
    t = Task.from_dict(data, TaskDefaults(weight_jerk=0.3, min_interval=0.2, budget_ms=42.0))
    assert (t.weights.jerk, t.min_interval, t.budget_ms) == (0.3, 0.2, 42.0)


@pytest.mark.parametrize(
    "data, code, path",
    [
        ([], "invalid_task", ""),
        (task(extra=1), "invalid_task", "/extra"),
        ({k: v for k, v in PAPER_TASK.items() if k != "limits"}, "invalid_task", ""),
        (task(id=7), "invalid_task", "/id"),
        (task(id=""), "invalid_task", "/id"),
        (task(id="x" * 257), "invalid_task", "/id"),
        (task(joints="j1"), "invalid_task", "/joints"),
        (task(joints=[]), "invalid_task", "/joints"),
        (task(joints=["j1", "j2", 3]), "invalid_task", "/joints/2"),
        (task(joints=["j1", "j2", "j1"]), "invalid_value", "/joints/2"),
        (task(waypoints=[[0, 0, 0]]), "invalid_task", "/waypoints"),
        (task(waypoints=[[0, 0, 0], [1, 1]]), "invalid_task", "/waypoints/1"),
        (task(waypoints=[[0, 0, 0], [1, "a", 1]]), "invalid_task", "/waypoints/1/1"),
        (task(waypoints=[[0, 0, 0], [1, True, 1]]), "invalid_task", "/waypoints/1/1"),
        (task(waypoints=[[0, 0, 0], [1, math.nan, 1]]), "invalid_value", "/waypoints/1/1"),
        (task(waypoints=[[0, 0, math.inf], [1, 1, 1]]), "invalid_value", "/waypoints/0/2"),
        (task(limits={"velocity": [1, 1, 1]}), "invalid_task", "/limits"),
        (
            task(limits={"velocity": [1, 1, 1], "acceleration": [1, 1, 1], "snap": [1, 1, 1]}),
            "invalid_task",
            "/limits/snap",
        ),
        (
            task(limits={"velocity": [1, 0, 1], "acceleration": [1, 1, 1]}),
            "invalid_value",
            "/limits/velocity/1",
        ),
        (
            task(limits={"velocity": [1, 1, 1], "acceleration": [1, 1, -2]}),
            "invalid_value",
            "/limits/acceleration/2",
        ),
        (
            task(limits={"velocity": [1, 1, 1], "acceleration": [1, 1, 1], "jerk": [1, 1]}),
            "invalid_task",
            "/limits/jerk",
        ),
        (
            task(
                limits={"velocity": [1, 1, 1], "acceleration": [1, 1, 1], "jerk": [1, math.inf, 1]}
            ),
            "invalid_value",
            "/limits/jerk/1",
        ),
        (task(weights={"time": -1}), "invalid_value", "/weights/time"),
        (task(weights={"time": 0, "jerk": 0}), "invalid_value", "/weights"),
        (task(weights={"time": 0, "jerk": 1}), "invalid_value", "/weights/time"),
        (task(weights={"speed": 1}), "invalid_task", "/weights/speed"),
        (task(min_interval=0), "invalid_value", "/min_interval"),
        (task(min_interval="1"), "invalid_task", "/min_interval"),
        (task(method="newton"), "invalid_task", "/method"),
        (task(mode="now"), "invalid_task", "/mode"),
        (task(budget_ms=-5), "invalid_value", "/budget_ms"),
        (task(budget_ms=1e9), "invalid_value", "/budget_ms"),
        (task(start={"velocity": [0, 0]}), "invalid_task", "/start/velocity"),
        (task(start={"jerk": [0, 0, 0]}), "invalid_task", "/start/jerk"),
        (task(end={"acceleration": [0, math.nan, 0]}), "invalid_value", "/end/acceleration/1"),
        (task(seed=-1), "invalid_task", "/seed"),
        (task(seed=1.5), "invalid_task", "/seed"),
    ],
)
def test_rule(data, code, path):
    rejects(data, code, path)


def test_position_limits_order_and_waypoints_inside():
    lim = dict(PAPER_TASK["limits"], position_min=[-170, -120, -170], position_max=[170, 120, 170])
    Task.from_dict(task(limits=lim))
    bad_order = dict(lim, position_min=[-170, 130, -170])
    err = rejects(task(limits=bad_order), "invalid_value", "/limits/position_max/1")
    assert "j2" in err.message
    outside = dict(lim, position_max=[170, 120, 60])
    err = rejects(task(limits=outside), "invalid_value", "/waypoints/3/2")
    assert "j3" in err.message and "70" in err.message


def test_size_caps():
    rejects(task(), "too_large", "/joints", TaskDefaults(max_joints=2))
    rejects(task(), "too_large", "/waypoints", TaskDefaults(max_waypoints=3))


def test_messages_name_value_and_rule():
    err = rejects(
        task(limits={"velocity": [1, -3, 1], "acceleration": [1, 1, 1]}),
        "invalid_value",
        "/limits/velocity/1",
    )
    assert "-3" in err.message and "> 0" in err.message


@pytest.mark.parametrize(
    "payload, code",
    [
        (b"{not json", "invalid_json"),
        (b"\xff\xfe", "invalid_json"),
        (b"[" * 100_000 + b"]" * 100_000, "invalid_json"),
        (b"[1, 2]", "invalid_task"),
        (
            b'{"id": "x", "joints": ["a"], "waypoints": [[0], [1'
            + b"0" * 400
            + b']], "limits": {"velocity": [1], "acceleration": [1]}}',
            "invalid_value",
        ),
        (
            b'{"id": "x", "joints": ["a"], "waypoints": [[0], [1'
            + b"0" * 5000
            + b']], "limits": {"velocity": [1], "acceleration": [1]}}',
            "invalid_json",
        ),
        (b'{"id": "x"}', "invalid_task"),
        (
            b'{"id": "x", "joints": ["a"], "waypoints": [[0], [NaN]], '
            b'"limits": {"velocity": [1], "acceleration": [1]}}',
            "invalid_value",
        ),
    ],
)
def test_plan_payload_rejects_without_raising(payload, code):
    sol = plan_payload(payload)
    assert sol.status == "rejected"
    assert sol.error["code"] == code
    assert sol.intervals is None


def test_plan_payload_too_large_and_keeps_task_id():
    sol = plan_payload(
        b'{"id": "big", "pad": "' + b"x" * 2000 + b'"}', TaskDefaults(max_payload_bytes=1000)
    )
    assert sol.error["code"] == "too_large" and sol.task_id is None
    sol = plan_payload(b'{"id": "named", "joints": [], "waypoints": [], "limits": {}}')
    assert sol.task_id == "named" and sol.error["path"] == "/joints"


def test_waypoints_array_shape():
    t = Task.from_dict(task(waypoints=[[0, 0, 0], [1, 2, 3]]))
    assert isinstance(t.waypoints, np.ndarray) and t.waypoints.dtype == float


def test_joint_names_short_and_plain():
    from tjd.core.task import MAX_JOINT_NAME_LENGTH

    ok = task()
    ok["joints"] = ["a" * MAX_JOINT_NAME_LENGTH, "arm/shoulder_pan-1.x:y", "j3"]
    assert Task.from_dict(ok).joints[0] == "a" * 64
    for bad in ("a" * 65, "x" * 4096, "sp ace", "jöint", "semi;colon", "new\nline"):
        t = task()
        t["joints"] = ["j1", bad, "j3"]
        err = rejects(t, "invalid_value", "/joints/1")
        assert (
            "must be 1 to 64 characters of A-Z a-z 0-9 _ - . / :" in err.message
            and f"({len(bad)} characters)" in err.message
        )


def test_joints_times_stream_rate_capped():
    from tjd.core.task import MAX_JOINT_SAMPLES_PER_S

    t = task()  # 3 joints
    assert Task.from_dict(t, TaskDefaults(rate_hz=MAX_JOINT_SAMPLES_PER_S / 3)).n_joints == 3
    err = rejects(t, "too_large", "/joints", TaskDefaults(rate_hz=MAX_JOINT_SAMPLES_PER_S / 2))
    assert "3 joints x stream.rate_hz 8000 = 24000 joint samples/s exceed the 16000" in err.message
    assert "at most 2 joints at this rate" in err.message
    assert Task.from_dict(t, TaskDefaults()).n_joints == 3  # planning only: no stream, no cap
