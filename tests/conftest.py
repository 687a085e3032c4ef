"""Shared fixtures: the paper's task and small helpers."""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Integration tests start `python -m tjd` subprocesses: make sure they import
# this checkout's package even when it is not installed.
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER_TASK = {
    "id": "paper",
    "joints": ["j1", "j2", "j3"],
    "waypoints": [[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]],
    "limits": {"velocity": [100, 95, 100], "acceleration": [70, 75, 75], "jerk": [400, 400, 400]},
    "weights": {"time": 1.0, "jerk": 0.02},
    "min_interval": 0.05,
    "budget_ms": 5000,
}


@pytest.fixture
def paper_task() -> dict:
    return copy.deepcopy(PAPER_TASK)
