"""tjd.core.task validation agrees with schemas/task.schema.json.

Anything the schema rejects, Task.from_dict rejects too; anything the schema
accepts is either accepted or rejected only by a rule the schema cannot
express (per-joint lengths, value rules, caps).
"""

from __future__ import annotations

import copy

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

jsonschema = pytest.importorskip("jsonschema")

from conftest import PAPER_TASK  # noqa: E402

from tjd import InputError, Task  # noqa: E402
from tjd.schemas import load_schema  # noqa: E402

VALIDATOR = jsonschema.Draft202012Validator(load_schema("task"))

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(-10, 10, allow_nan=False),
    st.text(max_size=3),
    st.just([]),
    st.just({}),
)


def mutations():
    # every key the contract knows, and one it does not
    keys = [*sorted(load_schema("task")["properties"]), "bogus"]
    paths = [
        ("limits", "velocity"),
        ("limits", "jerk"),
        ("weights", "time"),
        ("start", "velocity"),
        ("limits", "extra"),
    ]
    return st.one_of(
        st.tuples(st.just("set"), st.sampled_from(keys), scalars),
        st.tuples(st.just("del"), st.sampled_from(keys), st.none()),
        st.tuples(st.just("nested"), st.sampled_from(paths), scalars),
        st.tuples(st.just("cell"), st.tuples(st.integers(0, 3), st.integers(0, 2)), scalars),
    )


def apply(data, mutation):
    kind, where, value = mutation
    if kind == "set":
        data[where] = value
    elif kind == "del":
        data.pop(where, None)
    elif kind == "nested":
        outer, inner = where
        if not isinstance(data.get(outer), dict):
            data[outer] = {}
        data[outer][inner] = value
    elif isinstance(data.get("waypoints"), list) and len(data["waypoints"]) > where[0]:
        row = data["waypoints"][where[0]]
        if isinstance(row, list) and len(row) > where[1]:
            row[where[1]] = value
    return data


# Edges the generated cases may or may not reach: hypothesis mixes constants from
# every loaded module into its choices, so even derandomized runs differ between
# a full run and this file alone. Explicit examples run first, every time.
EDGES = [
    [("set", "seed", 0)],
    [("set", "seed", 0.0)],
    [("set", "seed", 7.0)],
    [("set", "seed", 1.5)],
    [("set", "seed", -1.0)],
    [("set", "seed", True)],
    [("set", "seed", 1e300)],
    [("set", "seed", float("inf"))],
    [("set", "budget_ms", 0)],
    [("set", "min_interval", -0.0)],
    [("nested", ("weights", "time"), 0.0)],
    [("cell", (1, 2), True)],
    [("del", "limits", None)],
    [("set", "bogus", None)],
    [("set", "free_knots", 2)],
    [("set", "free_knots", -1)],
    [("set", "free_knots", 1.5)],
    [("set", "free_knots", True)],
    [("set", "free_knots", 2.0)],
]


def _with_edges(test):
    for edge in EDGES:
        test = example(edge)(test)
    return test


@_with_edges
@settings(max_examples=400, derandomize=True, deadline=None, database=None)
@given(st.lists(mutations(), min_size=1, max_size=3))
def test_schema_and_validation_agree(mutations_list):
    data = copy.deepcopy(PAPER_TASK)
    for mutation in mutations_list:
        data = apply(data, mutation)
    schema_ok = VALIDATOR.is_valid(data)
    try:
        Task.from_dict(data)
        ours_ok, code = True, None
    except InputError as exc:
        ours_ok, code = False, exc.code
    if not schema_ok:
        assert not ours_ok, f"schema rejects but tjd accepts {data}"
    elif not ours_ok:
        # Only rules outside the schema's reach may reject a schema-valid task.
        assert code in ("invalid_value", "too_large", "invalid_task"), code
        if code == "invalid_task":
            # per-joint array lengths are the one structural rule the schema lacks
            with pytest.raises(InputError, match="entries"):
                Task.from_dict(data)


def test_paper_task_is_schema_valid_and_complete_form_too():
    assert VALIDATOR.is_valid(PAPER_TASK)
    assert VALIDATOR.is_valid(Task.from_dict(PAPER_TASK).to_dict())


def test_integral_seed_is_the_integer_it_is():
    # JSON has one number type; JSON Schema's "integer" is any number with a zero
    # fractional part, so a client writing 0.0 means the integer 0.
    for value, want in ((0.0, 0), (7.0, 7), (3, 3)):
        data = {**copy.deepcopy(PAPER_TASK), "seed": value}
        assert VALIDATOR.is_valid(data)
        seed = Task.from_dict(data).seed
        assert seed == want and type(seed) is int
    for value in (1.5, -1.0, -1, True, float("nan"), "3"):
        data = {**copy.deepcopy(PAPER_TASK), "seed": value}
        with pytest.raises(InputError, match="non-negative integer") as err:
            Task.from_dict(data)
        assert err.value.path == "/seed" and not VALIDATOR.is_valid(data)
