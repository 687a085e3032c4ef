"""`tjd demo --quick` end to end: exit 0, a valid MCAP, replay clean, nothing left running."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys

import pytest
from mcap.reader import make_reader

pytestmark = pytest.mark.integration


def png_size(path) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_demo_quick(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "tjd", "demo", "--quick", "--dir", str(tmp_path / "rec"), "--plot", str(tmp_path / "demo.png")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.split("summary json: ", 1)[1].splitlines()[0])
    assert summary["seq_gaps"] == 0 and summary["daemon_exit"] == 0 and summary["replay_exit"] == 0
    # the motion was streamed: at 500 Hz, about rate * duration samples while moving
    assert summary["setpoints_moving"] >= int(0.95 * 500 * summary["motion_s"])
    assert not os.path.exists(f"/proc/{summary['daemon_pid']}"), "the daemon is still running"
    [recording] = summary["recordings"]
    with open(recording, "rb") as f:
        reader = make_reader(f)
        counts: dict[str, int] = {}
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/tjd/solution":
                # optimal, or feasible where a loaded machine cut a solve at its 5 s budget (both verified)
                assert json.loads(message.data)["status"] in ("optimal", "feasible")
    # the daemon's log is kept with the demo's output, not left in /tmp
    assert "tjd.daemon" in (tmp_path / "rec" / "tjd-demo-daemon.log").read_text()
    assert counts["/tjd/task"] == 4 and counts["/tjd/solution"] == 4  # 2 plans + 2 executions
    assert counts["/tjd/setpoint"] >= summary["setpoints_moving"]
    pytest.importorskip("matplotlib")
    assert png_size(tmp_path / "demo.png") == (1600, 1000)
