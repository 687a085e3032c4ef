"""Crash: kill -9 (the whole process group) while recording and while moving.

After the kill a new daemon starts on the same recording directory; the dead
daemon's file must read back as recovered (cut short, streaming reader), be
replayable by ``python -m tjd replay`` (exit 0), and contain every task that
was answered before the recording's last sync that Status reported
(``recording_synced_ns``: what a crash cannot lose). Within
``recording.flush_seconds`` on an idle machine; the test waits for the
daemon's word instead of a sleep, so that a starved core cannot fail it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.integration._support import ROOT, quick_task, wait_idle, wait_recording_synced_after
from tjd.client import Client
from tjd.recording import read_recording, recording_files

from .conftest import GroupDaemon, round_trip_task

pytestmark = pytest.mark.integration

FLUSH_S = 0.25
TRAFFIC_S = 1.5  # of answered tasks before the kill (several flush periods)
MIN_TASKS = 24  # ... and at least this many, however slow the machine


def _traffic(client: Any, n: int, moving: bool) -> tuple[str, dict[str, Any]]:
    """Task number ``n``: a rejected one (start_mismatch / invalid_value), or, while moving, a
    queued round trip."""
    kind = n % 3
    if kind == 0:
        return f"crash-mismatch-{n}", quick_task(f"crash-mismatch-{n}", [[30.0, 30.0], [0.0, 0.0]])
    if kind == 1:
        t = quick_task(f"crash-invalid-{n}", [[0.0, 0.0], [5.0, 5.0]])
        t["limits"]["velocity"][0] = -1.0
        return t["id"], t
    if moving:
        return f"crash-queued-{n}", round_trip_task(f"crash-queued-{n}", [3.0, -3.0])
    t = quick_task(f"crash-nan-{n}", [[0.0, 0.0], [5.0, 5.0]])
    return t["id"], json.dumps(t).replace("5.0, 5.0", "5.0, NaN")  # type: ignore[return-value]


@pytest.mark.parametrize("phase", ["recording", "moving", "rotating"])
def test_kill9_then_restart_recovers_and_loses_no_answered_task(
    daemon_factory, tmp_path: Path, phase: str
) -> None:
    """``rotating``: as ``moving``, with files rotated every 0.4 s (the kill finds several
    files)."""
    recdir = tmp_path / "recordings"
    sets = [
        f"recording.dir={recdir}",
        f"recording.flush_seconds={FLUSH_S}",
        "stream.initial_position=[0,0]",
        "stream.queue_max=200",
    ]
    if phase == "rotating":
        sets.append("recording.rotate_seconds=0.4")
    d, client = daemon_factory(sets=sets)
    answered: dict[str, float] = {}  # task id -> monotonic time its Solution was received
    # One short motion first: before its first task the daemon knows no joint names and is silent.
    warm = client.execute(round_trip_task("crash-warmup", [4.0, -4.0]), timeout_s=10)
    assert warm["status"] in ("optimal", "feasible"), warm
    answered[warm["task_id"]] = time.monotonic()
    wait_idle(client)
    with client.subscribe_setpoints() as sps:
        move_id = move_end = None
        if phase != "recording":
            move_id, move_end = _start_slow_move(client, answered)
        _answer_traffic(client, answered, move_end)
        # The daemon records a Solution before it publishes it: once the recording has
        # synced past now, every answer received so far is on disk.
        wait_recording_synced_after(client, time.time_ns())
        t_synced = time.monotonic()
        if phase == "recording":
            client.plan(quick_task("crash-plan", [[0, 0], [10, 10]]), timeout_s=10)
        # The state right before the kill: the latest setpoint.
        sps.drain()
        last = sps.get(2.0)
    if phase != "recording":
        assert last["task_id"] == move_id, f"not mid-move at the kill: {last}"
    else:
        assert last["task_id"] is None, f"not idle at the kill: {last}"

    dead_files = _kill_the_group(d, recdir)
    _assert_a_restart_records_to_a_new_file(daemon_factory, sets, recdir, dead_files)
    early = {tid for tid, t in answered.items() if t < t_synced}  # all answered, in fact
    _assert_answered_tasks_recorded(dead_files, early, phase)
    _assert_replay_reads_the_recovered_file(dead_files)


def _start_slow_move(client: Client, answered: dict[str, float]) -> tuple[str, float]:
    """Execute a slow move (~11 s): the traffic after it ends long before it, even on a loaded
    machine. Returns its id and the monotonic time 2 s before its end."""
    move = quick_task("crash-move", [[0, 0], [80, 80], [0, 0]])
    move["limits"]["velocity"] = [15.0, 15.0]
    sol = client.execute(move, timeout_s=10)
    assert sol["status"] in ("optimal", "feasible"), sol
    answered[move["id"]] = time.monotonic()
    move_id = move["id"]
    assert sol["duration"] > 8.0, sol["duration"]
    move_end = time.monotonic() + sol["duration"] - 2.0
    return move_id, move_end


def _answer_traffic(client: Client, answered: dict[str, float], move_end: float | None) -> None:
    """Execute tasks (:func:`_traffic`) for ``TRAFFIC_S`` and at least ``MIN_TASKS`` of them,
    each answered for its id; while a move runs (``move_end`` not None), queued round trips
    among them, and never past ``move_end``."""
    t_end = time.monotonic() + TRAFFIC_S
    n = 0
    while time.monotonic() < t_end or n < MIN_TASKS:
        if move_end is not None and time.monotonic() > move_end:
            break  # keep the kill mid-move; too few tasks then fail below, saying so
        tid, task = _traffic(client, n, move_end is not None)
        sol = client.execute(task, timeout_s=10)
        assert sol["task_id"] == tid, sol
        answered[tid] = time.monotonic()
        n += 1


def _kill_the_group(d: GroupDaemon, recdir: Path) -> list[Path]:
    """``kill -9`` the daemon's process group: nothing of it survives, and it left a recording
    (returned: its files)."""
    d.kill_group(signal.SIGKILL)
    assert d.proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while d.group_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not d.group_alive(), "a planner worker survived the kill of its process group"
    dead_files = recording_files(recdir)
    assert dead_files, "the killed daemon left no recording"
    return dead_files


def _assert_a_restart_records_to_a_new_file(
    daemon_factory: Any, sets: list[str], recdir: Path, dead_files: list[Path]
) -> None:
    """A new daemon on the same directory starts, serves, and leaves the old files alone."""
    _d2, client2 = daemon_factory(sets=sets)
    sol = client2.plan(quick_task("after-restart", [[0, 0], [10, 10]]), timeout_s=10)
    assert sol["status"] in ("optimal", "feasible")
    assert set(recording_files(recdir)) > set(dead_files), (
        "the restarted daemon records to a new file"
    )


def _assert_answered_tasks_recorded(dead_files: list[Path], early: set[str], phase: str) -> None:
    """The killed daemon's last file is recovered (the rotated ones were finished), and its
    files hold every task and Solution of ``early`` (answered before the last sync), and
    setpoints."""
    last_file = dead_files[-1]
    rec = read_recording(last_file)
    assert rec.recovered, f"{rec.describe()} (a kill -9 cannot have finished the file)"
    if phase == "rotating":
        assert len(dead_files) >= 3, dead_files
    recorded_tasks = set()
    recorded_solutions = set()
    setpoints = 0
    for f in dead_files:
        r = rec if f == last_file else read_recording(f)
        # Only the file being written at the kill may be cut short: rotated ones were finished.
        assert f == last_file or not r.recovered, r.describe()
        recorded_tasks |= {m.get("id") for _, _, m in r.by_topic("/tjd/task")}
        recorded_solutions |= {m.get("task_id") for _, _, m in r.by_topic("/tjd/solution")}
        setpoints += len(r.by_topic("/tjd/setpoint"))
    assert len(early) >= 20, (
        f"too few tasks answered before the kill to mean anything: {len(early)}"
    )
    # The NaN task ids are readable (the payload is a JSON object), so all are /tjd/task records.
    missing_tasks = sorted(early - recorded_tasks)
    missing_solutions = sorted(early - recorded_solutions)
    assert not missing_tasks, (
        f"{len(missing_tasks)} answered tasks missing from {last_file}: {missing_tasks[:10]}"
    )
    assert not missing_solutions, (
        f"{len(missing_solutions)} answered Solutions missing: {missing_solutions[:10]}"
    )
    assert setpoints > 0, "setpoints were recorded before the kill"


def _assert_replay_reads_the_recovered_file(dead_files: list[Path]) -> None:
    """``tjd replay`` of the killed daemon's files exits 0 and says the last one was recovered."""
    last_file = dead_files[-1]
    proc = subprocess.run(
        [sys.executable, "-m", "tjd", "replay", *map(str, dead_files)],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    assert last_file.name in out and "recovered" in out, out[-2000:]
