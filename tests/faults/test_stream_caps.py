"""Caps that match what the stream carries, over Zenoh.

- Joint names beyond 64 characters or outside A-Z a-z 0-9 _ - . / : are
  ``invalid_value`` naming the joint's index (every setpoint repeats them: 8
  names of 4 KiB made 33 KB setpoints).
- joints x stream.rate_hz: a config whose ``planner.max_joints`` the stream
  cannot carry at its rate is refused (on SIGHUP: the old one is kept),
  naming both keys and the product. (The per-task check of the same rule is
  in tests/core/test_task.py.)
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from tests.integration._support import quick_task

pytestmark = pytest.mark.integration


def wide_task(task_id: str, n: int) -> dict[str, Any]:
    return {
        "id": task_id,
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": [[0.0] * n, [1.0] * n],
        "limits": {"velocity": [10.0] * n, "acceleration": [100.0] * n},
        "budget_ms": 2000,
    }


def test_long_or_odd_joint_names_are_refused(daemon_factory) -> None:
    d, client = daemon_factory(sets=["stream.initial_position=[0,0]"])
    for bad in ("n" * 4096, "has space"):
        t = quick_task(f"names-{len(bad)}", [[0, 0], [1, 1]])
        t["joints"] = ["j1", bad]
        for sol in (client.execute(t, timeout_s=10), client.plan(t, timeout_s=10)):
            assert sol["status"] == "rejected" and sol["task_id"] == t["id"], sol
            err = sol["error"]
            assert err["code"] == "invalid_value" and err["path"] == "/joints/1", err
            assert "must be 1 to 64 characters of A-Z a-z 0-9 _ - . / :" in err["message"]
    assert d.proc.poll() is None


def test_joints_times_rate_checked_on_start_and_on_sighup(daemon_factory, tmp_path: Path) -> None:
    cfg = tmp_path / "tjd.yaml"
    cfg.write_text("planner:\n  max_joints: 16\n")
    d, client = daemon_factory(args=["--config", str(cfg)], sets=["stream.rate_hz=1000"])
    sol = client.plan(wide_task("wide-17", 17), timeout_s=30)
    assert (
        sol["error"]["code"] == "too_large"
        and "17 joints exceed the limit of 16" in sol["error"]["message"]
    )
    # 32 joints at the daemon's 1 kHz: more than the stream carries; the reload is refused,
    # naming why.
    cfg.write_text("planner:\n  max_joints: 32\n")
    d.proc.send_signal(signal.SIGHUP)
    deadline = time.monotonic() + 10
    while "new config rejected" not in d.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert (
        "SIGHUP: new config rejected, keeping the old one: "
        "config planner.max_joints: 32 joints x stream.rate_hz 1000" in d.log()
    )
    sol = client.plan(wide_task("wide-20", 20), timeout_s=30)
    assert (
        sol["error"]["code"] == "too_large"
        and "20 joints exceed the limit of 16" in sol["error"]["message"]
    ), sol
    ok = client.plan(wide_task("wide-16", 16), timeout_s=30)
    assert ok["status"] in ("optimal", "feasible"), ok
    assert d.proc.poll() is None
