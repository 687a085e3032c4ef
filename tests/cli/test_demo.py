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
        [
            sys.executable,
            "-m",
            "tjd",
            "demo",
            "--quick",
            "--dir",
            str(tmp_path / "rec"),
            "--plot",
            str(tmp_path / "demo.png"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads(out.stdout.split("summary json: ", 1)[1].splitlines()[0])
    assert summary["seq_gaps"] == 0 and summary["daemon_exit"] == 0 and summary["replay_exit"] == 0
    # The demo judges its own stream and says so instead of a bare OK (no timing asserted: the
    # machine decides).
    verdict = "tjd demo: OK" if summary["stream"]["ok"] else "tjd demo: LATE STREAM"
    assert verdict in out.stdout and summary["stream"]["message"] in out.stdout
    assert summary["stream"]["published"] > 0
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
                # optimal, or feasible where a loaded machine cut a solve at its 5 s budget (both
                # verified)
                assert json.loads(message.data)["status"] in ("optimal", "feasible")
    # the daemon's log is kept with the demo's output, not left in /tmp
    assert "tjd.daemon" in (tmp_path / "rec" / "tjd-demo-daemon.log").read_text()
    assert counts["/tjd/task"] == 4 and counts["/tjd/solution"] == 4  # 2 plans + 2 executions
    assert counts["/tjd/setpoint"] >= summary["setpoints_moving"]
    pytest.importorskip("matplotlib")
    assert png_size(tmp_path / "demo.png") == (1600, 1000)


def test_demo_judges_its_stream() -> None:
    from tjd.cli.demo import judge_stream

    base = {
        "setpoints_published": 10_000,
        "max_lateness_us": 5200.0,
        "lateness_us": {
            "since_start": {"samples": 10_000, "p50_us": 30.0, "p99_us": 900.0, "max_us": 5200.0}
        },
        "scheduling": {
            "policy": "SCHED_OTHER",
            "reason": "SCHED_FIFO priority 40 not permitted (Operation not permitted)",
        },
    }
    ok = judge_stream(dict(base, deadline_misses=10), 500.0)  # 0.1 %: still on time
    assert ok.ok and "on time" in ok.message
    late = judge_stream(dict(base, deadline_misses=11), 500.0)
    assert not late.ok and late.message.startswith("LATE: 11 of 10000")
    assert "real-time scheduling is unavailable" in late.message and "not permitted" in late.message
    fifo = judge_stream(
        dict(
            base,
            deadline_misses=500,
            scheduling={"policy": "SCHED_FIFO", "reason": "permitted by the OS"},
        ),
        1000.0,
    )
    assert not fifo.ok and "machine is overloaded" in fifo.message and "0.5 ms" in fifo.message
    assert "stream.publisher: process" not in fifo.message  # the publisher is not known
    threaded = judge_stream(
        dict(
            base,
            deadline_misses=500,
            scheduling={"policy": "SCHED_FIFO", "reason": "permitted", "publisher": "thread"},
        ),
        1000.0,
    )
    assert "machine is overloaded" in threaded.message
    assert "stream.publisher: process" in threaded.message  # what to try: measured better
    assert not judge_stream({"deadline_misses": 0, "setpoints_published": 0}, 500.0).ok
