"""Replay of /tjd/rejected records kept in part (size, sha256, first bytes) or refused for their
encoding."""

from __future__ import annotations

import hashlib
from pathlib import Path

from tjd.recording import Recorder, recording_files
from tjd.replay import replay_paths


def _session(d: Path, max_payload_bytes: int) -> Path:
    big = b"{" + b"x" * 9999
    with Recorder(
        d, metadata={"config": f"planner:\n  max_payload_bytes: {max_payload_bytes}\n"}
    ) as rec:
        rec.record_rejected(
            big[:256],
            {"code": "too_large", "message": "m", "path": ""},
            key="tjd/arm/task",
            log_time_ns=1,
            size_bytes=len(big),
            sha256=hashlib.sha256(big).hexdigest(),
        )
        rec.record_rejected(
            b'{"id": "x"}',
            {"code": "invalid_json", "message": "m", "path": ""},
            key="tjd/arm/task",
            log_time_ns=2,
            encoding="text/plain",
        )
        rec.record_rejected(
            b"[" * 5000,
            {"code": "invalid_json", "message": "m", "path": ""},
            key="tjd/arm/task",
            log_time_ns=3,
        )  # over 4 KiB: kept in part, not re-judgeable
    (path,) = recording_files(d)
    return path


def test_partial_records_are_rejudged_or_skipped(tmp_path: Path) -> None:
    report = replay_paths([_session(tmp_path / "a", 2048)])
    assert (
        report.counts["rejected-ok"] == 2
        and report.counts["skipped"] == 1
        and report.exit_code == 0
    )
    # The same recording against a cap the payload now fits: a regression, named.
    report = replay_paths([_session(tmp_path / "b", 1 << 20)])
    assert report.exit_code != 0
    reasons = [r for case in report.cases for r in case.reasons]
    assert any(
        "payload of 10000 bytes was too_large, now fits planner.max_payload_bytes 1048576" in r
        for r in reasons
    ), reasons
