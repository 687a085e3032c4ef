"""A SIGHUP that changes planner defaults starts a new recording file with the
new config in its metadata, so replay re-plans every task with the defaults
it was actually planned with."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration._support import quick_task
from tjd.recording import read_recording, recording_files

pytestmark = pytest.mark.integration


def wait_for_log(daemon, text: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in daemon.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert text in daemon.log(), daemon.log()


def test_reload_rotates_the_recording_and_replay_uses_each_files_config(
    start_daemon, tmp_path: Path
) -> None:
    cfg = tmp_path / "tjd.yaml"
    cfg.write_text("planner:\n  weights: {time: 1.0, jerk: 0.02}\n")
    daemon, client = start_daemon(args=["--config", str(cfg)])
    task = quick_task("before", [[0, 0], [30, -20], [10, 25]])
    task.pop("weights", None)  # the config's default applies
    before = client.plan(task, timeout_s=10)
    cfg.write_text("planner:\n  weights: {time: 1.0, jerk: 0.3}\n")
    daemon.proc.send_signal(signal.SIGHUP)
    wait_for_log(daemon, "configuration reloaded")
    after = client.plan(dict(task, id="after"), timeout_s=10)
    assert after["duration"] > before["duration"]  # the heavier jerk weight took effect
    assert daemon.terminate() == 0

    files = recording_files(daemon.recdir)
    assert len(files) == 2, files
    weights = [
        json.loads(read_recording(f).metadata["config"])["planner"]["weights"]["jerk"]
        for f in files
    ]
    assert weights == [0.02, 0.3]
    ids = [
        [
            m["task_id"]
            for t, _, _, m in read_recording(f).messages
            if t == "/tjd/solution" and m["task_id"]
        ]
        for f in files
    ]
    assert ids == [["before"], ["after"]]
    out = subprocess.run(
        [sys.executable, "-m", "tjd", "replay", "--json", str(daemon.recdir)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
