"""Recording loss is visible: a full disk under a running daemon (a small tmpfs, filled).

While the disk is full, Status shows the error and the messages held back
(``recording_backlog``); once space comes back they are written (nothing
buffered is discarded) within about a second; a fault that outlasts
``recording.queue_max`` loses the newest messages, counted per topic in
``recording_lost``, never silently.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests._tmpfs import tmpfs_mounted
from tests.integration._support import wait_idle
from tjd.recording import read_recording, recording_files

from .conftest import fresh_status, round_trip_task

pytestmark = pytest.mark.integration

QUEUE_MAX = 1500  # recording.queue_max: 3 s of setpoints at 500 Hz


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    with tmpfs_mounted(tmp_path / "tiny", "2m") as mnt:
        yield mnt


def fill(path: Path) -> None:
    """Write ``path`` until the file system is full."""
    with open(path, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
    with open(path, "ab", buffering=0) as f:  # the last partial block too
        try:
            while True:
                f.write(b"\0" * 64)
        except OSError:
            pass


def status_until(client: Any, pred: Any, timeout_s: float = 20.0) -> dict[str, Any]:
    st = fresh_status(client, time.time_ns(), timeout_s=timeout_s, until=pred)
    assert pred(st), {k: v for k, v in st.items() if k.startswith("rec")}
    return st


def test_full_disk_backlog_then_counted_loss(daemon_factory, tiny_disk: Path) -> None:
    d, client = daemon_factory(
        sets=[
            f"recording.dir={tiny_disk / 'rec'}",
            "recording.flush_seconds=0.2",
            f"recording.queue_max={QUEUE_MAX}",
            "stream.initial_position=[0,0]",
        ]
    )
    first = client.execute(round_trip_task("before", [2.0, -2.0]), timeout_s=10)
    assert first["status"] in ("optimal", "feasible")
    wait_idle(client)
    filler = tiny_disk / "filler"
    # 1. A short fault: held back, then written.
    fill(filler)
    status_until(
        client,
        lambda s: s["recording_error"] is not None and "No space left" in s["recording_error"],
    )
    during = []
    for i in range(5):
        sol = client.execute(round_trip_task(f"during-{i}", [1.0 + i, -1.0]), timeout_s=10)
        assert sol["status"] in ("optimal", "feasible"), sol
        during.append(sol["task_id"])
    st = status_until(client, lambda s: s["recording_backlog"] > 0)
    assert st["recording_dropped"] == 0 and set(st["recording_lost"].values()) == {0}, st
    filler.unlink()
    t_clear = time.monotonic()
    st = status_until(
        client, lambda s: s["recording_error"] is None and s["recording_backlog"] == 0
    )
    resumed_s = time.monotonic() - t_clear
    assert st["recording_dropped"] == 0, st

    # 2. A fault longer than recording.queue_max: the newest are lost and counted per topic.
    fill(filler)
    status_until(client, lambda s: s["recording_lost"]["/tjd/setpoint"] > 0)
    for i in range(3):
        sol = client.execute(round_trip_task(f"lost-{i}", [1.0, -1.0 - i]), timeout_s=10)
        assert sol["status"] in ("optimal", "feasible"), sol
    st = status_until(
        client,
        lambda s: (
            s["recording_lost"]["/tjd/task"] >= 3 and s["recording_lost"]["/tjd/solution"] >= 3
        ),
    )
    assert st["recording_backlog"] == QUEUE_MAX, st
    assert st["recording_dropped"] == sum(st["recording_lost"].values()), st
    lost_at_end = st["recording_dropped"]
    filler.unlink()
    status_until(client, lambda s: s["recording_error"] is None and s["recording_backlog"] == 0)
    client.close()
    assert d.terminate() == 0, d.log()
    print(
        f"\nshort fault: backlog written {resumed_s:.2f} s after space came back; "
        f"long fault: {lost_at_end} messages lost, per topic {st['recording_lost']}"
    )

    tasks: set[str] = set()
    sols: set[str] = set()
    for f in recording_files(tiny_disk / "rec"):
        rec = read_recording(f)
        tasks |= {m.get("id") for _, _, m in rec.by_topic("/tjd/task")}
        sols |= {m.get("task_id") for _, _, m in rec.by_topic("/tjd/solution")}
    for tid in ["before", *during]:
        assert tid in tasks and tid in sols, f"{tid} not recorded (tasks {sorted(tasks)})"
    assert not {f"lost-{i}" for i in range(3)} & tasks, "lost tasks are counted, not recorded"
