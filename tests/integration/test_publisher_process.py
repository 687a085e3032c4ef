"""The dedicated publisher process end to end over real Zenoh on loopback.

A daemon with ``stream.publisher: process`` (fed ``lead_ns`` ahead, idle or
moving): queue and replace keep their semantics exactly (no jump, no gap,
each task's setpoints are its trajectory at their stamps, ``seq`` and
``stamp_ns`` contiguous on the grid), Status and the log say who publishes
and how it is scheduled. Without real-time privileges the same runs
SCHED_OTHER and says so (``stream.realtime: off`` stands in for them).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

from tests.integration._support import (
    PERIOD_NS,
    check_values,
    collect_until_idle,
    quick_task,
    wait_idle,
)

pytestmark = pytest.mark.integration


def _status(client: Any) -> dict[str, Any]:
    with client.subscribe_status() as sub:
        return sub.get(5)


def _assert_contiguous(setpoints: list[dict[str, Any]]) -> None:
    seqs = [sp["seq"] for sp in setpoints]
    stamps = [sp["stamp_ns"] for sp in setpoints]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a gap in seq"
    assert np.all(np.diff(stamps) == PERIOD_NS), "stamps off the grid"
    p = np.array([sp["position"] for sp in setpoints])
    # 100 deg/s at most (quick_task): no jump between any two samples.
    assert np.abs(np.diff(p, axis=0)).max() <= 100.0 * PERIOD_NS / 1e9 + 1e-6


@pytest.mark.parametrize("realtime", ["auto", "off"])
def test_process_publisher_queue_and_replace_keep_their_semantics(
    start_daemon, realtime: str
) -> None:
    d, client = start_daemon(
        sets=[
            "stream.publisher=process",
            f"stream.realtime={realtime}",
            "stream.handover_s=1.0",  # the re-plan's budget: one no solve runs out of
            "stream.initial_position=[0,0]",
            "recording.enabled=false",
        ]
    )
    sched = _status(client)["scheduling"]
    assert sched["publisher"] == "process", sched
    assert "dedicated publisher process" in sched["reason"] and "spin_us" in sched
    if realtime == "off":
        assert sched["policy"] == "SCHED_OTHER" and "switched off" in sched["reason"]
    assert "publisher process pid" in d.log()
    a = quick_task("p-a", [[0, 0], [25, 15]])
    b = quick_task("p-b", [[25, 15], [-10, 30]])
    long_task = quick_task("p-long", [[-10, 30], [40, -40]])
    long_task["limits"]["velocity"] = [15.0, 15.0]
    with client.subscribe_setpoints() as sps, client.subscribe_solutions() as sols:
        # No sps.settle(): silent before its first task, the daemon has nothing to settle
        # on (it waited out its 5 s); what is asserted on comes seconds after this.
        # One at a time: three 2 s budgets queued at once exceed planner.max_wait_ms (busy).
        got = {t["id"]: client.execute(t, timeout_s=10) for t in (a, b)}
        s_long = client.execute(long_task, timeout_s=10)
        assert s_long["status"] in ("optimal", "feasible"), s_long
        while True:  # well under way, then replace
            sp = sps.get(5)
            if sp["task_id"] == "p-long" and sp["t"] > 0.5:
                break
        s_new = client.execute(quick_task("p-new", [[0, 0], [10, -30]], mode="replace"), 10)
        assert s_new["status"] in ("optimal", "feasible"), s_new
        setpoints = collect_until_idle(sps, {"p-new"}, timeout_s=30)
        time.sleep(0.1)
        assert [s["task_id"] for s in sols.drain()].count("p-new") == 1
    wait_idle(client)
    _assert_contiguous(setpoints)
    ids = [sp["task_id"] for sp in setpoints]
    switch = ids.index("p-new")
    assert ids[switch - 1] == "p-long", "switched mid-motion, not from a hold"
    assert setpoints[switch]["stamp_ns"] == s_new["start_stamp_ns"]
    assert check_values(setpoints, s_new) > 0
    assert check_values(setpoints, s_long) > 0
    for sol in (got["p-a"], got["p-b"]):
        assert sol["status"] in ("optimal", "feasible")
    np.testing.assert_allclose(setpoints[-1]["position"], [10, -30], atol=1e-9)
    st = _status(client)
    assert st["setpoints_published"] > 0 and st["lateness_us"]["since_start"]["samples"] > 0
