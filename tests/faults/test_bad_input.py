"""Bad input: a hypothesis-driven fuzz of task payloads over Zenoh to one daemon.

Every payload goes to ``<prefix>/task`` (put) and to ``<prefix>/plan`` (get).
Each generated case knows the verdict it must get (the oracle is the wire
contract, docs/contracts.md, not the daemon's code): a Solution with that code, the
task id echoed (or null when it could not be read). At the end the Status
counters and the MCAP recording must account for every payload put.
"""

from __future__ import annotations

import base64
import copy
import hashlib
import json
import time
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tests.integration._support import quick_task
from tjd.recording import read_recording, recording_files

pytestmark = pytest.mark.integration

MAX_PAYLOAD = 20_000
MAX_WAYPOINTS = 200
MAX_JOINTS = 32  # the default planner.max_joints
HOME = [0.0, 0.0]
OK = ("optimal", "feasible")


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


def _base(task_id: str, via: list[float]) -> dict[str, Any]:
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
    task = _base(tid, [draw(coords), draw(coords)])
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
    text = _encode(_base(draw(ids), [2.0, 3.0]), False)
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
    task = _base(tid, [2.0, -2.0])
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
    task = _base(tid, [2.0, -2.0])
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
    n = draw(st.integers(MAX_JOINTS + 1, 60))
    task = {
        "id": tid,
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": [[0] * n, [1] * n],
        "limits": {"velocity": [1] * n, "acceleration": [1] * n},
    }
    return Case("huge/joints", _encode(task, False), "too_large", "too_large", tid)


@st.composite
def deep_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    task = _base(tid, [2.0, -2.0])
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
    task = _base(tid, [2.0, -2.0])
    task["joints"] = [name, name]
    return Case("duplicate-joints", _encode(task, False), "invalid_value", "invalid_value", tid)


@st.composite
def mismatched_dims_cases(draw: st.DrawFn) -> Case:
    tid = draw(ids)
    task = _base(tid, [2.0, -2.0])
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
    task = _base("nf", [2.0, -2.0])
    _set(task, path, "__NONFINITE__")
    payload = _encode(task, False).replace(b'"__NONFINITE__"', literal)
    return Case(f"nonfinite/{path}", payload, "invalid_value", "invalid_value", "nf")


def _explicit_cases() -> list[Case]:
    """At least one case of every category (and every huge/deep kind), built by hand:
    what hypothesis happens to generate differs between its versions (6.173 never
    drew 'huge' or 'nonfinite' at derandomize=True), so coverage must not rest on it."""
    bad_value = _base("bv", [2.0, -2.0])
    _set(bad_value, "limits/velocity/0", 0)
    wrong = _base("wt", [2.0, -2.0])
    _set(wrong, "seed", 1.5)
    dup = dict(_base("dup", [2.0, -2.0]), joints=["j", "j"])
    dims = _base("dims", [2.0, -2.0])
    _set(dims, "limits/velocity", [0.5] * 3)
    n = MAX_JOINTS + 1
    many_joints = {
        "id": "hj",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": [[0] * n, [1] * n],
        "limits": {"velocity": [1] * n, "acceleration": [1] * n},
    }
    deep_list = _encode(_base("dl", [2.0, -2.0]), False).replace(b'"dl"', b"[" * 5000 + b"]" * 5000)
    nested = _encode(_base("ns", [2.0, -2.0]), False).replace(
        b'{"time":1.0,"jerk":0.0001}', b'{"a":' * 5 + b"1" + b"}" * 5
    )
    assert b"[[[" in deep_list and b'{"a":{"a":' in nested
    cases = [
        Case(
            "valid-unicode-id", _encode(_base("grüße-✓", [2.0, 3.0]), False), None, None, "grüße-✓"
        ),
        Case(
            "valid-unicode-id/surrogate",
            _encode(_base("id-\ud83d", [-2.0, 3.0]), True),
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


def _with_explicit_cases(test: Any) -> Any:
    for case in _explicit_cases():  # hypothesis runs every @example before it generates
        test = example(case)(test)
    return test


def _readable_object(payload: bytes) -> Any:
    """The decoded payload if it is a JSON object the daemon could read, else None (a /tjd/rejected
    record)."""
    if len(payload) > MAX_PAYLOAD:
        return None
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    return obj if isinstance(obj, dict) else None


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, ensure_ascii=True)


def _check(sol: dict[str, Any], code: str | None, case: Case, where: str) -> None:
    what = f"{where} {case.category} {case.payload[:120]!r}: {json.dumps(sol)[:400]}"
    if code is None:
        assert sol["status"] in OK and sol["error"] is None, what
    else:
        assert sol["status"] == "rejected" and sol["error"]["code"] == code, what
        assert sol["intervals"] is None and sol["knots"] is None, what
    assert sol["task_id"] == case.task_id, what


def test_fuzzed_payloads_all_answered_counted_and_recorded(daemon_factory) -> None:
    d, client = daemon_factory(
        sets=[
            f"planner.max_payload_bytes={MAX_PAYLOAD}",
            f"planner.max_waypoints={MAX_WAYPOINTS}",
            "stream.initial_position=[0,0]",
            "stream.queue_max=100",
            "recording.flush_seconds=0.2",
        ]
    )
    sent: list[Case] = []
    seen_categories: set[str] = set()
    sols = client.subscribe_solutions()

    @_with_explicit_cases
    @settings(
        derandomize=True,
        max_examples=60,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(CASES)
    def one_payload(case: Case) -> None:
        sent.append(case)
        seen_categories.add(case.category.split("/")[0])
        client.put_task(case.payload)
        sol = sols.get(10.0)  # sequential: the next Solution is this payload's
        _check(sol, case.task_code, case, "task")
        try:
            reply = client.plan(case.payload, timeout_s=10.0)
        except Exception as exc:
            raise AssertionError(
                f"plan query unanswered for {case.category} {case.payload[:120]!r}: {exc}"
            ) from exc
        _check(reply, case.plan_code, case, "plan")
        assert d.proc.poll() is None, f"daemon died on {case.category}: {d.log()}"

    one_payload()
    assert seen_categories >= CATEGORIES, (
        f"categories never generated: {CATEGORIES - seen_categories}"
    )
    assert any(c.category == "valid-unicode-id/surrogate" for c in sent)

    # Exactly one Solution per payload put: nothing extra arrives later.
    time.sleep(0.3)  # a late duplicate would be here by now
    extra = sols.drain()
    sols.close()
    assert extra == [], f"{len(extra)} Solutions more than payloads put: {extra[:3]}"

    n_rejected = sum(1 for c in sent if c.task_code is not None)
    st_ = _status_counting(client, len(sent))
    assert st_["tasks_received"] == len(sent), st_
    assert st_["tasks_rejected"] == n_rejected, st_

    # The recording holds one /tjd/task or /tjd/rejected record per payload put.
    client.close()
    assert d.terminate() == 0, d.log()
    files = recording_files(d.recdir)
    assert files, f"no recording in {d.recdir}"
    task_records: list[str] = []
    rejected_records: dict[str, list[tuple[bytes, str]]] = {}
    for f in files:
        rec = read_recording(f)
        assert not rec.recovered and rec.undecodable == 0, rec.describe()
        task_records += [_canonical(m) for _, _, m in rec.by_topic("/tjd/task")]
        for _, _, m in rec.by_topic("/tjd/rejected"):
            # Long payloads are recorded as their first bytes, size and sha256: compare by digest.
            kept = base64.b64decode(m["payload_base64"])
            assert (
                kept == b"" or m["truncated"] or hashlib.sha256(kept).hexdigest() == m["sha256"]
            ), m
            rejected_records.setdefault(m["key"], []).append(
                (m["sha256"], m["size_bytes"], m["error"]["code"])
            )
    expected_tasks, expected_rejected = [], []
    for c in sent:
        obj = _readable_object(c.payload)
        if obj is None:
            expected_rejected.append((*_digest(c.payload), c.task_code))
        else:
            expected_tasks.append(_canonical(obj))
    put_rejected = rejected_records.pop(f"{client.prefix}/task", [])
    assert sorted(put_rejected) == sorted(expected_rejected)
    # Every readable payload put is a /tjd/task record. The daemon may record plan
    # queries as well (the same payloads again, unreadable ones under key <prefix>/plan).
    remaining = list(task_records)
    for t in expected_tasks:
        assert t in remaining, f"task payload put but not recorded: {t[:300]}"
        remaining.remove(t)
    assert sorted(remaining) in ([], sorted(expected_tasks)), (
        f"{len(remaining)} unexplained /tjd/task records"
    )
    assert set(rejected_records) <= {f"{client.prefix}/plan"}, (
        f"unexpected keys {set(rejected_records)}"
    )
    if remaining:
        # (b"x" are the readiness probes of DaemonProcess.wait_ready; the fuzz cannot produce it)
        got_q = sorted(
            r for r in rejected_records.get(f"{client.prefix}/plan", []) if r[:2] != _digest(b"x")
        )
        want_q = sorted(
            (*_digest(c.payload), c.plan_code) for c in sent if _readable_object(c.payload) is None
        )
        assert got_q == want_q, (
            f"plan-query rejected records: extra {[r for r in got_q if r not in want_q]}, "
            f"missing {[r for r in want_q if r not in got_q]}"
        )
    assert len(expected_tasks) + len(put_rejected) == len(sent)


def _digest(payload: bytes) -> tuple[str, int]:
    return hashlib.sha256(payload).hexdigest(), len(payload)


def _status_counting(client: Any, n: int) -> dict[str, Any]:
    from .conftest import fresh_status

    # The counters are updated just before each Solution is published; a Status
    # stamped after the last Solution can still have been composed before it,
    # so wait (bounded) for one that has counted everything, then assert.
    return fresh_status(
        client, time.time_ns(), timeout_s=5.0, until=lambda s: s["tasks_received"] >= n
    )


def test_huge_integer_literal_and_empty_query(daemon_factory) -> None:
    """Two edges outside the fuzz: an integer literal beyond any float (was 'internal', an
    OverflowError, until fixed) and a plan query with no payload at all."""
    d, client = daemon_factory(sets=["stream.initial_position=[0,0]"])
    task = json.dumps(_base("bigint", [2.0, -2.0])).replace(
        "[2.0, -2.0]", "[1" + "0" * 400 + ", -2.0]"
    )
    sol = client.execute(task, timeout_s=10)
    reply = client.plan(task, timeout_s=10)
    assert d.proc.poll() is None
    for s in (sol, reply):
        assert s["status"] == "rejected" and s["task_id"] == "bigint", s
        assert s["error"]["code"] == "invalid_value" and s["error"]["path"] == "/waypoints/1/0", s[
            "error"
        ]
    replies = list(client.session.get(f"{client.prefix}/plan", timeout=10.0))
    assert len(replies) == 1 and replies[0].err is not None, replies
    empty = json.loads(replies[0].err.payload.to_bytes())
    assert (
        empty["status"] == "rejected"
        and empty["error"]["code"] == "invalid_json"
        and empty["task_id"] is None
    )
