"""Worker death: planner workers killed with SIGKILL, again and again, under plan load.

Every plan query gets exactly one answer (counted on a raw Zenoh get, not
through the client's first-reply helper); the only failures are ``internal``
answers naming the dead worker, at most one per kill; Status
``planner_restarts`` counts every kill; plans after the kills succeed.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from typing import Any

import pytest

from tests.integration._support import live_processes, quick_task

from .conftest import fresh_status

pytestmark = pytest.mark.integration

KILLS = 5
CLIENT_THREADS = 4
WORKERS = 2


def worker_pids(daemon_pid: int) -> list[int]:
    """Pids of the daemon's planner workers (its spawned children, not the resource tracker)."""
    out = []
    for pid, fields in live_processes():
        if int(fields[1]) != daemon_pid or fields[0] == b"Z":
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if b"spawn_main" in f.read():
                    out.append(pid)
        except OSError:
            continue
    return sorted(out)


def plan_all_replies(
    client: Any, task: dict[str, Any], timeout_s: float = 30.0
) -> list[dict[str, Any]]:
    """Every reply to one plan query (the get ends when the daemon finalises the query)."""
    replies = client.session.get(
        f"{client.prefix}/plan", payload=json.dumps(task), timeout=timeout_s
    )
    out = []
    for reply in replies:
        sample = reply.ok if reply.ok is not None else reply.err
        if sample is not None:
            out.append(json.loads(sample.payload.to_bytes()))
    return out


def _load(
    client: Any,
    n: int,
    stop: threading.Event,
    answers: dict[str, list[dict[str, Any]]],
    lock: threading.Lock,
) -> None:
    i = 0
    while not stop.is_set():
        tid = f"wk-{n}-{i}"
        # The GA plans for a good fraction of a second: the workers are always busy.
        task = quick_task(
            tid, [[0, 0], [10, 5], [20, -5], [5, 5], [0, 0]], method="ga", budget_ms=2000
        )
        got = plan_all_replies(client, task)
        with lock:
            answers[tid] = got
        i += 1


def test_workers_killed_repeatedly_under_load(daemon_factory) -> None:
    d, client = daemon_factory(
        sets=[f"planner.workers={WORKERS}", "stream.queue_max=64", "planner.max_wait_ms=600000"]
    )
    t0 = time.time_ns()
    pids0 = worker_pids(d.proc.pid)
    assert len(pids0) == WORKERS, pids0
    answers: dict[str, list[dict[str, Any]]] = {}
    lock = threading.Lock()
    stop = threading.Event()
    threads = [
        threading.Thread(target=_load, args=(client, n, stop, answers, lock), daemon=True)
        for n in range(CLIENT_THREADS)
    ]
    for th in threads:
        th.start()
    killed: list[int] = []
    replaced_after_s: list[float] = []
    try:
        deadline = time.monotonic() + 60
        while len(answers) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        for k in range(KILLS):
            pids = worker_pids(d.proc.pid)
            victim = pids[k % len(pids)]
            os.kill(victim, signal.SIGKILL)
            t_kill = time.monotonic()
            killed.append(victim)
            # Wait for the replacement process (a new pid among the children).
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                now = worker_pids(d.proc.pid)
                if len(now) == WORKERS and victim not in now:
                    break
                time.sleep(0.005)
            replaced_after_s.append(time.monotonic() - t_kill)
            assert victim not in worker_pids(d.proc.pid)
            # Load between kills: two more plans answered (however fast the machine is).
            with lock:
                target = len(answers) + 2
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                with lock:
                    if len(answers) >= target:
                        break
                time.sleep(0.01)
    finally:
        stop.set()
        for th in threads:
            th.join(60)
    ready_ms = [
        int(m)
        for m in re.findall(r"planner worker \d+ ready, (\d+) ms after it was started", d.log())
    ]
    print(
        f"\nworker replaced (new process) after {[round(x * 1000) for x in replaced_after_s]} ms; "
        f"ready {ready_ms} ms after its start"
    )

    assert len(answers) >= 2 * KILLS + 2, f"too little load: {len(answers)} plans"
    counts = {tid: len(v) for tid, v in answers.items() if len(v) != 1}
    assert not counts, f"plans without exactly one answer: {counts}"
    internal = [v[0] for v in answers.values() if v[0]["status"] not in ("optimal", "feasible")]
    for sol in internal:
        assert (
            sol["error"]["code"] == "internal"
            and "planner worker died (killed by signal 9)" in sol["error"]["message"]
        ), sol
    assert 1 <= len(internal) <= KILLS, f"{len(internal)} internal answers for {KILLS} kills"
    st = fresh_status(client, t0, until=lambda s: s["planner_restarts"] >= KILLS)
    assert st["planner_restarts"] == KILLS, st
    # Healed: plans succeed again, on new workers.
    for i in range(6):
        sol = client.plan(
            quick_task(f"wk-after-{i}", [[0, 0], [10, 10]], budget_ms=2000), timeout_s=30
        )
        assert sol["status"] in ("optimal", "feasible"), sol
    assert not set(worker_pids(d.proc.pid)) & set(killed)
    print(f"{len(answers)} plans under load, {len(internal)} answered internal for {KILLS} kills")
