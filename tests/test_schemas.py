"""The JSON Schemas in schemas/ are valid 2020-12 schemas and accept the right messages
(those they must reject: test_schemas_bad_messages.py)."""

from __future__ import annotations

import json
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
)
from tjd import resources, schemas  # noqa: E402
from tjd.errors import TjdError  # noqa: E402

TITLES = {
    "task": "tjd.Task",
    "solution": "tjd.Solution",
    "setpoint": "tjd.Setpoint",
    "status": "tjd.Status",
    "rejected": "tjd.Rejected",
}

GOOD: dict[str, list[dict[str, Any]]] = {
    "task": [TASK],
    "solution": [SOLUTION, REJECTED_SOLUTION],
    "setpoint": [SETPOINT],
    "status": [STATUS],
    "rejected": [REJECTED],
}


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
        with_value(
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
