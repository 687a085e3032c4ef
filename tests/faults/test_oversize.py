"""Size before work: payloads far over ``planner.max_payload_bytes`` on ``<prefix>/task`` and
``/plan``.

Each is answered ``too_large`` once; the recording keeps its size, sha256 and
first 256 bytes only, so with a size cap far smaller than the payloads no file
is deleted and a legitimate task and its Solution stay recorded; the daemon's
memory returns to its baseline; the setpoint stream keeps its exact period.
"""

from __future__ import annotations

import base64
import hashlib
import time

import pytest

from tests.integration._support import wait_idle
from tjd.recording import read_recording, recording_files

from .conftest import assert_contiguous, fresh_status, round_trip_task, rss_kb

pytestmark = pytest.mark.integration

BIG = 32 << 20  # [bytes] each
N_BIG = 8  # half on /task, half on /plan
CAP = 4 << 20  # recording.max_total_bytes: a fraction of ONE payload
RSS_BOUND_KB = 48 * 1024


def _payload(i: int) -> bytes:
    # Unterminated: the client cannot read an id either, so it waits for the id-less answer.
    head = f'{{"id": "big-{i}", "junk": "'.encode()
    return head + bytes([97 + i % 26]) * (BIG - len(head))


def test_big_payloads_cost_neither_memory_nor_the_record(daemon_factory) -> None:
    d, client = daemon_factory(
        sets=[
            "stream.initial_position=[0,0]",
            f"recording.max_total_bytes={CAP}",
            "recording.rotate_bytes=1048576",
            "recording.flush_seconds=0.2",
        ]
    )
    legit = client.execute(round_trip_task("legit", [3.0, -3.0]), timeout_s=10)
    assert legit["status"] in ("optimal", "feasible"), legit
    wait_idle(client)
    # The baseline after one big payload of each kind: Zenoh's first reassembly buffers are not
    # a leak.
    for i, key in ((100, "task"), (101, "plan")):
        (client.execute if key == "task" else client.plan)(_payload(i), timeout_s=30)
    time.sleep(0.5)
    rss_before = rss_kb(d.proc.pid)
    st0 = fresh_status(client, time.time_ns())
    sent = {}
    with client.subscribe_setpoints() as sps:
        sps.get(2.0)
        for i in range(N_BIG):
            data = _payload(i)
            sent[i] = data
            sol = (
                client.execute(data, timeout_s=30)
                if i % 2 == 0
                else client.plan(data, timeout_s=30)
            )
            assert sol["status"] == "rejected" and sol["error"]["code"] == "too_large", sol
            assert f"payload of {BIG} bytes" in sol["error"]["message"] and sol["task_id"] is None
        stream = sps.drain()
    time.sleep(0.5)
    rss_after = rss_kb(d.proc.pid)
    st1 = fresh_status(
        client,
        time.time_ns(),
        until=lambda s: s["tasks_received"] >= st0["tasks_received"] + N_BIG // 2,
    )
    print(
        f"\nRSS {rss_before} -> {rss_after} kB after {N_BIG} x {BIG >> 20} MiB; "
        f"max_lateness_us {st0['max_lateness_us']:.0f} -> {st1['max_lateness_us']:.0f}, "
        f"deadline_misses {st0['deadline_misses']} -> {st1['deadline_misses']}; "
        f"{len(stream)} setpoints"
    )
    assert rss_after - rss_before < RSS_BOUND_KB, (rss_before, rss_after)
    assert_contiguous(stream)
    assert st1["tasks_received"] == st0["tasks_received"] + N_BIG // 2
    assert st1["recording_dropped"] == 0

    client.close()
    assert d.terminate() == 0, d.log()
    assert "recording cap" not in d.log(), "the size cap deleted a file"
    files = recording_files(d.recdir)
    total = sum(f.stat().st_size for f in files)
    assert total < CAP, f"{len(files)} files, {total} bytes"
    recs = [read_recording(f) for f in files]
    tasks = {m.get("id") for r in recs for _, _, m in r.by_topic("/tjd/task")}
    sols = {m.get("task_id") for r in recs for _, _, m in r.by_topic("/tjd/solution")}
    assert "legit" in tasks and "legit" in sols
    rejected = [
        m
        for r in recs
        for _, _, m in r.by_topic("/tjd/rejected")
        if m["error"]["code"] == "too_large"
    ]
    by_sha = {m["sha256"]: m for m in rejected}
    for i, data in sent.items():
        m = by_sha[hashlib.sha256(data).hexdigest()]
        assert m["size_bytes"] == BIG and m["truncated"] is True
        assert base64.b64decode(m["payload_base64"]) == data[:256]
        assert m["key"] == f"{client.prefix}/{'task' if i % 2 == 0 else 'plan'}"
    print(f"recording: {len(files)} files, {total} bytes in all, {len(rejected)} too_large records")
