"""End to end: a real `tjd run` daemon records a session; `tjd replay` replays it.

Also checks that what the daemon records matches the JSON Schemas (the
recording contract), that SIGTERM leaves a finished file and that kill -9
leaves one the streaming reader recovers.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest

from tjd.recording import TOPICS, read_recording, recording_files
from tjd.replay import replay_paths

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
DATA = REPO / "tests" / "data"

PAPER = {
    "joints": ["j1", "j2", "j3"],
    "waypoints": [[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]],
    "limits": {"velocity": [100, 95, 100], "acceleration": [70, 75, 75], "jerk": [400, 400, 400]},
    "min_interval": 0.05,
    "budget_ms": 2000,
}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


class Daemon:
    def __init__(self, tmp: Path) -> None:
        self.port = _free_port()
        self.recdir = tmp / "rec"
        cfg = {
            "zenoh": {"listen": [f"tcp/127.0.0.1:{self.port}"], "multicast_scouting": False},
            "planner": {"budget_ms": 2000, "max_budget_ms": 5000, "workers": 1},
            "stream": {"rate_hz": 100},
            "recording": {"dir": str(self.recdir), "flush_seconds": 0.2, "setpoint_every": 5},
        }
        path = tmp / "config.json"
        path.write_text(json.dumps(cfg))
        self.log = open(tmp / "daemon.log", "w+")  # noqa: SIM115 - the daemon writes it until close()
        # own process group: a kill takes the planner workers with the daemon,
        # as systemd's control group would
        self.proc = subprocess.Popen(
            [PY, "-m", "tjd", "run", "--config", str(path)],
            cwd=REPO,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        from tjd.client import Client, ClientError

        self.client = None
        deadline = time.monotonic() + 30
        while self.client is None:  # the daemon listens only once its workers are up
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                pytest.fail(f"daemon not serving: {self.output()}")
            try:
                client = Client(f"tcp/127.0.0.1:{self.port}")
            except ClientError:
                time.sleep(0.2)
                continue
            if client.wait_alive(5):
                self.client = client
            else:
                client.close()

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()[-3000:]

    def kill_9(self) -> None:
        """SIGKILL the daemon and its worker processes (its process group)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(10)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        try:  # leftovers of the group (workers), if any
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if not self.log.closed:
            self.log.close()


def _session(c) -> None:
    sol = c.execute({"id": "paper", **PAPER, "weights": {"time": 1.0, "jerk": 0.02}}, timeout_s=30)
    assert sol["status"] == "optimal", sol
    back = dict(PAPER, waypoints=PAPER["waypoints"][::-1])
    assert (
        c.execute({"id": "back", **back, "weights": {"time": 1.0, "jerk": 0.2}}, timeout_s=30)[
            "status"
        ]
        == "optimal"
    )
    bad = dict(PAPER, limits=dict(PAPER["limits"], acceleration=[70, 0, 75]))
    assert c.execute({"id": "bad", **bad}, timeout_s=30)["error"]["code"] == "invalid_value"
    c.put_task(b'{"id": "torn", "joints": ["j1"')


def test_daemon_session_sigterm_then_replay_clean(tmp_path: Path) -> None:
    d = Daemon(tmp_path)
    try:
        _session(d.client)
        time.sleep(0.5)  # the unreadable payload's answer, some setpoints and status
        d.proc.send_signal(signal.SIGTERM)
        assert d.proc.wait(10) == 0, d.output()
    finally:
        d.close()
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
    assert report.counts["identical"] == 2 and report.counts["rejected-ok"] == 2, (
        report.format_table()
    )


def test_daemon_kill_9_recording_is_recovered_and_replays(tmp_path: Path) -> None:
    d = Daemon(tmp_path)
    try:
        _session(d.client)
        time.sleep(0.6)  # > flush_seconds: all of it is on disk
        d.kill_9()
    finally:
        d.close()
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
