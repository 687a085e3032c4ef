"""The bad-input fuzz's payloads (test_bad_input.py): hypothesis strategies of task payloads,
each a :class:`Case` that knows the verdict the wire contract (docs/contracts.md) gives it,
and a hand-built case of every category, so that coverage does not rest on what hypothesis
happens to draw."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from typing import Any

from hypothesis import example
from hypothesis import strategies as st

from tests.integration._support import quick_task

MAX_PAYLOAD = 20_000
MAX_WAYPOINTS = 200
MAX_JOINTS = 32  # the default planner.max_joints
HOME = [0.0, 0.0]


@dataclass(frozen=True)
class Case:
    """One payload and the verdicts it must get (code None: planned, optimal or feasible)."""

    category: str
    payload: bytes
    task_code: str | None  # on <prefix>/task
    plan_code: str | None  # on <prefix>/plan
    task_id: str | None


def _encode(obj: Any, ascii_only: bool) -> bytes:
    return json.dumps(obj, ensure_ascii=ascii_only, separators=(",", ":")).encode("utf-8")


ids = st.text(min_size=1, max_size=40)  # any code points but surrogates: unicode ids
coords = st.floats(-8.0, 8.0, allow_nan=False).filter(lambda x: abs(x) >= 1.0)


def base_task(task_id: str, via: list[float]) -> dict[str, Any]:
    """A valid queue task that starts and ends at HOME (so accepted tasks chain)."""
    return quick_task(task_id, [HOME, via, HOME])


@st.composite
def valid_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    ascii_only = draw(st.booleans())
    kind = "valid-unicode-id"
    if (
        draw(st.integers(0, 4)) == 0
    ):  # a lone surrogate: legal in JSON text (as an escape), not in UTF-8
        tid = tid[:39] + "\ud83d"
        ascii_only, kind = True, "valid-unicode-id/surrogate"
    task = base_task(tid, [draw(coords), draw(coords)])
    return Case(kind, _encode(task, ascii_only), None, None, tid)


@st.composite
def mismatch_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    start = [draw(st.floats(10.0, 40.0)), draw(st.floats(-40.0, -10.0))]
    task = quick_task(tid, [start, HOME])
    # Valid, but not where the robot is: only execution refuses it.
    return Case("start-mismatch", _encode(task, True), "start_mismatch", None, tid)


@st.composite
def broken_json_cases(draw: st.DrawFn) -> Case:
    text = _encode(base_task(draw(ids), [2.0, 3.0]), False)
    kind = draw(st.sampled_from(["prefix", "bad-utf8", "trailing", "single-quotes", "binary"]))
    if kind == "prefix":  # a strict prefix of an object never closes it
        payload = text[: draw(st.integers(0, len(text) - 1))]
    elif kind == "bad-utf8":
        at = draw(st.integers(0, len(text)))
        payload = (
            text[:at]
            + draw(st.sampled_from([b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\x80"]))
            + text[at:]
        )
    elif kind == "trailing":
        payload = text + draw(st.sampled_from([b"}", b"x", b",", b"{}", b"]"]))
    elif kind == "single-quotes":
        payload = text.replace(b'"', b"'")
    else:
        payload = b"\xfe" + draw(st.binary(max_size=200))
    return Case(f"broken-json/{kind}", payload, "invalid_json", "invalid_json", None)


# (mutation, keeps the id readable) -> all give invalid_task
WRONG_TYPES: list[tuple[str, Any, bool]] = [
    ("id", 5, False),
    ("id", None, False),
    ("id", ["a"], False),
    ("id", {"a": 1}, False),
    ("id", True, False),
    ("id", "", False),
    ("id", "x" * 257, False),
    ("joints", "j1", True),
    ("joints", 3, True),
    ("joints", {"j1": 1}, True),
    ("joints", [1, 2], True),
    ("joints", ["", "j2"], True),
    ("joints", [], True),
    ("waypoints", "abc", True),
    ("waypoints", {"0": [0, 0]}, True),
    ("waypoints", [[0, "x"], [1, 1]], True),
    ("waypoints", [[0, True], [1, 1]], True),
    ("waypoints", [[0, 0]], True),
    ("waypoints", [0, 1], True),
    ("limits", [], True),
    ("limits", "fast", True),
    ("limits", {"velocity": [1, 1]}, True),
    ("limits/velocity", "fast", True),
    ("limits/velocity", [1, "2"], True),
    ("limits/acceleration", [None, 1], True),
    ("limits/tolerance", [1, 1], True),
    ("weights", 3, True),
    ("weights", {"time": "1"}, True),
    ("weights", {"speed": 1}, True),
    ("method", "rrt", True),
    ("method", 1, True),
    ("mode", "now", True),
    ("seed", -1, True),
    ("seed", 1.5, True),
    ("seed", "x", True),
    ("budget_ms", "100", True),
    ("min_interval", [0.1], True),
    ("extra", 1, True),
    ("-limits", None, True),
    ("-joints", None, True),
    ("-id", None, False),
    ("start", {"velocity": 0}, True),
]


def _set(task: dict[str, Any], path: str, value: Any) -> None:
    if path.startswith("-"):
        del task[path[1:]]
        return
    keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split("/")]
    obj: Any = task
    for k in keys[:-1]:
        obj = obj[k]
    obj[keys[-1]] = value


@st.composite
def wrong_type_cases(draw: st.DrawFn) -> Case:
    if draw(st.integers(0, 9)) == 0:  # not an object at all
        payload = json.dumps(
            draw(st.sampled_from([[], [1, 2], 1, -0.5, "task", None, True]))
        ).encode()
        return Case("wrong-type/top-level", payload, "invalid_task", "invalid_task", None)
    tid = draw(ids)
    task = base_task(tid, [2.0, -2.0])
    path, value, keeps_id = draw(st.sampled_from(WRONG_TYPES))
    _set(task, path, copy.deepcopy(value))
    return Case(
        f"wrong-type/{path}",
        _encode(task, False),
        "invalid_task",
        "invalid_task",
        tid if keeps_id else None,
    )


NONFINITE = [b"NaN", b"Infinity", b"-Infinity", b"1e400", b"-1e999"]
NUMERIC_FIELDS = [
    "waypoints/1/0",
    "waypoints/0/1",
    "limits/velocity/1",
    "limits/acceleration/0",
    "limits/jerk/1",
    "limits/position_max/0",
    "weights/time",
    "weights/jerk",
    "min_interval",
    "budget_ms",
]
# Finite values that break a value rule (non-positive limit, waypoint outside the position
# limits, budget over planner.max_budget_ms, position_max <= position_min, negative weight).
BAD_VALUES: list[tuple[str, Any]] = [
    ("limits/velocity/0", 0),
    ("limits/acceleration/1", -5.0),
    ("limits/jerk/0", -1e-9),
    ("waypoints/1/1", 95.0),
    ("waypoints/2/0", -90.5),
    ("budget_ms", 1e6),
    ("budget_ms", 0),
    ("min_interval", -0.1),
    ("limits/position_max/1", -95.0),
    ("weights/time", -1.0),
    ("weights/time", 0),
    ("weights/jerk", -0.5),
]


@st.composite
def nonfinite_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    task = base_task(tid, [2.0, -2.0])
    if draw(st.booleans()):
        path = draw(st.sampled_from(NUMERIC_FIELDS))
        _set(task, path, "__NONFINITE__")
        payload = _encode(task, False).replace(b'"__NONFINITE__"', draw(st.sampled_from(NONFINITE)))
        return Case(f"nonfinite/{path}", payload, "invalid_value", "invalid_value", tid)
    path, value = draw(st.sampled_from(BAD_VALUES))
    _set(task, path, value)
    return Case(f"bad-value/{path}", _encode(task, False), "invalid_value", "invalid_value", tid)


@st.composite
def huge_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    kind = draw(st.sampled_from(["bytes", "waypoints", "joints"]))
    if kind == "bytes":  # over planner.max_payload_bytes: refused before it is parsed
        rows = draw(st.integers(MAX_PAYLOAD // 8, MAX_PAYLOAD // 3))
        task = quick_task(tid, [[0.0, 0.0]] * rows)
        payload = _encode(task, False)
        assert len(payload) > MAX_PAYLOAD
        return Case("huge/bytes", payload, "too_large", "too_large", None)
    if kind == "waypoints":  # under the byte cap, over planner.max_waypoints
        rows = draw(st.integers(MAX_WAYPOINTS + 1, 2 * MAX_WAYPOINTS))
        task = quick_task(tid, [[0, 0]] * rows)
        payload = _encode(task, False)
        assert len(payload) <= MAX_PAYLOAD
        return Case("huge/waypoints", payload, "too_large", "too_large", tid)
    task = _joints_task(tid, draw(st.integers(MAX_JOINTS + 1, 60)))
    return Case("huge/joints", _encode(task, False), "too_large", "too_large", tid)


def _joints_task(task_id: str, n: int) -> dict[str, Any]:
    """A minimal task of ``n`` joints (over MAX_JOINTS: too large)."""
    return {
        "id": task_id,
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": [[0] * n, [1] * n],
        "limits": {"velocity": [1] * n, "acceleration": [1] * n},
    }


@st.composite
def deep_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    task = base_task(tid, [2.0, -2.0])
    where = draw(st.sampled_from(["id", "weights", "waypoints/1", "limits/jerk"]))
    brackets = draw(st.sampled_from(["list", "object"]))
    deep = draw(st.booleans())
    if brackets == "list":
        depth = draw(st.integers(2000, 8000) if deep else st.integers(2, 300))
        open_, close = b"[" * depth, b"]" * depth
    else:
        depth = draw(st.integers(1500, 2800) if deep else st.integers(2, 300))
        open_, close = b'{"a":' * depth + b"1", b"}" * depth
    _set(task, where, "__DEEP__")
    payload = _encode(task, False).replace(b'"__DEEP__"', open_ + close)
    assert len(payload) <= MAX_PAYLOAD
    if deep:  # deeper than any JSON decoder will go: unreadable
        return Case(f"deep/{where}/{brackets}", payload, "invalid_json", "invalid_json", None)
    return Case(
        f"nested/{where}/{brackets}",
        payload,
        "invalid_task",
        "invalid_task",
        None if where == "id" else tid,
    )


@st.composite
def duplicate_joint_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    name = draw(st.text(min_size=1, max_size=10))
    task = base_task(tid, [2.0, -2.0])
    task["joints"] = [name, name]
    return Case("duplicate-joints", _encode(task, False), "invalid_value", "invalid_value", tid)


@st.composite
def mismatched_dims_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    task = base_task(tid, [2.0, -2.0])
    field = draw(
        st.sampled_from(
            [
                "waypoints/1",
                "limits/velocity",
                "limits/acceleration",
                "limits/jerk",
                "limits/position_min",
                "joints",
            ]
        )
    )
    n = draw(st.sampled_from([1, 3, 7]))
    if field == "joints":
        task["joints"] = [f"j{i}" for i in range(n)]  # the arrays keep 2 entries
    else:
        _set(task, field, [0.5] * n if field != "limits/position_min" else [-50.0] * n)
    return Case(f"dims/{field}", _encode(task, False), "invalid_task", "invalid_task", tid)


CASES = st.one_of(
    valid_cases(),
    mismatch_cases(),
    broken_json_cases(),
    wrong_type_cases(),
    nonfinite_cases(),
    huge_cases(),
    deep_cases(),
    duplicate_joint_cases(),
    mismatched_dims_cases(),
)
CATEGORIES = {
    "valid-unicode-id",
    "start-mismatch",
    "broken-json",
    "wrong-type",
    "nonfinite",
    "bad-value",
    "huge",
    "deep",
    "nested",
    "duplicate-joints",
    "dims",
}


def _nonfinite(path: str, literal: bytes) -> Case:
    task = base_task("nf", [2.0, -2.0])
    _set(task, path, "__NONFINITE__")
    payload = _encode(task, False).replace(b'"__NONFINITE__"', literal)
    return Case(f"nonfinite/{path}", payload, "invalid_value", "invalid_value", "nf")


def _explicit_cases() -> list[Case]:
    """At least one case of every category (and every huge/deep kind), built by hand:
    what hypothesis happens to generate differs between its versions (6.173 never
    drew 'huge' or 'nonfinite' at derandomize=True), so coverage must not rest on it."""
    bad_value = base_task("bv", [2.0, -2.0])
    _set(bad_value, "limits/velocity/0", 0)
    wrong = base_task("wt", [2.0, -2.0])
    _set(wrong, "seed", 1.5)
    dup = dict(base_task("dup", [2.0, -2.0]), joints=["j", "j"])
    dims = base_task("dims", [2.0, -2.0])
    _set(dims, "limits/velocity", [0.5] * 3)
    many_joints = _joints_task("hj", MAX_JOINTS + 1)
    deep_list = _encode(base_task("dl", [2.0, -2.0]), False).replace(
        b'"dl"', b"[" * 5000 + b"]" * 5000
    )
    nested = _encode(base_task("ns", [2.0, -2.0]), False).replace(
        b'{"time":1.0,"jerk":0.0001}', b'{"a":' * 5 + b"1" + b"}" * 5
    )
    assert b"[[[" in deep_list and b'{"a":{"a":' in nested
    cases = [
        Case(
            "valid-unicode-id",
            _encode(base_task("grüße-✓", [2.0, 3.0]), False),
            None,
            None,
            "grüße-✓",
        ),
        Case(
            "valid-unicode-id/surrogate",
            _encode(base_task("id-\ud83d", [-2.0, 3.0]), True),
            None,
            None,
            "id-\ud83d",
        ),
        Case(
            "start-mismatch",
            _encode(quick_task("sm", [[20.0, -20.0], HOME]), True),
            "start_mismatch",
            None,
            "sm",
        ),
        Case("broken-json/prefix", b'{"id": "x", "joi', "invalid_json", "invalid_json", None),
        Case("broken-json/bad-utf8", b'{"id": "\xff"}', "invalid_json", "invalid_json", None),
        Case("wrong-type/top-level", b"[1, 2]", "invalid_task", "invalid_task", None),
        Case("wrong-type/seed", _encode(wrong, False), "invalid_task", "invalid_task", "wt"),
        _nonfinite("limits/jerk/1", b"NaN"),
        _nonfinite("waypoints/1/0", b"-Infinity"),
        _nonfinite("budget_ms", b"1e400"),
        Case(
            "bad-value/limits/velocity/0",
            _encode(bad_value, False),
            "invalid_value",
            "invalid_value",
            "bv",
        ),
        Case(
            "huge/bytes",
            _encode(quick_task("hb", [[0.0, 0.0]] * (MAX_PAYLOAD // 8)), False),
            "too_large",
            "too_large",
            None,
        ),
        Case(
            "huge/waypoints",
            _encode(quick_task("hw", [[0, 0]] * (MAX_WAYPOINTS + 1)), False),
            "too_large",
            "too_large",
            "hw",
        ),
        Case("huge/joints", _encode(many_joints, False), "too_large", "too_large", "hj"),
        Case("deep/id/list", deep_list, "invalid_json", "invalid_json", None),
        Case("nested/weights/object", nested, "invalid_task", "invalid_task", "ns"),
        Case("duplicate-joints", _encode(dup, False), "invalid_value", "invalid_value", "dup"),
        Case("dims/limits/velocity", _encode(dims, False), "invalid_task", "invalid_task", "dims"),
    ]
    assert {c.category.split("/")[0] for c in cases} == CATEGORIES
    return cases


def with_explicit_cases(test: Any) -> Any:
    """``test`` with every hand-built case as an ``@example``."""
    for case in _explicit_cases():  # hypothesis runs every @example before it generates
        test = example(case)(test)
    return test
