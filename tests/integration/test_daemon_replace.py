"""Replace mid-motion and while idle, on a daemon with a 1 s hand-over (an infeasible
replace, which needs no re-plan in time, is in test_daemon.py)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.integration._support import (
    DaemonProcess,
    assert_continuous_and_within_limits,
    check_values,
    collect_until_idle,
    go_to,
    missed_hand_over,
    quick_task,
    serving,
    trajectory_of,
)
from tjd.client import Client

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def handover_daemon(tmp_module: Path) -> Iterator[tuple[DaemonProcess, Client]]:
    """A daemon with a 1 s hand-over: a replace's re-plan budget is the time left until then,
    which must be one no solve runs out of on a loaded machine (0.2 s was not, 4 times in a
    row). Shared by the replace tests: each moves (go_to) from wherever it is first."""
    d = DaemonProcess(tmp_module, sets=["stream.handover_s=1.0"])
    with serving(d) as daemon_client:
        yield daemon_client
    assert d.proc.returncode == 0, d.log()


def replace_until_in_time(
    client: Client, task: dict[str, Any], attempts: int = 4, still_moving: Any = lambda: True
) -> dict[str, Any]:
    """Execute replace ``task`` (ids ``<id>-0``, ``<id>-1``, ...) until its re-plan makes the
    hand-over."""
    for i in range(attempts):
        sol = client.execute(dict(task, id=f"{task['id']}-{i}"), timeout_s=10)
        if not missed_hand_over(sol) or not still_moving():
            return sol
    return sol


def test_replace_mid_motion_switches_without_a_jump(handover_daemon) -> None:
    _, client = handover_daemon
    go_to(client, [-40.0, -40.0], "home-replace")
    long_task = quick_task("r-long", [[-40, -40], [40, 40], [-40, 40]])
    long_task["limits"]["velocity"] = [
        15.0,
        15.0,
    ]  # ~12 s: room for a replace that misses its hand-over
    with client.subscribe_setpoints() as sps, client.subscribe_solutions() as sols:
        sps.settle()
        s1 = client.execute(long_task, timeout_s=10)
        assert s1["status"] in ("optimal", "feasible"), s1
        assert s1["duration"] > 8.0
        end_mono = time.monotonic() + s1["duration"]
        # Wait until it is well under way (moving fast), then replace.
        while True:
            sp = sps.get(5)
            if sp["task_id"] == "r-long" and sp["t"] > 1.5:
                break
        s2 = replace_until_in_time(
            client,
            quick_task("r-new", [[0, 0], [10, -30]], mode="replace"),
            still_moving=lambda: time.monotonic() < end_mono - 2.0,
        )
        assert s2["status"] in ("optimal", "feasible"), s2
        new_id = s2["task_id"]
        setpoints = collect_until_idle(sps, {new_id}, timeout_s=20)
        time.sleep(0.1)
        assert (
            len([s for s in sols.drain() if s["task_id"] == new_id]) == 1
        )  # one Solution per task
    ids = [sp["task_id"] for sp in setpoints]
    switch = ids.index(new_id)
    assert ids[switch - 1] == "r-long", "switched from the moving trajectory, not from a hold"
    before, after = setpoints[switch - 1], setpoints[switch]
    assert after["stamp_ns"] == s2["start_stamp_ns"] and after["t"] == 0.0
    assert np.abs(before["velocity"]).max() > 5.0, "the hand-over really was mid-motion"
    # The re-plan started from the commanded state at the hand-over: old trajectory at that stamp.
    t_old = (after["stamp_ns"] - s1["start_stamp_ns"]) / 1e9
    p, v, a = trajectory_of(s1).evaluate(t_old)
    np.testing.assert_allclose(after["position"], p, atol=1e-9)
    np.testing.assert_allclose(after["velocity"], v, atol=1e-6)
    np.testing.assert_allclose(after["acceleration"], a, atol=1e-6)
    check_values(setpoints, s2)
    assert_continuous_and_within_limits(setpoints)
    # The first waypoint given (0, 0) was replaced by the commanded position, the last is kept.
    np.testing.assert_allclose(setpoints[-1]["position"], [10, -30], atol=1e-9)


def test_replace_while_idle_starts_from_the_held_position(handover_daemon) -> None:
    _, client = handover_daemon
    go_to(client, [12.0, -7.0], "home-idle-replace")
    with client.subscribe_setpoints() as sps:
        sps.settle()
        sol = replace_until_in_time(
            client, quick_task("idle-replace", [[80, 80], [0, 0]], mode="replace")
        )
        assert sol["status"] in ("optimal", "feasible"), sol
        setpoints = collect_until_idle(sps, {sol["task_id"]})
    np.testing.assert_allclose(
        sol["knots"][0], [12.0, -7.0], atol=1e-12
    )  # (80, 80) meant "from here"
    first = next(sp for sp in setpoints if sp["task_id"] == sol["task_id"])
    assert first["stamp_ns"] == sol["start_stamp_ns"]
    np.testing.assert_allclose(first["position"], [12.0, -7.0], atol=1e-9)
    check_values(setpoints, sol)
    assert_continuous_and_within_limits(setpoints)
