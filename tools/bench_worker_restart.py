#!/usr/bin/env python3
"""How fast a killed planner worker is replaced (tjd.daemon.workers.PlannerPool).

Kills the only worker of a 1-worker pool with SIGKILL, ``--rounds`` times, and
measures, from the kill: when the job it held was answered (``internal``),
when the new process existed, when it was ready (planning stack imported),
and when the next plan was answered. Prints medians and maxima in [ms].

    .venv/bin/python tools/bench_worker_restart.py [--rounds N]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tjd.daemon.workers import PlannerPool
from tjd.errors import ErrorCode

TASK = {
    "id": "bench",
    "joints": ["a", "b"],
    "waypoints": [[0, 0], [10, 5], [20, -5], [0, 0]],
    "limits": {"velocity": [10, 10], "acceleration": [100, 100]},
    "method": "ga",
    "budget_ms": 2000,
}


def _wait(pred, timeout_s: float = 60.0) -> float:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise TimeoutError("timed out")
        time.sleep(0.001)
    return time.monotonic()


def one_round(pool: PlannerPool, rows: dict[str, list[float]]) -> None:
    """SIGKILL the pool's only worker while it holds a job; append each row's time [s]."""
    done = threading.Event()
    answers: list[dict] = []

    def answered(solution: dict) -> None:
        answers.append(solution)
        done.set()

    pool.submit(TASK, budget_ms=2000, callback=answered, task_id="victim")
    _wait(lambda: pool._slots[0] is not None and pool._slots[0].job is not None)
    old = pool._slots[0].proc.pid
    time.sleep(0.05)
    os.kill(old, signal.SIGKILL)
    t0 = time.monotonic()
    rows["answered internal"].append(_wait(done.is_set) - t0)
    assert answers[0].error["code"] == ErrorCode.INTERNAL, answers
    rows["new process"].append(
        _wait(lambda: bool(pool.worker_pids) and pool.worker_pids[0] != old) - t0
    )
    rows["new worker ready"].append(
        _wait(lambda: pool._slots[0] is not None and pool._slots[0].ready) - t0
    )
    nxt = threading.Event()
    pool.submit(
        dict(TASK, method="sqp"), budget_ms=2000, callback=lambda s: nxt.set(), task_id="next"
    )
    rows["next plan answered"].append(_wait(nxt.is_set) - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    rows: dict[str, list[float]] = {
        "answered internal": [],
        "new process": [],
        "new worker ready": [],
        "next plan answered": [],
    }
    with PlannerPool(1, None) as pool:
        pool.start()
        for _ in range(args.rounds):
            one_round(pool, rows)
    print(f"{args.rounds} rounds, load average {os.getloadavg()[0]:.1f}\n")
    print("| after SIGKILL of the worker | median ms | max ms |\n| --- | --- | --- |")
    for name, xs in rows.items():
        print(f"| {name} | {1000 * statistics.median(xs):.0f} | {1000 * max(xs):.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
