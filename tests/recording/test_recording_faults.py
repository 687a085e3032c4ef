"""Recorder faults: an unwritable directory, a full disk, a kill -9 of the writing process."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests._tmpfs import tmpfs_mounted
from tests.recording._support import REPO, setpoint_msg, wait_for
from tjd.recording import Recorder, read_recording, recording_files

PY = sys.executable

# --------------------------------------------------------------------------- I/O errors


def test_unwritable_directory_keeps_a_bounded_backlog_then_writes_it(tmp_path: Path) -> None:
    """While no file can be opened, messages wait (up to queue_max), the rest are
    counted per topic; once the directory can be created the backlog is written."""
    blocker = tmp_path / "afile"
    blocker.write_text("a regular file, so nothing can be created below it, not even by root")
    rec = Recorder(blocker / "sub", flush_seconds=0.1, queue_max=250)
    try:
        assert rec.error is not None and "afile" in rec.error
        assert rec.current_file is None
        for i in range(100):
            rec.record("/tjd/status", {"i": i}, log_time_ns=i + 1)
            rec.record_setpoint(setpoint_msg(i), log_time_ns=i + 1)
            rec.record_rejected(
                b"x",
                {"code": "invalid_json", "message": "m", "path": ""},
                key="k",
                log_time_ns=i + 1,
            )
            if i % 20 == 0:
                assert wait_for(lambda: not rec._queue)  # the writer keeps up: nothing dropped
        assert wait_for(lambda: rec.backlog == 250 and not rec._queue)
        assert rec.dropped == 0 and rec.lost == 50 and rec.error is not None
        # The newest are the ones beyond the bound: 84 statuses, 83 setpoints and rejected kept.
        assert rec.loss_by_topic == {"/tjd/status": 16, "/tjd/setpoint": 17, "/tjd/rejected": 17}
        blocker.unlink()  # the fault clears
        t0 = time.monotonic()
        assert wait_for(lambda: rec.backlog == 0 and rec.current_file is not None, 5)
        print(f"backlog written {time.monotonic() - t0:.2f} s after the fault cleared")
    finally:
        rec.close()
        rec.close()
    (f,) = recording_files(blocker / "sub")
    got = read_recording(f)
    assert [m[0] for m in got.messages[:3]] == ["/tjd/status", "/tjd/setpoint", "/tjd/rejected"]
    assert len(got.messages) == 250 and [m[1] for m in got.messages[::3]] == list(range(1, 85))
    assert rec.lost == 50


@pytest.fixture
def small_tmpfs(tmp_path: Path) -> Iterator[Path]:
    with tmpfs_mounted(tmp_path / "tiny", "256k") as mnt:
        yield mnt


def test_full_disk_reports_and_keeps_working(small_tmpfs: Path) -> None:
    rec = Recorder(small_tmpfs, flush_seconds=0.05, chunk_size=8_000, max_total_bytes=10 << 20)
    rec.retry_seconds = 0.2  # default 0.5 s
    try:
        assert rec.error is None
        i = 0
        deadline = time.monotonic() + 10
        while rec.error is None and time.monotonic() < deadline:
            rec.record("/tjd/setpoint", {"seq": i, "pad": os.urandom(200).hex()}, log_time_ns=i)
            i += 1
            if i % 50 == 0:  # paced by the writer: little is produced after the disk is full
                assert wait_for(lambda: not rec._queue, 5)
        assert rec.error is not None and "No space left" in rec.error
        assert rec.current_file is None
        for j in range(50):  # the caller keeps working
            rec.record("/tjd/status", {"j": j}, log_time_ns=j)
        time.sleep(0.5)  # some retries on the still full disk
        # (a retry's file exists for an instant between its open and its removal)
        assert wait_for(lambda: len(recording_files(small_tmpfs)) == 1, 1), (
            "failed retries leave no empty files behind"
        )
        files = recording_files(small_tmpfs)
        torn = files[0]
        assert torn.name.endswith("-000.mcap")
        got = read_recording(torn)  # the torn file is readable up to its last chunk
        assert got.recovered and len(got.messages) > 100
        seqs = [m["seq"] for _, _, _, m in got.messages]
        assert seqs == list(range(len(seqs)))
        # space comes back (an operator moved the file away): recording resumes by itself
        torn.unlink()
        assert wait_for(lambda: rec.current_file is not None, 5)
        rec.record("/tjd/status", {"back": True}, log_time_ns=1)
        assert wait_for(lambda: rec.error is None, 5), rec.error
    finally:
        rec.close()
    (again,) = recording_files(small_tmpfs)
    got2 = read_recording(again)
    assert not got2.recovered and got2.messages[-1][3] == {"back": True}
    # Nothing buffered was discarded: what the torn file lacks is in the new one.
    seqs2 = [m["seq"] for t, _, _, m in got2.messages if t == "/tjd/setpoint"]
    assert set(seqs) | set(seqs2) == set(range(i)), (len(seqs), len(seqs2), i)
    assert [m for t, _, _, m in got2.messages if t == "/tjd/status"][:50] == [
        {"j": j} for j in range(50)
    ]
    assert rec.lost == 0 and rec.dropped == 0


# --------------------------------------------------------------------------- crash recovery

_WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    from tjd.recording import Recorder
    rec = Recorder(sys.argv[1], flush_seconds=float(sys.argv[2]))
    print(rec.current_file, flush=True)
    i = 0
    while True:
        now = time.time_ns()
        rec.record("/tjd/status", {"seq": i, "stamp_ns": now}, log_time_ns=now)
        i += 1
        time.sleep(0.001)
""")


def test_kill_9_loses_at_most_flush_seconds(tmp_path: Path) -> None:
    flush = 0.3
    margin = 0.4  # scheduling on 2 shared cores
    proc = subprocess.Popen(
        [PY, "-c", _WRITER_SCRIPT, str(tmp_path / "rec"), str(flush)],
        stdout=subprocess.PIPE,
        cwd=REPO,
        text=True,
    )
    try:
        path = Path(proc.stdout.readline().strip())
        time.sleep(1.5)
        # mid-run, a copy is already a readable (torn) recording
        snapshot = tmp_path / "snapshot.mcap"
        shutil.copy(path, snapshot)
        time.sleep(0.5)
        killed_ns = time.time_ns()
        proc.kill()
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
    assert proc.returncode == -9

    got = read_recording(path)
    assert got.recovered and got.reader == "streaming"
    assert "recovered" in got.describe()
    seqs = [m["seq"] for _, _, _, m in got.messages]
    assert seqs == list(range(len(seqs))), "recovered messages are a gap-free prefix"
    last_ns = got.messages[-1][1]
    assert killed_ns - last_ns < (flush + margin) * 1e9, (killed_ns - last_ns) / 1e9
    assert len(seqs) > 500
    assert got.metadata["version"]
    assert read_recording(snapshot).recovered and len(read_recording(snapshot).messages) > 100
