"""Recorder and reader: real MCAP files written by tjd.recording, read back with the mcap
library. Rotation and the total-size cap: test_recording_rotation.py; I/O errors and
crash recovery: test_recording_faults.py."""

from __future__ import annotations

import base64
import json
import math
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from tests.recording._support import (
    REPO,
    setpoint_msg,
    solution_msg,
    status_msg,
    task_msg,
    wait_for,
)
from tjd.errors import RecordingError
from tjd.recording import (
    SCHEMA_TITLES,
    TOPICS,
    Recorder,
    read_recording,
    read_recordings,
    recording_files,
)


def _validator(kind: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((REPO / "schemas" / f"{kind}.schema.json").read_text())
    return jsonschema.Draft202012Validator(schema)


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
