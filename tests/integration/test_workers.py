"""The planner pool: spawned workers, priorities, the budget-overrun guard (real processes)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tjd.core.solution import Solution
from tjd.daemon.workers import PRIORITY_QUERY, PRIORITY_REPLACE, PRIORITY_TASK, PlannerPool

pytestmark = pytest.mark.integration


def sleepy_job(payload: Any, defaults: Any) -> dict[str, Any]:
    """Stands in for plan_job: sleeps payload['sleep'] seconds, echoes the id, and its pid
    as the Solution's ``iterations`` (a field the pool passes through as it is).

    ``payload['started']``: a file it creates first, so a test knows the job is running.
    """
    import os

    if payload.get("started"):
        open(payload["started"], "w").close()
    spin_until = time.monotonic() + payload.get("spin", 0.0)
    while time.monotonic() < spin_until:  # a runaway: burns CPU
        pass
    time.sleep(payload["sleep"])
    return {"task_id": payload["id"], "status": "optimal", "error": None, "iterations": os.getpid()}


class Collector:
    def __init__(self) -> None:
        self.results: list[Solution] = []
        self.cond = threading.Condition()

    def __call__(self, sol: Solution) -> None:
        with self.cond:
            self.results.append(sol)
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float) -> list[Solution]:
        with self.cond:
            self.cond.wait_for(lambda: len(self.results) >= n, timeout_s)
            return list(self.results)


def _warm(pool: PlannerPool) -> None:
    """One job first: a fresh worker imports this module to run sleepy_job, which on a
    loaded machine can take longer than a small budget's guard. Timing is not tested here."""
    warm = Collector()
    pool.submit({"id": "warm", "sleep": 0.0}, budget_ms=30_000, callback=warm, task_id="warm")
    assert warm.wait(1, 60)[0].status == "optimal", warm.results


def test_priorities_guard_and_restart(tmp_path) -> None:
    beats: list[float] = []
    with PlannerPool(
        1,
        None,
        guard_factor=1.0,
        guard_s=0.5,
        ping_s=0.2,
        job=sleepy_job,
        on_beat=lambda: beats.append(time.monotonic()),
    ) as pool:
        pool.start()
        _warm(pool)
        got = Collector()
        pid = _assert_a_replace_overtakes_a_query(pool, got, tmp_path / "first-started")
        _assert_a_runaway_is_shot_and_the_pool_rebuilt(pool, got, pid)
        # Idle: pings keep the heartbeat going (beats keep coming, however slowly).
        n_beats = len(beats)
        deadline = time.monotonic() + 30
        while len(beats) < n_beats + 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(beats) >= n_beats + 2, "no idle pings"
    # Closed: a late submit is answered, not lost.
    late = Collector()
    pool.submit({"id": "late", "sleep": 0.0}, budget_ms=10, callback=late, task_id="late")
    assert (
        late.results[0].error["code"] == "busy"
        and "shutting down" in late.results[0].error["message"]
    )
    pool.close()  # twice is fine


def _assert_a_replace_overtakes_a_query(pool: PlannerPool, got: Collector, started: Path) -> int:
    """Occupy the single worker, then queue a query and a replace: the replace goes first (the
    first 3 answers in ``got``). Returns the worker's pid."""
    pool.submit(
        {"id": "first", "sleep": 0.3, "started": str(started)},
        budget_ms=30_000,
        callback=got,
        priority=PRIORITY_TASK,
        task_id="first",
    )
    deadline = time.monotonic() + 30
    while not started.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert started.exists(), "the first job never started"
    for task_id, priority in (("query", PRIORITY_QUERY), ("replace", PRIORITY_REPLACE)):
        pool.submit(
            {"id": task_id, "sleep": 0.0},
            budget_ms=30_000,
            callback=got,
            priority=priority,
            task_id=task_id,
        )
    order = [r.task_id for r in got.wait(3, 60)]
    assert order == ["first", "replace", "query"]
    return got.results[0].iterations


def _assert_a_runaway_is_shot_and_the_pool_rebuilt(
    pool: PlannerPool, got: Collector, pid: int
) -> None:
    """A job past its CPU allowance (the 4th answer in ``got``) is answered ``internal``, not
    before its guard, and the pool rebuilt: the next job runs in a process other than ``pid``."""
    # A runaway job: 100 ms budget, guard 1.0 * 0.1 + 0.5 s of CPU; it spins for 30 s.
    t0 = time.monotonic()
    pool.submit(
        {"id": "runaway", "sleep": 0.0, "spin": 30.0},
        budget_ms=100,
        callback=got,
        priority=PRIORITY_TASK,
        task_id="runaway",
    )
    res = got.wait(4, 20)[3]
    elapsed = time.monotonic() - t0
    assert res.task_id == "runaway" and res.status == "rejected"
    assert res.error["code"] == "internal" and "overran its budget" in res.error["message"]
    assert elapsed >= 0.5  # not before its guard; how long after is the machine's business
    deadline = time.monotonic() + 30  # the answer comes first, the rebuilt pool after
    while pool.restarts < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert pool.overruns == 1 and pool.restarts == 1
    # The pool works again, in a new process.
    pool.submit({"id": "after", "sleep": 0.0}, budget_ms=30_000, callback=got, task_id="after")
    after = got.wait(5, 60)[4]
    assert after.task_id == "after" and after.status == "optimal" and after.iterations != pid


def test_real_planner_in_a_worker() -> None:
    with PlannerPool(1, None) as pool:
        pool.start()
        got = Collector()
        task = {
            "id": "w",
            "joints": ["a"],
            "waypoints": [[0], [1]],
            "limits": {"velocity": [10], "acceleration": [100]},
        }
        pool.submit(task, budget_ms=2000, callback=got, task_id="w")
        pool.submit(b"{broken", budget_ms=2000, callback=got)
        res = got.wait(2, 30)
    by_id = {r.task_id: r for r in res}
    assert by_id["w"].status in ("optimal", "feasible") and by_id["w"].knots is not None
    assert by_id[None].status == "rejected" and by_id[None].error["code"] == "invalid_json"


def _wait_for(cond: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.01)
    return bool(cond())


def test_a_killed_worker_is_replaced_and_only_its_job_fails() -> None:
    import os
    import signal

    with PlannerPool(2, None, ping_s=0.2, job=sleepy_job) as pool:
        pool.start()
        got = Collector()
        pids = pool.worker_pids
        assert len(pids) == 2
        # Two long jobs, one per worker; each reports its pid when it answers.
        pool.submit({"id": "victim", "sleep": 3.0}, budget_ms=5000, callback=got, task_id="victim")
        pool.submit(
            {"id": "survivor", "sleep": 1.0}, budget_ms=5000, callback=got, task_id="survivor"
        )
        time.sleep(0.3)  # both handed out
        holders = {
            w.job.task_id: w.proc.pid for w in pool._slots if w is not None and w.job is not None
        }
        victim_pid = holders["victim"]
        os.kill(victim_pid, signal.SIGKILL)
        first = got.wait(1, 10)[0]
        assert first.task_id == "victim" and first.status == "rejected", first
        assert (
            first.error["code"] == "internal"
            and "died (killed by signal 9)" in first.error["message"]
        )
        assert _wait_for(lambda: pool.restarts == 1, 5)
        survivor = got.wait(2, 10)[1]
        assert survivor.task_id == "survivor" and survivor.status == "optimal", survivor
        # A replacement with a new pid; two workers again; later jobs succeed on both.
        assert _wait_for(
            lambda: len(pool.worker_pids) == 2 and victim_pid not in pool.worker_pids, 5
        )
        for i in range(4):
            pool.submit(
                {"id": f"after-{i}", "sleep": 0.05},
                budget_ms=1000,
                callback=got,
                task_id=f"after-{i}",
            )
        after = got.wait(6, 30)[2:]
        assert sorted(r.task_id for r in after) == [f"after-{i}" for i in range(4)]
        assert all(r.status == "optimal" for r in after)
        time.sleep(0.3)
        # Each job was answered exactly once.
        assert sorted(r.task_id for r in got.results) == sorted(
            ["victim", "survivor"] + [f"after-{i}" for i in range(4)]
        )
        assert pool.restarts == 1 and pool.overruns == 0


def test_an_idle_worker_killed_is_replaced() -> None:
    import os
    import signal

    with PlannerPool(1, None, ping_s=0.2, job=sleepy_job) as pool:
        pool.start()
        old = pool.worker_pids[0]
        os.kill(old, signal.SIGKILL)
        assert _wait_for(lambda: pool.restarts == 1, 5)
        got = Collector()
        pool.submit({"id": "next", "sleep": 0.0}, budget_ms=1000, callback=got, task_id="next")
        res = got.wait(1, 30)[0]
        assert res.status == "optimal" and res.iterations != old


def test_the_guard_counts_cpu_time_not_the_machine_s_slowness() -> None:
    """A job past its allowance in wall time but not in CPU time (what a starved worker looks
    like) is answered, not shot; one that uses no CPU for HANG_FACTOR times it is a hang."""
    with PlannerPool(1, None, guard_factor=1.0, guard_s=0.4, job=sleepy_job) as pool:  # 0.5 s CPU
        pool.start()
        _warm(pool)
        got = Collector()
        pool.submit(
            {"id": "waits", "sleep": 1.0}, budget_ms=100, callback=got, task_id="waits"
        )  # 1 s of wall time, no CPU: twice the allowance, a fifth of HANG_FACTOR times it
        waits = got.wait(1, 60)[0]
        assert waits.task_id == "waits" and waits.status == "optimal", waits
        assert pool.overruns == 0
        pool.submit({"id": "hangs", "sleep": 60.0}, budget_ms=100, callback=got, task_id="hangs")
        hangs = got.wait(2, 60)[1]
        assert hangs.task_id == "hangs" and hangs.error["code"] == "internal", hangs
        assert "overran its budget" in hangs.error["message"] and pool.overruns == 1


def probe_job(payload: Any, defaults: Any) -> dict[str, Any]:
    """Stands in for plan_job: plans ``payload['task']`` (the real planner), or with
    ``payload['probe']`` says in ``iterations`` whether that task's solver is built."""
    from tjd.core.planner import plan_payload
    from tjd.core.problem import Problem
    from tjd.core.solvers import simultaneous
    from tjd.core.task import Task

    if payload.get("probe"):
        key = simultaneous.structure_key(Problem(Task.from_dict(payload["task"])))
        ready = simultaneous.solvers.ready(key)
        return {"task_id": payload["id"], "status": "optimal", "error": None, "iterations": ready}
    return plan_payload(payload["task"], defaults).to_dict()


def test_a_solver_the_budget_could_not_build_is_built_between_jobs() -> None:
    """A new large shape under a budget too small for its solver's build is answered
    without it, in budget; the worker builds it after answering, and takes no job
    meanwhile: the next job's CPU allowance (a tenth of the build's) is not charged."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
    from test_solvers import random_task

    task = random_task(7, 16, 0).with_changes(budget_ms=100.0).to_dict()  # interior point
    with PlannerPool(1, None, guard_factor=1.0, guard_s=0.01, job=probe_job) as pool:
        pool.start()
        got = Collector()
        pool.submit({"id": "cold", "task": task}, budget_ms=100, callback=got, task_id="cold")
        pool.submit(  # queued behind it: handed over only once the build is done
            {"id": "probe", "task": task, "probe": True}, budget_ms=1, callback=got, task_id="probe"
        )
        cold, probe = got.wait(2, 120)
        assert cold.status == "feasible", cold  # the closed-form point, verified
        assert probe.status == "optimal" and probe.iterations == 1, probe  # built meanwhile
        assert pool.overruns == 0 and pool.restarts == 0


def test_a_hung_build_is_killed_and_its_worker_replaced(monkeypatch) -> None:
    """A worker whose solver build hangs (the fault hook) is killed after its build limit
    (here max(0.5 s, 10 x the estimate)) and replaced; while it builds, admission counts
    the build's estimated time left (a pool with no job running or waiting said 0)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
    from test_solvers import random_task

    from tjd.core.problem import Problem
    from tjd.core.solvers.structure import structure_key

    monkeypatch.setenv("TJD_FAULT_HANG_BUILD_S", "600")  # inherited by the spawned worker
    task = random_task(7, 16, 0).with_changes(budget_ms=100.0)
    estimate_s = structure_key(Problem(task)).build_seconds
    seen: list[tuple[float, int]] = []
    with PlannerPool(1, None, build_timeout_s=0.5, job=probe_job) as pool:
        pool.start()
        pid = pool.worker_pids[0]
        got = Collector()

        def answered(solution: Solution) -> None:  # the notice came first: building now
            seen.append((pool.expected_wait_ms(PRIORITY_QUERY), pool.building))
            got(solution)

        t0 = time.monotonic()
        pool.submit({"id": "cold", "task": task.to_dict()}, budget_ms=100, callback=answered)
        assert got.wait(1, 120)[0].status == "feasible"
        ((wait_ms, building),) = seen
        assert building == 1 and 0.0 < wait_ms <= 1000.0 * estimate_s
        assert _wait_for(lambda: pool.build_timeouts == 1, 60)
        assert time.monotonic() - t0 >= max(0.5, 10.0 * estimate_s)  # not before its limit
        assert pool.restarts == 1 and pool.overruns == 0
        pool.submit(
            {"id": "after", "task": task.to_dict(), "probe": True}, budget_ms=1000, callback=got
        )
        after = got.wait(2, 120)[1]
        assert after.status == "optimal" and after.iterations == 0  # a new worker: not built
        assert pool.worker_pids != [pid] and pool.building == 0
