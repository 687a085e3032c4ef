"""A new shape's solver build, as operators and clients see it (issue 9), over Zenoh.

- A task from a moving start (a replace's hand-over state) of a new large
  shape whose budget cannot pay for the build is answered ``rejected`` /
  ``busy`` naming the shape, the build estimate and the budget: not
  ``infeasible``. The worker builds the solver after answering; the retry,
  queued behind the build, is planned with it.
- A build that hangs (the fault hook ``TJD_FAULT_HANG_BUILD_S``) is killed
  after ``max(planner.build_timeout_s, 10 x its estimate)``, its worker
  replaced, the kill logged with the shape and the time and counted in Status
  (``planner_build_timeouts``); while it builds, Status says so
  (``planner_building``) and admission counts the build's estimated time left.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.integration._support import GroupDaemon, collect_until_idle, quick_task, serving
from tjd.client import Client

from .conftest import fresh_status
from .test_worker_kill import worker_pids

pytestmark = pytest.mark.integration

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
from test_solvers import random_task  # noqa: E402


def _new_shape(task_id: str, n_waypoints: int, budget_ms: float, moving: bool) -> dict[str, Any]:
    """A seeded 7-joint task of ``n_waypoints`` (interior point: a new shape for a daemon,
    whose warm-up builds the paper task's); ``moving``: joint 1 starts at 20 deg/s."""
    task = random_task(7, n_waypoints, 0).to_dict()
    task.update(id=task_id, budget_ms=budget_ms)
    if moving:
        task["start"] = {"velocity": [20.0] + [0.0] * 6, "acceleration": [0.0] * 7}
    return task


@pytest.fixture(scope="module")
def one_worker(tmp_module: Path) -> Iterator[tuple[GroupDaemon, Client]]:
    """One planner worker, shared by the two tests below: each plans shapes of its own that
    the other does not plan (so neither finds its shape built), and only one executes."""
    with serving(GroupDaemon(tmp_module, sets=["planner.workers=1"])) as daemon_client:
        yield daemon_client


def test_a_moving_start_of_a_new_shape_is_busy_and_planned_on_retry(one_worker) -> None:
    _, client = one_worker
    cold = client.plan(_new_shape("cold", 50, 100.0, moving=True), timeout_s=60)
    assert cold["status"] == "rejected" and cold["error"]["code"] == "busy", cold
    message = cold["error"]["message"]
    assert "7 joints x 50 waypoints, interior" in message and "estimated 174 ms" in message
    assert "budget of 100 ms" in message and "being built" in message and "retry" in message
    # The retry (a budget no solve runs out of) waits for the build, then plans with it.
    again = client.plan(_new_shape("again", 50, 2000.0, moving=True), timeout_s=60)
    assert again["status"] == "optimal" and again["knots"] is not None, again
    # A start over the velocity limit is infeasible whatever is built.
    over = _new_shape("over", 60, 100.0, moving=True)
    over["start"]["velocity"][0] = 150.0
    sol = client.plan(over, timeout_s=60)
    assert sol["status"] == "infeasible" and "velocity limit" in sol["error"]["message"], sol


def test_a_replace_of_a_new_shape_mid_motion_is_busy_and_the_motion_continues(
    one_worker,
) -> None:
    # The default 0.05 s hand-over: the re-plan's budget (~45 ms) cannot pay for any
    # interior-point build (>= 0.1 s). 2 joints x 12 waypoints is the smallest 2-joint one.
    _, client = one_worker
    move = quick_task("move", [[0, 0], [40, 0]])
    move["limits"]["velocity"] = [15.0, 15.0]  # ~3 s: the replace comes mid-motion
    with client.subscribe_setpoints() as sps:
        # No sps.settle(): silent before its first task, the daemon has nothing to settle
        # on (it waited out its 5 s); what is asserted on comes seconds after this.
        first = client.execute(move, timeout_s=30)
        assert first["status"] in ("optimal", "feasible"), first
        while True:
            sp = sps.get(5)
            if sp["task_id"] == "move" and abs(sp["velocity"][0]) > 5.0:
                break
        new = quick_task("new-shape", [[0, 0]] + [[3.0 * i, -2.0 * i] for i in range(1, 12)])
        for bound in ("position_min", "position_max"):  # (large tasks with them: SLSQP)
            del new["limits"][bound]
        sol = client.execute(dict(new, mode="replace"), timeout_s=30)
        assert sol["status"] == "rejected" and sol["error"]["code"] == "busy", sol
        message = sol["error"]["message"]
        assert "2 joints x 12 waypoints, interior" in message and "not planned yet" in message
        assert "the current motion continues" in message
        rest = collect_until_idle(sps, {"move"}, timeout_s=30, extra_idle=1)
    assert {sp["task_id"] for sp in rest} == {"move", None}
    assert rest[-1]["position"] == pytest.approx([40.0, 0.0], abs=1e-9)


def test_a_hung_build_is_killed_counted_and_its_worker_replaced(daemon_factory) -> None:
    # M = 1000: the build estimate is 1.54 s, so the admission check below has that long
    # (it needs one round trip); the worker is killed after 10 x that, 15.4 s.
    d, client = daemon_factory(
        sets=["planner.workers=1", "planner.build_timeout_s=1", "planner.max_wait_ms=2000"],
        env={"TJD_FAULT_HANG_BUILD_S": "600"},
    )
    t0 = time.time_ns()
    (pid,) = worker_pids(d.proc.pid)
    cold = client.plan(_new_shape("cold", 1000, 100.0, moving=False), timeout_s=60)
    assert cold["status"] == "feasible", cold  # rest to rest: the closed-form point
    probe = client.plan(quick_task("probe", [[0, 0], [10, 10]], budget_ms=2000), timeout_s=30)
    assert probe["status"] == "rejected" and probe["error"]["code"] == "busy", probe
    assert "1 of 1 workers building solvers" in probe["error"]["message"], probe
    st = fresh_status(client, t0, until=lambda s: s["planner_building"] == 1)
    assert st["planner_building"] == 1 and st["planner_build_timeouts"] == 0, st
    st = fresh_status(client, t0, timeout_s=90, until=lambda s: s["planner_build_timeouts"] >= 1)
    assert st["planner_build_timeouts"] == 1 and st["planner_restarts"] == 1, st
    logged = re.search(
        r"still building solvers for 7 joints x 1000 waypoints, interior after ([\d.]+) s "
        r"\(estimated 1.54 s, limit 15.4 s",
        d.log(),
    )
    assert logged is not None and float(logged.group(1)) >= 15.4, d.log()
    # Healed: a new worker plans.
    sol = client.plan(quick_task("after", [[0, 0], [10, 10]], budget_ms=2000), timeout_s=60)
    assert sol["status"] == "optimal", sol
    assert pid not in worker_pids(d.proc.pid)
    st = fresh_status(client, time.time_ns())
    assert st["planner_building"] == 0 and st["planner_build_timeouts"] == 1, st
