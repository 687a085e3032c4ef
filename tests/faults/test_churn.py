"""Client churn: clients that connect, query, vanish before the reply, reconnect.

While one client executes tasks and sends plan queries, 30 short-lived
clients each open a session, subscribe to setpoints, send a slow plan query
and close the session before its reply. The steady client must see nothing
of it: every Solution, every plan reply, a contiguous setpoint stream whose
values are its trajectories.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest

from tests.integration._support import check_values, collect_until_idle, quick_task, wait_idle
from tjd.client import Client

from .conftest import assert_contiguous, fresh_status

pytestmark = pytest.mark.integration

CYCLES = 30
QUERY_BUDGET_MS = 80
# Away time between cycles: keeps the abandoned queries' planner load (each still runs
# its budget: the daemon cannot know its querier left) below the worker's capacity,
# so that what is measured is churn, not overload (that is test_load's business).
AWAY_S = 0.08
OK = ("optimal", "feasible")


def _slow_query() -> dict[str, Any]:
    """A plan query that takes its whole budget (the GA runs until the deadline)."""
    return quick_task(
        "churn-slow",
        [[0, 0], [40, -20], [-30, 35], [20, 20], [0, 0]],
        method="ga",
        budget_ms=QUERY_BUDGET_MS,
    )


def _churn(endpoint: str, prefix: str, stats: dict[str, Any], stop: threading.Event) -> None:
    """Open, subscribe, query, close before the reply; CYCLES times."""
    t0 = time.monotonic()
    for i in range(CYCLES):
        if stop.is_set():
            return
        c = Client(endpoint, prefix=prefix)
        try:
            replied = threading.Event()
            sub = c.subscribe_setpoints()
            c.session.get(
                f"{prefix}/plan",
                handler=lambda reply, ev=replied: ev.set(),
                payload=json.dumps(_slow_query()),
                timeout=5.0,
            )
            # Long enough for the query to leave, far less than its budget.
            time.sleep(0.02 + 0.002 * (i % 5))
            stats["early_close"] += 0 if replied.is_set() else 1
            if i % 3 == 0:
                sub.close()  # sometimes tidy, mostly the session just goes away
        finally:
            c.close()
        stats["cycles"] += 1
        stop.wait(AWAY_S)
        stats["seconds"] = time.monotonic() - t0


def _plan_admitted(client: Client, task: dict[str, Any], timeout_s: float = 30.0) -> dict[str, Any]:
    """A plan query, asked again while admission answers busy: on a slow machine the churners'
    abandoned queries (each runs its budget) can fill stream.queue_max for a while. Busy is
    the contract's answer then; what must hold is that the steady client gets through."""
    deadline = time.monotonic() + timeout_s
    while True:
        # on a starved core the query can wait behind the churners' 2 s plans too
        reply = client.plan(task, timeout_s=max(1.0, deadline - time.monotonic()))
        busy = reply["status"] == "rejected" and (reply["error"] or {}).get("code") == "busy"
        if not busy or time.monotonic() > deadline:
            return reply
        time.sleep(0.2)


def test_churning_clients_do_not_disturb_a_steady_one(daemon_factory) -> None:
    d, steady = daemon_factory(sets=["stream.initial_position=[0,0]"])
    warm = steady.execute(quick_task("churn-warm", [[0, 0], [5, 5], [0, 0]]), timeout_s=30)
    assert warm["status"] in OK, warm
    wait_idle(steady)
    q0 = fresh_status(steady, time.time_ns())["queries_received"]

    stats: dict[str, Any] = {"cycles": 0, "early_close": 0}
    stop = threading.Event()
    churner = threading.Thread(
        target=_churn, args=(d.endpoint, steady.prefix, stats, stop), daemon=True
    )
    solutions: list[dict[str, Any]] = []
    plan_replies = 0
    setpoints: list[dict[str, Any]] = []
    with steady.subscribe_setpoints() as sps:
        churner.start()
        try:
            pos = [0.0, 0.0]
            i = during_churn = 0
            # At least three rounds however slow the machine: on a starved core the
            # churner can finish its cycles while the first rounds still queue.
            while (churner.is_alive() or i < 3) and i < 40:
                during_churn += churner.is_alive()
                target = [20.0, -10.0] if i % 2 == 0 else [0.0, 0.0]
                sol = steady.execute(
                    quick_task(f"steady-{i}", [pos, target]), timeout_s=30
                )  # queued behind churning 2 s plans on a starved core
                assert sol["status"] in OK, sol
                solutions.append(sol)
                reply = _plan_admitted(steady, quick_task(f"steady-plan-{i}", [[0, 0], [10, 10]]))
                assert reply["status"] in OK and reply["task_id"] == f"steady-plan-{i}", reply
                plan_replies += 1
                setpoints += collect_until_idle(sps, {sol["task_id"]}, timeout_s=30, extra_idle=2)
                pos = target
                i += 1
        finally:
            stop.set()
            churner.join(60)
    assert not churner.is_alive()
    assert stats["cycles"] == CYCLES, stats
    assert stats["early_close"] >= CYCLES * 0.8, (
        f"most sessions must close before their reply: {stats}"
    )
    assert len(solutions) >= 3 and plan_replies == len(solutions)
    assert during_churn >= 1, "the steady client must have worked while the churners ran"
    assert_contiguous(setpoints)
    for sol in solutions:
        assert check_values(setpoints, sol) > 0
    st = fresh_status(steady, time.time_ns())
    # Every churn query reached the daemon (the steady client's too).
    assert st["queries_received"] - q0 >= CYCLES + plan_replies, (st, q0, stats)
    assert d.proc.poll() is None
    print(
        f"churn: {stats}, steady: {len(solutions)} tasks, {plan_replies} plan replies, "
        f"{len(setpoints)} setpoints"
    )
    # And the daemon still answers after all of it.
    assert _plan_admitted(steady, quick_task("after-churn", [[0, 0], [10, 10]]))["status"] in OK
