"""Minor faults: payloads labelled with a non-JSON Zenoh encoding; SIGHUPs that change nothing.

- A task or plan query labelled text/plain or application/cbor (even when its
  bytes are JSON) is ``invalid_json`` naming the encoding, and recorded with it;
  unlabelled (zenoh/bytes) and application/json payloads are read as before.
- Reloads that change nothing, only restart-only keys, or nothing a plan
  depends on (recording.setpoint_every, log.level) keep the recording file;
  one that changes the planner section starts exactly one new file.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
import zenoh

from tests.integration._support import quick_task
from tjd.recording import read_recording, recording_files

from .conftest import round_trip_task

pytestmark = pytest.mark.integration


def _reply(client, payload: str, encoding) -> dict:
    replies = list(
        client.session.get(
            f"{client.prefix}/plan", payload=payload, encoding=encoding, timeout=10.0
        )
    )
    assert len(replies) == 1, replies
    r = replies[0]
    return json.loads((r.ok if r.ok is not None else r.err).payload.to_bytes())


def test_non_json_encodings_are_invalid_json_naming_them(daemon_factory) -> None:
    d, client = daemon_factory(sets=["stream.initial_position=[0,0]"])
    body = json.dumps(round_trip_task("labelled", [2.0, 2.0]))
    with client.subscribe_solutions() as sols:
        for enc in ("text/plain", "application/cbor"):
            client.session.put(f"{client.prefix}/task", body, encoding=zenoh.Encoding(enc))
            sol = sols.get(10.0)
            assert sol["status"] == "rejected" and sol["task_id"] is None, sol
            assert (
                sol["error"]["code"] == "invalid_json"
                and f"payload encoding '{enc}' on {client.prefix}/task is not JSON"
                in sol["error"]["message"]
            )
        client.session.put(f"{client.prefix}/task", body)  # not labelled: zenoh/bytes, read as JSON
        assert sols.get(10.0)["status"] in ("optimal", "feasible")
    plan = json.dumps(quick_task("labelled-plan", [[0, 0], [5, 5]]))
    err = _reply(client, plan, zenoh.Encoding.TEXT_PLAIN)
    assert err["error"]["code"] == "invalid_json" and "'text/plain'" in err["error"]["message"], err
    assert _reply(client, plan, zenoh.Encoding.APPLICATION_JSON.with_schema("tjd.Task"))[
        "status"
    ] in ("optimal", "feasible")
    client.close()
    assert d.terminate() == 0
    rejected = [
        m
        for f in recording_files(d.recdir)
        for _, _, m in read_recording(f).by_topic("/tjd/rejected")
        if m.get("encoding")
    ]
    assert sorted((m["key"].rsplit("/", 1)[1], m["encoding"]) for m in rejected) == [
        ("plan", "text/plain"),
        ("task", "application/cbor"),
        ("task", "text/plain"),
    ]


def test_reloads_that_change_nothing_keep_the_file(daemon_factory, tmp_path: Path) -> None:
    cfg = tmp_path / "tjd.yaml"
    cfg.write_text("planner:\n  budget_ms: 100\n")
    d, _client = daemon_factory(args=["--config", str(cfg)])

    def hup(times: int) -> None:
        # One at a time: each waits for the previous reload's last line (signals sent
        # closer together may be coalesced into one reload, which is fine but not counted).
        for _ in range(times):
            n = d.log().count("SIGHUP: configuration reloaded")
            d.proc.send_signal(signal.SIGHUP)
            deadline = time.monotonic() + 10
            while (
                d.log().count("SIGHUP: configuration reloaded") <= n and time.monotonic() < deadline
            ):
                time.sleep(0.02)

    hup(10)  # nothing changed
    cfg.write_text(
        "planner:\n  budget_ms: 100\nstream:\n  queue_max: 3\n"
    )  # restart-only: not applied
    hup(3)
    cfg.write_text("planner:\n  budget_ms: 100\nrecording:\n  setpoint_every: 2\n")
    hup(2)  # applied, but no plan changes: the file's config still tells replay the truth
    assert len(recording_files(d.recdir)) == 1, recording_files(d.recdir)
    cfg.write_text("planner:\n  budget_ms: 50\n")  # effective
    hup(5)
    files = recording_files(d.recdir)
    assert len(files) == 2, files
    assert d.log().count("SIGHUP: configuration reloaded") == 20
