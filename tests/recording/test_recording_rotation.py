"""Recorder file rotation (by size, by duration) and the cap on the total size."""

from __future__ import annotations

import math
from pathlib import Path

from tests.recording._support import wait_for
from tjd.recording import Recorder, read_recording, recording_files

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
