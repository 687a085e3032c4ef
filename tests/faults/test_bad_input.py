"""Bad input: a hypothesis-driven fuzz of task payloads over Zenoh to one daemon.

Every payload goes to ``<prefix>/task`` (put) and to ``<prefix>/plan`` (get).
Each generated case knows the verdict it must get (the oracle is the wire
contract, docs/contracts.md, not the daemon's code): a Solution with that code, the
task id echoed (or null when it could not be read). At the end the Status
counters and the MCAP recording must account for every payload put.
"""

from __future__ import annotations

import base64
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings

from tjd.client import Client
from tjd.recording import read_recording, recording_files

from ._bad_payloads import (
    CASES,
    CATEGORIES,
    MAX_PAYLOAD,
    MAX_WAYPOINTS,
    Case,
    base_task,
    with_explicit_cases,
)
from .conftest import GroupDaemon, fresh_status

pytestmark = pytest.mark.integration

OK = ("optimal", "feasible")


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
    sols = client.subscribe_solutions()
    sent = _put_and_plan_every_payload(d, client, sols)
    _assert_nothing_answered_twice(sols)
    _assert_status_counted(client, sent)

    # The recording holds one /tjd/task or /tjd/rejected record per payload put.
    client.close()
    assert d.terminate() == 0, d.log()
    task_records, rejected_records = _task_and_rejected_records(d.recdir)
    _assert_recording_accounts_for(sent, task_records, rejected_records, client.prefix)


def _put_and_plan_every_payload(d: GroupDaemon, client: Client, sols: Any) -> list[Case]:
    """Put each case's payload on <prefix>/task, then ask <prefix>/plan with it: both answers
    carry the case's verdict and the daemon lives on. The hand-built cases and 60 generated
    ones; every category must come up. Returns the cases sent, in order."""
    sent: list[Case] = []
    seen_categories: set[str] = set()

    @with_explicit_cases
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
    return sent


def _assert_nothing_answered_twice(sols: Any) -> None:
    """Exactly one Solution per payload put: nothing extra arrives later (closes ``sols``)."""
    time.sleep(0.3)  # a late duplicate would be here by now
    extra = sols.drain()
    sols.close()
    assert extra == [], f"{len(extra)} Solutions more than payloads put: {extra[:3]}"


def _assert_status_counted(client: Client, sent: list[Case]) -> None:
    """Status counts every payload put as received, and the refused ones as rejected."""
    n_rejected = sum(1 for c in sent if c.task_code is not None)
    st_ = _status_counting(client, len(sent))
    assert st_["tasks_received"] == len(sent), st_
    assert st_["tasks_rejected"] == n_rejected, st_


def _task_and_rejected_records(
    recdir: Path,
) -> tuple[list[str], dict[str, list[tuple[str, int, str]]]]:
    """The daemon's recording: its /tjd/task records (canonical JSON) and its /tjd/rejected
    records as (sha256, size, error code) by key. Every file was finished, and every rejected
    record's kept bytes agree with its digest."""
    files = recording_files(recdir)
    assert files, f"no recording in {recdir}"
    task_records: list[str] = []
    rejected_records: dict[str, list[tuple[str, int, str]]] = {}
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
    return task_records, rejected_records


def _assert_recording_accounts_for(
    sent: list[Case],
    task_records: list[str],
    rejected_records: dict[str, list[tuple[str, int, str]]],
    prefix: str,
) -> None:
    """One record per payload put: a readable one as a /tjd/task record, an unreadable one
    as a /tjd/rejected record under <prefix>/task with its case's code. Plan queries may be
    recorded too, but then all of them, each as the same kind of record."""
    expected_tasks, expected_rejected = [], []
    for c in sent:
        obj = _readable_object(c.payload)
        if obj is None:
            expected_rejected.append((*_digest(c.payload), c.task_code))
        else:
            expected_tasks.append(_canonical(obj))
    put_rejected = rejected_records.pop(f"{prefix}/task", [])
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
    assert set(rejected_records) <= {f"{prefix}/plan"}, f"unexpected keys {set(rejected_records)}"
    if remaining:
        # (b"x" are the readiness probes of DaemonProcess.wait_ready; the fuzz cannot produce it)
        got_q = sorted(
            r for r in rejected_records.get(f"{prefix}/plan", []) if r[:2] != _digest(b"x")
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
    task = json.dumps(base_task("bigint", [2.0, -2.0])).replace(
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
