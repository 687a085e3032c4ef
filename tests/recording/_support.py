"""Shared by the recorder tests: example messages of every topic, and a bounded wait."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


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


def wait_for(cond: Callable[[], object], timeout: float = 5.0) -> bool:
    """Poll ``cond`` every 10 ms until it holds or ``timeout`` [s] passes; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()
