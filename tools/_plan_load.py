"""tools/bench_daemon.py's plan load: the 20 plans/s of the load rows, the round trip and
throughput of ``--planning``."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from typing import Any

from _common import OK_STATUSES, percentile

from tjd.client import Client

__all__ = ["bench_round_trip", "bench_throughput", "query_load"]


def bench_round_trip(client: Client, task: dict[str, Any], n: int) -> dict[str, float]:
    payload = json.dumps(task)
    times = []
    solve = []
    for _ in range(n):
        t0 = time.perf_counter()
        sol = client.plan(payload, timeout_s=30)
        times.append((time.perf_counter() - t0) * 1e3)
        solve.append(sol.get("solve_ms") or 0.0)
    return {
        "p50_ms": percentile(times, 50),
        "p99_ms": percentile(times, 99),
        "solve_p50_ms": percentile(solve, 50),
        "status": sol["status"],
    }


def bench_throughput(
    client: Client, task: dict[str, Any], seconds: float, in_flight: int
) -> dict[str, float]:
    payload = json.dumps(task)
    outcomes: Counter[str] = Counter()  # by status and error code: messages carry numbers
    examples: dict[str, str] = {}  # the first message of each failed outcome
    stop = time.monotonic() + seconds
    lock = threading.Lock()

    def worker() -> None:
        while time.monotonic() < stop:
            message = None
            try:
                sol = client.plan(payload, timeout_s=30)
                outcome = sol["status"]
                if outcome not in OK_STATUSES:
                    error = sol.get("error") or {}
                    outcome += f" ({error.get('code', '?')})"
                    message = error.get("message")
            except Exception as exc:  # a timeout or a broken session: counted, not fatal
                outcome, message = type(exc).__name__, str(exc)
            with lock:
                outcomes[outcome] += 1
                if message is not None:
                    examples.setdefault(outcome, message)

    t0 = time.monotonic()
    threads = [threading.Thread(target=worker) for _ in range(in_flight)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.monotonic() - t0
    done = sum(outcomes[s] for s in OK_STATUSES)
    return {
        "plans_per_s": done / wall,
        "errors": sum(outcomes.values()) - done,
        "outcomes": dict(outcomes),
        "examples": examples,
        "in_flight": in_flight,
    }


def query_load(
    client: Client, task: dict[str, Any], rate: float, stop: threading.Event, counter: list[int]
) -> None:
    payload = json.dumps(task)
    period = 1.0 / rate
    nxt = time.monotonic()
    pending: list[threading.Thread] = []

    def one() -> None:
        try:
            client.plan(payload, timeout_s=30)
            counter[0] += 1
        except Exception:
            pass

    while not stop.is_set():
        th = threading.Thread(target=one, daemon=True)
        th.start()
        pending.append(th)
        nxt += period
        stop.wait(max(0.0, nxt - time.monotonic()))
    for th in pending:
        th.join(timeout=30)
