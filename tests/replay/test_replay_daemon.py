"""End to end: a real `tjd run` daemon records a session; `tjd replay` replays it.

Also checks that what the daemon records matches the JSON Schemas (the
recording contract), that SIGTERM leaves a finished file and that kill -9
leaves one the streaming reader recovers.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from conftest import paper

from tests.integration._support import wait_recording_synced_after
from tjd.recording import TOPICS, read_recording, recording_files
from tjd.replay import replay_paths

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
DATA = REPO / "tests" / "data"


def _validators() -> dict[str, jsonschema.Draft202012Validator]:
    return {
        kind: jsonschema.Draft202012Validator(
            json.loads((REPO / "schemas" / f"{kind}.schema.json").read_text())
        )
        for kind in set(TOPICS.values())
    }


def assert_schema_valid(messages) -> None:
    """Every recorded message matches its topic's schema, except tasks the daemon rejected
    as invalid (a received task that breaks the Task schema is recorded as received)."""
    validators = _validators()
    invalid_ids = {
        m["task_id"]
        for t, _, _, m in messages
        if t == "/tjd/solution"
        and (m.get("error") or {}).get("code") in ("invalid_task", "invalid_value")
    }
    for topic, _, _, msg in messages:
        if topic == "/tjd/task" and msg.get("id") in invalid_ids:
            continue
        errors = list(validators[TOPICS[topic]].iter_errors(msg))
        assert not errors, f"{topic}: {errors[0].message} at {list(errors[0].path)}"


#: The daemon's settings: roomy budgets, recording flushed often and every fifth setpoint.
SETS = [
    "planner.budget_ms=2000",
    "planner.max_budget_ms=5000",
    "planner.workers=1",
    "stream.rate_hz=100",
    "recording.flush_seconds=0.2",
    "recording.setpoint_every=5",
]


def _session(c) -> None:
    sol = c.execute(paper("paper", 0.02), timeout_s=30)
    assert sol["status"] == "optimal", sol
    back = paper("back", 0.2)
    back["waypoints"] = back["waypoints"][::-1]
    assert c.execute(back, timeout_s=30)["status"] == "optimal"
    bad = paper("bad")
    bad["limits"]["acceleration"] = [70, 0, 75]
    assert c.execute(bad, timeout_s=30)["error"]["code"] == "invalid_value"
    c.put_task(b'{"id": "torn", "joints": ["j1"')


def test_daemon_session_sigterm_then_replay_clean(daemon_factory) -> None:
    d, client = daemon_factory(sets=SETS)
    _session(client)
    # The unreadable payload's answer, then some setpoints and a Status after it.
    wait_recording_synced_after(client, time.time_ns())
    assert d.terminate(10) == 0, d.log()
    (path,) = recording_files(d.recdir)
    rec = read_recording(path)
    assert not rec.recovered, "SIGTERM must leave a finished file"
    counts = rec.topic_counts()
    for topic in TOPICS:
        assert counts.get(topic, 0) >= 1, (topic, counts)
    assert json.loads(rec.metadata["config"])["recording"]["setpoint_every"] == 5
    assert_schema_valid(rec.messages)
    r = subprocess.run(
        [PY, "-m", "tjd", "replay", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    report = replay_paths([path])
    # Rejected: "bad", "torn" and the harness's readiness probe (a plan query of b"x").
    assert report.counts["identical"] == 2 and report.counts["rejected-ok"] == 3, (
        report.format_table()
    )


def test_daemon_kill_9_recording_is_recovered_and_replays(daemon_factory) -> None:
    d, client = daemon_factory(sets=SETS)
    _session(client)
    # Everything answered so far is on disk once the recording has synced past now.
    wait_recording_synced_after(client, time.time_ns())
    d.kill_group(signal.SIGKILL)
    (path,) = recording_files(d.recdir)
    rec = read_recording(path)
    assert rec.recovered and rec.reader == "streaming"
    ids = {m.get("task_id") for t, _, _, m in rec.messages if t == "/tjd/solution"}
    assert {"paper", "back", "bad"} <= ids
    report = replay_paths([path])
    assert report.exit_code == 0 and report.counts["identical"] == 2, report.format_table()


def test_committed_fixtures_match_the_schemas() -> None:
    files = sorted(DATA.glob("*.mcap"))
    if not files:
        pytest.skip("no fixtures in tests/data yet")
    for f in files:
        rec = read_recording(f)
        assert not rec.recovered
        assert_schema_valid(rec.messages)
