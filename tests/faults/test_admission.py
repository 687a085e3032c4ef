"""Admission with honest waits, and health that sees a late stream.

- Concurrent plan queries and tasks with large budgets on one worker: a job
  whose expected queue wait plus budget exceeds ``planner.max_wait_ms`` is
  answered ``busy`` at once, with the numbers; every job gets exactly one answer.
- The setpoint loop stalled (test hook TJD_FAULT_STALL_S + SIGUSR1): the
  samples after it are late, Status ``stream_unhealthy`` names the cause and
  the log says so.
"""

from __future__ import annotations

import itertools
import json
import re
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from tests.integration._support import quick_task, wait_idle

from .conftest import fresh_status, round_trip_task
from .test_worker_kill import plan_all_replies

pytestmark = pytest.mark.integration

MAX_WAIT_MS = 3000
BUDGET_MS = 2000
N_QUERIES = 12
BUSY_RE = re.compile(
    r"expected queue wait (\d+) ms \+ budget (\d+) ms exceeds planner.max_wait_ms (\d+)"
)


def _ga(tid: str) -> dict[str, Any]:
    # Takes a good fraction of a second to plan: the first job still runs when the others arrive.
    return quick_task(
        tid, [[0, 0], [10, 5], [20, -5], [5, 5], [0, 0]], method="ga", budget_ms=BUDGET_MS
    )


def test_queries_beyond_the_wait_bound_are_busy_at_once(daemon_factory) -> None:
    _d, client = daemon_factory(
        sets=["planner.workers=1", f"planner.max_wait_ms={MAX_WAIT_MS}", "stream.queue_max=64"]
    )
    answers: dict[str, list[dict[str, Any]]] = {}
    took_s: dict[str, float] = {}
    lock = threading.Lock()

    def ask(i: int) -> None:
        t0 = time.monotonic()
        got = plan_all_replies(client, _ga(f"adm-{i}"))
        with lock:
            answers[f"adm-{i}"] = got
            took_s[f"adm-{i}"] = time.monotonic() - t0

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(N_QUERIES)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(120)
    assert sorted(answers) == sorted(f"adm-{i}" for i in range(N_QUERIES))
    assert all(len(v) == 1 for v in answers.values()), {k: len(v) for k, v in answers.items()}
    ok = [k for k, v in answers.items() if v[0]["status"] in ("optimal", "feasible")]
    busy = {k: v[0] for k, v in answers.items() if k not in ok}
    assert ok and busy, (ok, busy)
    for k, sol in busy.items():
        assert sol["error"]["code"] == "busy" and sol["task_id"] == k, sol
        m = BUSY_RE.search(sol["error"]["message"])
        assert m, sol["error"]["message"]
        wait, budget, bound = map(int, m.groups())
        assert budget == BUDGET_MS and bound == MAX_WAIT_MS and wait + budget > bound
    print(
        f"\n{len(ok)} admitted (answered in {sorted(round(took_s[k], 2) for k in ok)} s), "
        f"{len(busy)} busy (answered in at most {max(took_s[k] for k in busy):.3f} s)"
    )

    # Tasks on <prefix>/task: the same rule, answered on <prefix>/solution.
    with client.subscribe_solutions() as sols:
        for i in range(4):
            client.put_task(
                round_trip_task(f"adm-task-{i}", [2.0 + i, 1.0], method="ga", budget_ms=BUDGET_MS)
            )
        got: dict[str, dict[str, Any]] = {}
        deadline = time.monotonic() + 60
        while len(got) < 4 and time.monotonic() < deadline:
            s = sols.get(max(0.01, deadline - time.monotonic()))
            got[s["task_id"]] = s
    codes = [(got[f"adm-task-{i}"]["error"] or {}).get("code") for i in range(4)]
    assert codes[0] is None or codes[0] == "start_mismatch", got["adm-task-0"]
    assert "busy" in codes, codes
    for i, c in enumerate(codes):
        if c == "busy":
            assert BUSY_RE.search(got[f"adm-task-{i}"]["error"]["message"]), got[f"adm-task-{i}"]


def test_a_late_stream_is_unhealthy_with_its_cause(daemon_factory) -> None:
    d, client = daemon_factory(
        sets=["stream.initial_position=[0,0]", "stream.max_late_fraction=0.03"],
        env={"TJD_FAULT_STALL_S": "0.4"},
    )
    sol = client.execute(round_trip_task("late-warmup", [2.0, -2.0]), timeout_s=10)
    assert sol["status"] in ("optimal", "feasible"), sol
    wait_idle(client)
    d.proc.send_signal(signal.SIGUSR1)  # the loop sleeps 0.4 s: 200 samples at 500 Hz come late
    st = fresh_status(client, time.time_ns(), until=lambda s: s["stream_unhealthy"] is not None)
    assert st["stream_unhealthy"] is not None, st
    assert (
        "setpoint stream late" in st["stream_unhealthy"]
        and "stream.max_late_fraction 3 %" in st["stream_unhealthy"]
    )
    assert st["stream_late_fraction"] > 0.03
    deadline = time.monotonic() + 5
    while "unhealthy: setpoint stream late" not in d.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "unhealthy: setpoint stream late" in d.log()
    print(f"\nafter a 0.4 s stall: {st['stream_unhealthy']}")
    json.dumps(st)  # Status stays plain JSON


def test_a_late_stream_stops_the_watchdog_pings(daemon_factory, tmp_path) -> None:
    """With systemd's watchdog (WATCHDOG_USEC 400 ms: pings every 0.2 s), a 0.9 s stall
    (shorter than the loop-stall detector's 1 s) leaves 450 late samples (18 %) in the
    5 s window: pings stop while they are in it, then resume."""
    import socket

    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.05)
    pings: list[float] = []

    def pump(seconds: float, until: Callable[[], bool] | None = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = sock.recv(4096).decode()
            except TimeoutError:
                continue
            if "WATCHDOG=1" in msg.split("\n"):
                pings.append(time.monotonic())
                if until is not None and until():
                    return

    def largest_gap_s(t_stall: float) -> float:
        """The longest time without a ping since ``t_stall`` and up to the last ping [s]."""
        after = [t for t in pings if t > t_stall]
        return max((b - a for a, b in itertools.pairwise([t_stall, *after])), default=0.0)

    try:
        d, client = daemon_factory(
            sets=[
                "stream.initial_position=[0,0]",
                "stream.max_late_fraction=0.1",
                "recording.enabled=false",
            ],
            env={"TJD_FAULT_STALL_S": "0.9", "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"},
        )
        sol = client.execute(round_trip_task("wd-warmup", [2.0, -2.0]), timeout_s=10)
        assert sol["status"] in ("optimal", "feasible"), sol
        wait_idle(client)
        # Healthy first (a loaded machine may need a while after start and the first task).
        st = fresh_status(
            client, time.time_ns(), timeout_s=30, until=lambda s: s["stream_unhealthy"] is None
        )
        assert st["stream_unhealthy"] is None, st
        pings.clear()
        pump(1.0)
        assert pings, "no watchdog pings before the stall"
        t_stall = time.monotonic()
        d.proc.send_signal(signal.SIGUSR1)
        # Until the pings resumed after a pause that long (a later ping cannot shorten the
        # largest gap), or 15 s: then the asserts below say what was missing.
        pump(15.0, until=lambda: largest_gap_s(t_stall) > 2.0)
    finally:
        sock.close()
    after = [t for t in pings if t > t_stall]
    assert after, "pings never resumed"
    gap = largest_gap_s(t_stall)
    assert gap > 2.0, f"pings went on through the late stream (largest gap {gap:.2f} s)"
    assert "unhealthy: setpoint stream late" in d.log()
    print(f"\nwatchdog pings paused {gap:.1f} s after a 0.9 s stall")
