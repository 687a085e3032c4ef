"""Recorder and reader: real MCAP files written by tjd.recording, read back with the mcap
library."""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from tjd.errors import RecordingError
from tjd.recording import (
    SCHEMA_TITLES,
    TOPICS,
    Recorder,
    read_recording,
    read_recordings,
    recording_files,
)

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable


def _validator(kind: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((REPO / "schemas" / f"{kind}.schema.json").read_text())
    return jsonschema.Draft202012Validator(schema)


def task_msg(i: int) -> dict:
    return {
        "id": f"t-{i}",
        "joints": ["j1", "j2", "j3"],
        "waypoints": [[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]],
        "limits": {"velocity": [100, 95, 100], "acceleration": [70, 75, 75]},
        "weights": {"time": 1.0, "jerk": 0.02},
        "mode": "queue",
    }


def solution_msg(i: int) -> dict:
    knots = [
        [120, -10, 0],
        [118.7, -4.9, -1.9],
        [90, 60, -20],
        [45, 40, 30],
        [4.4, 91.7, 66.6],
        [0, 100, 70],
    ]
    return {
        "task_id": f"t-{i}",
        "status": "optimal",
        "error": None,
        "joints": ["j1", "j2", "j3"],
        "intervals": [0.761, 1.9649, 1.8686, 1.6248, 1.031],
        "knot_times": [0, 0.761, 2.7259, 4.5945, 6.2193, 7.2503],
        "knots": knots,
        "knot_accelerations": [[0, 0, 0]] * 6,
        "duration": 7.2503,
        "objective": 9.6671,
        "peak": {
            "velocity": [29.4, 42.7, 33.9],
            "acceleration": [25.1, 64.2, 35.3],
            "jerk": [24.3, 68.2, 28.2],
        },
        "method": "sqp",
        "iterations": 17,
        "solve_ms": 0.9,
        "start_stamp_ns": None,
    }


def setpoint_msg(seq: int) -> dict:
    return {
        "seq": seq,
        "stamp_ns": 1_765_000_000_000_000_000 + seq * 2_000_000,
        "task_id": "t-0",
        "t": seq * 0.002,
        "joints": ["j1", "j2", "j3"],
        "position": [1.0 * seq, 2.0, 3.0],
        "velocity": [0.0, 0.1, 0.2],
        "acceleration": [0.0, 0.0, -0.5],
    }


def status_msg(i: int) -> dict:
    return {
        "stamp_ns": 1_765_000_000_000_000_000 + i,
        "state": "moving",
        "active_task": "t-0",
        "queued": 0,
        "tasks_received": i,
        "tasks_rejected": 0,
        "tasks_completed": 0,
        "setpoints_published": i,
        "deadline_misses": 0,
        "max_lateness_us": 12.5,
        "recording": "x.mcap",
        "recording_error": None,
        "version": "0.1.0",
    }


def wait_for(cond, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


# --------------------------------------------------------------------------- round trip


def test_round_trip_every_message_once_in_order_schema_valid(tmp_path: Path) -> None:
    expected = []
    with Recorder(tmp_path, metadata={"config": "robot: arm\n"}, flush_seconds=0.2) as rec:
        first = rec.current_file
        assert first is not None and Path(first).name.startswith("tjd-")
        for i in range(200):
            t = 1_000_000_000 + 10 * i
            rec.record("/tjd/task", task_msg(i), log_time_ns=t)
            expected.append(("/tjd/task", t, t, task_msg(i)))
            rec.record("/tjd/solution", solution_msg(i), log_time_ns=t + 1, publish_time_ns=t - 5)
            expected.append(("/tjd/solution", t + 1, t - 5, solution_msg(i)))
            rec.record_setpoint(setpoint_msg(i), log_time_ns=t + 2)
            expected.append(("/tjd/setpoint", t + 2, setpoint_msg(i)["stamp_ns"], setpoint_msg(i)))
            rec.record("/tjd/status", status_msg(i), log_time_ns=t + 3)
            expected.append(("/tjd/status", t + 3, status_msg(i)["stamp_ns"], status_msg(i)))
        raw = b'{"id": "x", oops\xff'
        error = {"code": "invalid_json", "message": "Expecting value", "path": ""}
        rec.record_rejected(raw, error, key="tjd/arm/task", log_time_ns=7)
    assert rec.error is None and rec.dropped == 0 and rec.lost == 0
    assert rec.written == len(expected) + 1
    files = recording_files(tmp_path)
    assert [str(p) for p in files] == [first]

    got = read_recording(first)
    assert not got.recovered and got.reader == "indexed"
    assert got.messages[:-1] == expected
    topic, log_t, pub_t, rej = got.messages[-1]
    assert (topic, log_t, pub_t) == ("/tjd/rejected", 7, 7)
    assert base64.b64decode(rej["payload_base64"]) == raw
    assert rej["error"] == error and rej["key"] == "tjd/arm/task" and rej["stamp_ns"] == 7
    for topic, _, _, msg in got.messages:
        _validator(TOPICS[topic]).validate(msg)
    assert got.metadata["config"] == "robot: arm\n"
    for key in ("version", "host", "file_index", "file_start"):
        assert got.metadata[key]

    # the same file through the mcap library directly: encodings Foxglove needs
    with open(first, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == set(TOPICS)
        for topic, ch in by_topic.items():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            assert schema.name == SCHEMA_TITLES[TOPICS[topic]]
            assert json.loads(schema.data) == json.loads(
                (REPO / "schemas" / f"{TOPICS[topic]}.schema.json").read_text()
            )
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert summary.statistics.message_count == len(expected) + 1
        metas = list(reader.iter_metadata())
        assert [m.name for m in metas] == ["tjd"]


def test_concurrent_writers_keep_each_threads_order(tmp_path: Path) -> None:
    n_threads, per_thread = 4, 500
    with Recorder(tmp_path) as rec:

        def work(k: int) -> None:
            for i in range(per_thread):
                rec.record("/tjd/status", {"thread": k, "i": i}, log_time_ns=1 + i)

        threads = [threading.Thread(target=work, args=(k,)) for k in range(n_threads)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    got = read_recording(recording_files(tmp_path)[0])
    assert len(got.messages) == n_threads * per_thread
    for k in range(n_threads):
        seq = [m["i"] for _, _, _, m in got.messages if m["thread"] == k]
        assert seq == list(range(per_thread))


def test_nan_numpy_and_non_json_values_are_kept(tmp_path: Path) -> None:
    np = pytest.importorskip("numpy")
    with Recorder(tmp_path) as rec:
        rec.record(
            "/tjd/status",
            {"x": float("nan"), "a": np.arange(3.0), "s": np.float64(2.5), "inf": float("inf")},
            log_time_ns=1,
        )
        rec.record("/tjd/debug", {"free": "topic"}, log_time_ns=2)
    got = read_recording(recording_files(tmp_path)[0])
    (_, _, _, m), (t2, _, _, m2) = got.messages
    assert math.isnan(m["x"]) and m["inf"] == math.inf
    assert m["a"] == [0.0, 1.0, 2.0] and m["s"] == 2.5
    assert t2 == "/tjd/debug" and m2 == {"free": "topic"} and got.schemas["/tjd/debug"] == ""


def test_setpoint_every_and_live_change(tmp_path: Path) -> None:
    with Recorder(tmp_path, setpoint_every=3) as rec:
        for s in range(10):
            rec.record_setpoint(setpoint_msg(s), log_time_ns=s)
        rec.set_setpoint_every(0)
        for s in range(10, 20):
            rec.record_setpoint(setpoint_msg(s), log_time_ns=s)
        rec.set_setpoint_every(1)
        for s in range(20, 23):
            rec.record_setpoint(setpoint_msg(s), log_time_ns=s)
        with pytest.raises(RecordingError, match="setpoint_every"):
            rec.set_setpoint_every(-1)
    got = read_recording(recording_files(tmp_path)[0])
    assert [m["seq"] for _, _, _, m in got.messages] == [0, 3, 6, 9, 20, 21, 22]


def test_queue_full_drops_and_counts_without_blocking(tmp_path: Path) -> None:
    gate = threading.Event()

    def clock() -> int:
        # holds the writer thread inside its first write, so the queue cannot drain
        if threading.current_thread().name == "tjd-recorder":
            gate.wait(10)
        return time.time_ns()

    rec = Recorder(tmp_path, queue_max=10, clock_ns=clock)
    try:
        rec.record("/tjd/status", {"i": -1}, log_time_ns=1)
        assert wait_for(lambda: rec.written == 1)
        t0 = time.perf_counter()
        for i in range(100):
            rec.record("/tjd/status", {"i": i}, log_time_ns=2 + i)
        assert time.perf_counter() - t0 < 0.5  # never blocks on the stuck writer
        assert rec.dropped == 90
    finally:
        gate.set()
        rec.close()
    got = read_recording(recording_files(tmp_path)[0])
    assert [m["i"] for _, _, _, m in got.messages] == list(range(-1, 10))


def test_close_twice_and_record_after_close(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.record("/tjd/status", {"i": 0}, log_time_ns=1)
    rec.close()
    rec.close()
    rec.record("/tjd/status", {"i": 1}, log_time_ns=2)  # must not raise
    rec.record_setpoint(setpoint_msg(0), log_time_ns=3)
    assert rec.current_file is None and rec.lost == 2
    assert len(read_recording(recording_files(tmp_path)[0]).messages) == 1


def test_bad_parameters_are_named() -> None:
    with pytest.raises(RecordingError, match="flush_seconds"):
        Recorder("/nonexistent-never-created", flush_seconds=0)
    with pytest.raises(RecordingError, match="rotate_bytes"):
        Recorder("/nonexistent-never-created", rotate_bytes=0)


# --------------------------------------------------------------------------- rotation, cap


def test_rotation_by_size_gives_valid_files_whose_union_is_the_session(tmp_path: Path) -> None:
    rotate = 120_000
    n = 6000
    with Recorder(tmp_path, rotate_bytes=rotate, chunk_size=16_000) as rec:
        for i in range(n):
            # varied payload so zstd cannot squeeze it to nothing
            rec.record(
                "/tjd/setpoint",
                {"seq": i, "v": [math.sin(i * k) for k in range(1, 6)]},
                log_time_ns=1000 + i,
            )
    files = recording_files(tmp_path)
    assert len(files) >= 3
    seen = []
    for idx, p in enumerate(files):
        got = read_recording(p)
        assert not got.recovered and got.reader == "indexed"
        assert got.metadata["file_index"] == str(idx)
        seen += [m["seq"] for _, _, _, m in got.messages]
        if idx < len(files) - 1:
            # rotation happens close to the size, and not far beyond it
            assert 0.4 * rotate < p.stat().st_size < 1.5 * rotate, p.stat().st_size
    assert seen == list(range(n))


def test_rotation_by_duration(tmp_path: Path) -> None:
    now = [1_765_000_000_000_000_000]

    def clock() -> int:
        return now[0]

    # short flush_seconds: the writer polls often, the test waits little
    with Recorder(tmp_path, rotate_seconds=10.0, clock_ns=clock, flush_seconds=0.05) as rec:
        for i in range(50):
            rec.record("/tjd/status", {"i": i}, log_time_ns=now[0])
            # the writer sees the new time only after writing this message
            assert wait_for(lambda i=i: rec.written == i + 1)
            now[0] += 1_000_000_000  # 1 s per message
    files = recording_files(tmp_path)
    assert len(files) == 5
    names = [p.name for p in files]
    assert names[0] == "tjd-20251206T054640Z-000.mcap"
    assert names[1].startswith("tjd-20251206T054650Z-001")
    counts = [len(read_recording(p).messages) for p in files]
    assert counts == [10] * 5
    seen = [m["i"] for p in files for _, _, _, m in read_recording(p).messages]
    assert seen == list(range(50))


def test_total_size_cap_deletes_the_oldest(tmp_path: Path) -> None:
    rotate = 100_000
    cap = 350_000
    with Recorder(tmp_path, rotate_bytes=rotate, max_total_bytes=cap, chunk_size=16_000) as rec:
        for i in range(12_000):
            rec.record(
                "/tjd/setpoint",
                {"seq": i, "v": [math.cos(i * k) for k in range(1, 6)]},
                log_time_ns=1000 + i,
            )
        assert wait_for(lambda: rec.written == 12_000, 20)
    files = recording_files(tmp_path)
    total = sum(p.stat().st_size for p in files)
    assert total <= cap + rotate // 2
    indexes = [int(read_recording(p).metadata["file_index"]) for p in files]
    assert indexes[0] > 0, "nothing was deleted"
    assert indexes == list(range(indexes[0], indexes[0] + len(files))), "not the oldest deleted"
    # what is left is the end of the session, complete
    seqs = [m["seq"] for p in files for _, _, _, m in read_recording(p).messages]
    assert seqs[-1] == 11_999 and seqs == list(range(seqs[0], 12_000))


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
def small_tmpfs(tmp_path: Path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs to fill: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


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


# --------------------------------------------------------------------------- reader edge cases


def test_reader_errors_name_the_file(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(RecordingError, match=r"empty\.mcap"):
        read_recording(empty)
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(junk)
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "missing.mcap")
    results = list(read_recordings([tmp_path, tmp_path / "nothing-here"]))
    assert len(results) == 3 and all(isinstance(r, RecordingError) for _, r in results)
    assert [p.name for p, _ in results] == ["empty.mcap", "junk.mcap", "nothing-here"]


def test_truncated_at_every_cut_never_raises(tmp_path: Path) -> None:
    with Recorder(tmp_path / "r", chunk_size=2_000) as rec:
        for i in range(300):
            rec.record("/tjd/status", {"seq": i, "x": [i, i * 0.5]}, log_time_ns=i)
    data = recording_files(tmp_path / "r")[0].read_bytes()
    full = len(read_recording(recording_files(tmp_path / "r")[0]).messages)
    assert full == 300
    previous = -1
    cut_file = tmp_path / "cut.mcap"
    for cut in range(8, len(data), max(1, len(data) // 97)):
        cut_file.write_bytes(data[:cut])
        got = read_recording(cut_file)
        assert got.recovered
        seqs = [m["seq"] for _, _, _, m in got.messages]
        assert seqs == list(range(len(seqs)))
        assert len(seqs) >= previous  # more bytes never give fewer messages
        previous = len(seqs)
    assert previous > 200


def test_synced_ns_says_up_to_when_a_crash_loses_nothing(tmp_path: Path) -> None:
    """Everything recorded before ``synced_ns`` is in the file even if it is never finished."""
    with Recorder(tmp_path, flush_seconds=0.2) as rec:
        for i in range(50):
            rec.record("/tjd/status", {"seq": i}, log_time_ns=time.time_ns())
        after_ns = time.time_ns()
        deadline = time.monotonic() + 30
        while (rec.synced_ns or 0) <= after_ns and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.synced_ns is not None and rec.synced_ns > after_ns
        # read while the file is still open: what a kill -9 now would leave
        (path,) = recording_files(tmp_path)
        torn = read_recording(path)
        assert torn.recovered
        assert [m.message["seq"] for m in torn.messages] == list(range(50))
        rec.record("/tjd/status", {"seq": 50}, log_time_ns=time.time_ns())
        assert rec.synced_ns < time.time_ns()  # never ahead of what it covers


def test_bad_arguments_cost_one_message_not_the_file(tmp_path: Path) -> None:
    with Recorder(tmp_path) as rec:
        rec.record("/tjd/status", {"i": 0}, log_time_ns=1)
        rec.record(5, {"i": "bad topic"}, log_time_ns=2)  # type: ignore[arg-type]
        rec.record("/tjd/status", {"i": "bad time"}, log_time_ns=-1)
        rec.record("/tjd/status", {"i": "bad time"}, log_time_ns="soon")  # type: ignore[arg-type]
        rec.record("/tjd/status", {"i": 1}, log_time_ns=3)
        assert wait_for(lambda: rec.written + rec.lost == 5)
        assert rec.error is None
    assert rec.lost == 3
    (path,) = recording_files(tmp_path)
    got = read_recording(path)
    assert not got.recovered and [m["i"] for _, _, _, m in got.messages] == [0, 1]


def test_rejected_records_are_small_whatever_the_payload(tmp_path: Path) -> None:
    """Up to 4096 bytes a rejected payload is kept whole; beyond, its first 256 bytes,
    its size and sha256; a head handed over with size_bytes (the daemon's too_large
    path) keeps the digest of the whole payload."""
    import hashlib

    small = b"{oops" * 10
    big = b"x" * 5000
    huge_head = b"y" * 256
    huge_sha = hashlib.sha256(b"y" * 50_000_000).hexdigest()
    err = {"code": "invalid_json", "message": "m", "path": ""}
    with Recorder(tmp_path) as rec:
        rec.record_rejected(small, err, key="tjd/arm/task", log_time_ns=1)
        rec.record_rejected(big, err, key="tjd/arm/task", log_time_ns=2)
        rec.record_rejected(
            huge_head,
            dict(err, code="too_large"),
            key="tjd/arm/plan",
            log_time_ns=3,
            size_bytes=50_000_000,
            sha256=huge_sha,
        )
        rec.record_rejected(b"{}", err, key="tjd/arm/task", log_time_ns=4, encoding="text/plain")
    got = [m for _, _, m in read_recording(recording_files(tmp_path)[0]).by_topic("/tjd/rejected")]
    for m in got:
        _validator("rejected").validate(m)
    assert base64.b64decode(got[0]["payload_base64"]) == small and got[0]["truncated"] is False
    assert (
        got[0]["size_bytes"] == len(small) and got[0]["sha256"] == hashlib.sha256(small).hexdigest()
    )
    assert base64.b64decode(got[1]["payload_base64"]) == big[:256] and got[1]["truncated"] is True
    assert got[1]["size_bytes"] == 5000 and got[1]["sha256"] == hashlib.sha256(big).hexdigest()
    assert (
        got[2]["size_bytes"] == 50_000_000
        and got[2]["sha256"] == huge_sha
        and got[2]["truncated"] is True
    )
    assert base64.b64decode(got[2]["payload_base64"]) == huge_head
    assert got[3]["encoding"] == "text/plain" and "encoding" not in got[0]
    assert all(len(json.dumps(m)) < 1000 for m in got)
