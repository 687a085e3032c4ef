"""The JSON Schemas in schemas/ are valid 2020-12 schemas and accept/reject the right messages."""

from __future__ import annotations

import base64
import copy
import json
from typing import Any

import pytest

jsonschema = pytest.importorskip("jsonschema")

from tjd import resources, schemas  # noqa: E402
from tjd.errors import TjdError  # noqa: E402

TITLES = {
    "task": "tjd.Task",
    "solution": "tjd.Solution",
    "setpoint": "tjd.Setpoint",
    "status": "tjd.Status",
    "rejected": "tjd.Rejected",
}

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

GOOD: dict[str, list[dict[str, Any]]] = {
    "task": [TASK],
    "solution": [SOLUTION, REJECTED_SOLUTION],
    "setpoint": [SETPOINT],
    "status": [STATUS],
    "rejected": [REJECTED],
}


def _set(message: dict[str, Any], pointer: str, value: Any) -> dict[str, Any]:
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


def _drop(message: dict[str, Any], pointer: str) -> dict[str, Any]:
    out = copy.deepcopy(message)
    parts = pointer.strip("/").split("/")
    node: Any = out
    for part in parts[:-1]:
        node = node[part]
    del node[parts[-1]]
    return out


# --------------------------------------------------------------------------- #
# the files themselves


@pytest.mark.parametrize("name", schemas.SCHEMA_NAMES)
def test_schema_is_valid_2020_12(name: str) -> None:
    schema = schemas.load_schema(name)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$id"] == f"https://tjd.dev/schemas/{name}.schema.json"
    assert schema["title"] == TITLES[name] == schemas.schema_title(name)
    # Foxglove needs an object at the root.
    assert schema["type"] == "object"
    assert schema["description"]
    for key, prop in schema["properties"].items():
        assert "description" in prop, f"{name}: property {key!r} has no description"


def test_schema_names_and_files() -> None:
    assert schemas.SCHEMA_NAMES == ("task", "solution", "setpoint", "status", "rejected")
    for name in schemas.SCHEMA_NAMES:
        path = schemas.schema_path(name)
        assert path.name == f"{name}.schema.json"
        assert path.is_file()
        text = schemas.schema_text(name)
        assert text == path.read_text(encoding="utf-8")
        assert json.loads(text) == schemas.load_schema(name)


def test_load_schema_returns_independent_copies() -> None:
    first = schemas.load_schema("task")
    first["title"] = "mutated"
    first["properties"].clear()
    again = schemas.load_schema("task")
    assert again["title"] == "tjd.Task"
    assert "waypoints" in again["properties"]


def test_unknown_schema_name() -> None:
    with pytest.raises(TjdError, match="unknown schema 'trajectory'"):
        schemas.schema_path("trajectory")
    with pytest.raises(TjdError, match="must be one of task, solution"):
        schemas.validate("trajectory", {})


def test_additional_properties_as_specified() -> None:
    task = schemas.load_schema("task")
    assert task["additionalProperties"] is False
    assert task["properties"]["limits"]["additionalProperties"] is False
    assert task["properties"]["weights"]["additionalProperties"] is False
    assert task["$defs"]["boundaryState"]["additionalProperties"] is False
    assert schemas.load_schema("solution")["additionalProperties"] is False
    assert schemas.load_schema("setpoint")["additionalProperties"] is False
    assert schemas.load_schema("status")["additionalProperties"] is True


def test_required_keys_match_contract() -> None:
    assert set(schemas.load_schema("solution")["required"]) == {
        "task_id",
        "status",
        "error",
        "joints",
        "intervals",
        "knot_times",
        "knots",
        "knot_accelerations",
        "duration",
        "objective",
        "peak",
        "method",
        "iterations",
        "solve_ms",
        "start_stamp_ns",
    }
    assert set(schemas.load_schema("task")["required"]) == {"id", "joints", "waypoints", "limits"}
    assert set(schemas.load_schema("setpoint")["required"]) == set(SETPOINT)
    assert set(schemas.load_schema("status")["required"]) == set(STATUS)
    assert set(schemas.load_schema("rejected")["required"]) == set(REJECTED)


def test_validate_works_without_jsonschema_imported_at_import_time() -> None:
    # tjd.schemas must not import jsonschema at module import (daemon dependency).
    import subprocess
    import sys

    code = (
        "import sys, tjd.schemas as s; "
        "assert 'jsonschema' not in sys.modules, 'imported eagerly'; "
        "s.schema_text('task'); s.load_schema('status'); "
        "assert 'jsonschema' not in sys.modules, 'imported by load'; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# --------------------------------------------------------------------------- #
# good messages


@pytest.mark.parametrize(
    "name, message",
    [(name, msg) for name, msgs in GOOD.items() for msg in msgs],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_examples_validate(name: str, message: dict[str, Any]) -> None:
    schemas.validate(name, message)


def test_task_minimal_and_full_optional() -> None:
    minimal = {
        "id": "x",
        "joints": ["a"],
        "waypoints": [[0], [1.5]],
        "limits": {"velocity": [1], "acceleration": [2]},
    }
    schemas.validate("task", minimal)
    full = dict(
        TASK,
        mode="replace",
        method="ga",
        seed=7,
        start={"velocity": [1, 2, 3], "acceleration": [0, 0, 0]},
        end={"velocity": [0, 0, 0]},
        weights={"jerk": 0},
    )
    schemas.validate("task", full)
    schemas.validate("task", dict(minimal, id="x" * 256))


def test_setpoint_idle_and_infeasible_solution() -> None:
    schemas.validate(
        "setpoint", dict(SETPOINT, task_id=None, t=None, velocity=[0, 0, 0], acceleration=[0, 0, 0])
    )
    infeasible = dict(
        REJECTED_SOLUTION,
        status="infeasible",
        error={
            "code": "infeasible",
            "message": "start velocity exceeds limit",
            "path": "/start/velocity/0",
        },
        method="sqp",
        iterations=0,
        solve_ms=0.2,
    )
    schemas.validate("solution", infeasible)
    unreadable = dict(
        REJECTED_SOLUTION,
        task_id=None,
        joints=None,
        error={"code": "invalid_json", "message": "not JSON", "path": ""},
    )
    schemas.validate("solution", unreadable)
    schemas.validate(
        "solution", dict(SOLUTION, status="feasible", start_stamp_ns=1765000000000000000)
    )
    schemas.validate(
        "solution",
        _set(
            SOLUTION,
            "/peak",
            dict(SOLUTION["peak"], position_min=[0, -10, -20], position_max=[120, 100, 70]),
        ),
    )


def test_status_may_have_extra_fields() -> None:
    schemas.validate(
        "status", dict(STATUS, uptime_s=12.5, state="idle", active_task=None, recording=None)
    )


STREAM_STATUS = dict(
    STATUS,
    lateness_us={
        "last_second": {"samples": 1000, "p50_us": 21.5, "p99_us": 180.0, "max_us": 412.0},
        "since_start": {"samples": 52000, "p50_us": 22.0, "p99_us": 190.0, "max_us": 3972.2},
    },
    setpoints_congested=0,
    congested_links=[],
    scheduling={
        "mode": "auto",
        "policy": "SCHED_FIFO",
        "priority": 40,
        "cpu": None,
        "switch_interval_us": 100.0,
        "reason": "permitted by the OS",
    },
)


def test_status_stream_fields() -> None:
    schemas.validate("status", STREAM_STATUS)
    for bad in (
        dict(STREAM_STATUS, scheduling=dict(STREAM_STATUS["scheduling"], policy="SCHED_RR")),
        dict(
            STREAM_STATUS, lateness_us={"last_second": STREAM_STATUS["lateness_us"]["last_second"]}
        ),
        dict(STREAM_STATUS, setpoints_congested=-1),
        dict(STREAM_STATUS, congested_links=[7447]),
    ):
        with pytest.raises(jsonschema.ValidationError):
            schemas.validate("status", bad)


# --------------------------------------------------------------------------- #
# broken messages


BAD_TASKS = [
    ("missing id", _drop(TASK, "/id")),
    ("missing limits", _drop(TASK, "/limits")),
    ("missing velocity limit", _drop(TASK, "/limits/velocity")),
    ("extra root key", dict(TASK, speed=3)),
    ("extra limits key", _set(TASK, "/limits/torque", [1, 2, 3])),
    ("extra weights key", _set(TASK, "/weights/energy", 1.0)),
    ("extra start key", dict(TASK, start={"velocity": [0, 0, 0], "position": [0, 0, 0]})),
    ("empty id", dict(TASK, id="")),
    ("long id", dict(TASK, id="x" * 257)),
    ("id not string", dict(TASK, id=42)),
    ("no joints", dict(TASK, joints=[])),
    ("duplicate joints", dict(TASK, joints=["j1", "j1", "j3"])),
    ("empty joint name", dict(TASK, joints=["j1", "", "j3"])),
    ("one waypoint", dict(TASK, waypoints=[[0, 0, 0]])),
    ("empty waypoint row", dict(TASK, waypoints=[[0, 0, 0], []])),
    ("string in waypoint", _set(TASK, "/waypoints/1/2", "20")),
    ("bool in waypoint", _set(TASK, "/waypoints/1/2", True)),
    ("zero velocity", _set(TASK, "/limits/velocity/1", 0)),
    ("negative acceleration", _set(TASK, "/limits/acceleration/0", -1)),
    ("zero jerk", _set(TASK, "/limits/jerk/2", 0)),
    ("negative weight", _set(TASK, "/weights/time", -0.1)),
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
    ("missing key", _drop(SOLUTION, "/knot_accelerations")),
    ("extra key", dict(SOLUTION, cost=1.0)),
    ("optimal with error", dict(SOLUTION, error={"code": "internal", "message": "x", "path": ""})),
    ("optimal without intervals", dict(SOLUTION, intervals=None)),
    ("rejected without error", dict(REJECTED_SOLUTION, error=None)),
    ("infeasible without error", dict(REJECTED_SOLUTION, status="infeasible", error=None)),
    ("rejected with trajectory", dict(REJECTED_SOLUTION, intervals=[1.0, 1.0, 1.0])),
    ("unknown error code", _set(REJECTED_SOLUTION, "/error/code", "bad_request")),
    ("error missing path", _drop(REJECTED_SOLUTION, "/error/path")),
    ("error extra key", _set(REJECTED_SOLUTION, "/error/detail", "x")),
    ("peak missing jerk", _drop(SOLUTION, "/peak/jerk")),
    ("peak extra key", _set(SOLUTION, "/peak/torque", [1, 2, 3])),
    ("non-integer iterations", dict(SOLUTION, iterations=1.5)),
    ("string start stamp", dict(SOLUTION, start_stamp_ns="now")),
    ("negative interval", _set(SOLUTION, "/intervals/0", -0.5)),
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
    ("setpoint", "missing t", _drop(SETPOINT, "/t")),
    ("setpoint", "extra key", dict(SETPOINT, jerk=[0, 0, 0])),
    ("setpoint", "string in position", _set(SETPOINT, "/position/0", "1")),
    ("status", "wrong state", dict(STATUS, state="running")),
    ("status", "missing version", _drop(STATUS, "/version")),
    ("status", "negative queued", dict(STATUS, queued=-1)),
    ("status", "negative lateness", dict(STATUS, max_lateness_us=-3.0)),
    ("status", "recording number", dict(STATUS, recording=3)),
    ("rejected", "missing key", _drop(REJECTED, "/key")),
    ("rejected", "not base64", dict(REJECTED, payload_base64="{not json")),
    ("rejected", "unknown code", _set(REJECTED, "/error/code", "garbage")),
    ("rejected", "error missing message", _drop(REJECTED, "/error/message")),
]


@pytest.mark.parametrize(
    "name, message", [(n, m) for n, _, m in BAD_OTHERS], ids=[f"{n}-{d}" for n, d, _ in BAD_OTHERS]
)
def test_bad_other_messages_fail(name: str, message: Any) -> None:
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate(name, message)


def test_installed_copy_is_preferred_and_missing_files_reported(tmp_path, monkeypatch) -> None:
    import shutil

    installed = tmp_path / "_schemas"
    shutil.copytree(schemas.schema_dir(), installed)
    (installed / "status.schema.json").write_text(
        json.dumps(dict(schemas.load_schema("status"), description="installed copy"))
    )

    def reset() -> None:
        for fn in (schemas.schema_text, schemas._parsed, schemas._validator):
            fn.cache_clear()

    package = tmp_path / "tjd"  # an installed package: its _schemas/ beside it, no ../schemas/
    package.mkdir()
    shutil.move(str(installed), package / "_schemas")
    reset()
    try:
        monkeypatch.setattr(resources, "_PACKAGE_DIR", package)
        assert schemas.schema_dir() == package / "_schemas"
        assert schemas.load_schema("status")["description"] == "installed copy"
        reset()
        monkeypatch.setattr(resources, "_PACKAGE_DIR", tmp_path / "nowhere")
        with pytest.raises(
            schemas.SchemaNotFoundError, match=r"schemas/task\.schema\.json not found"
        ):
            schemas.schema_path("task")
    finally:
        monkeypatch.undo()
        reset()
    assert schemas.load_schema("status")["description"] != "installed copy"
