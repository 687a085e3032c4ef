"""Shared by the recorder tests: example messages of every topic, and a bounded wait."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from pathlib import Path

from tests._schema_examples import SOLUTION, TASK

REPO = Path(__file__).resolve().parents[2]


def task_msg(i: int) -> dict:
    """The contract's example task (tests/_schema_examples.py) as ``t-<i>``."""
    return {**copy.deepcopy(TASK), "id": f"t-{i}"}


def solution_msg(i: int) -> dict:
    """The contract's example Solution, answering ``task_msg(i)``."""
    return {**copy.deepcopy(SOLUTION), "task_id": f"t-{i}"}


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
