"""The planner pool's time arithmetic and its build watchdog, without processes
(tjd.daemon.pool_timing, tjd.daemon.pool_healing): fake worker handles, injected times."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import pytest

from tjd.daemon.pool_timing import (
    BUILD_TIMEOUT_FACTOR,
    BUILD_TIMEOUT_S,
    HANG_FACTOR,
    Build,
    Guards,
    expected_wait_ms,
)
from tjd.daemon.worker_handle import WorkerHandle
from tjd.daemon.worker_main import BuildNotice
from tjd.daemon.workers import PRIORITY_QUERY, PlannerPool


@dataclass
class _Job:
    budget_ms: float
    started: float
    started_cpu_s: float | None = None
    task_id: str | None = "j"


def test_a_build_may_take_ten_times_its_estimate_and_never_less_than_the_floor() -> None:
    guards = Guards(build_timeout_s=30.0)
    assert BUILD_TIMEOUT_S == 30.0 and BUILD_TIMEOUT_FACTOR == 10.0
    assert guards.build_limit_s(Build(100.0, 0.17, "s")) == 30.0  # N = 7, M = 50: the floor
    assert guards.build_limit_s(Build(100.0, 6.5, "s")) == 65.0  # N = 32, M = 1000: 10 x
    assert guards.build_ends_at(Build(100.0, 6.5, "s")) == 165.0
    assert Build(100.0, 0.5, "s").left_s(100.2) == pytest.approx(0.3)
    assert Build(100.0, 0.5, "s").left_s(101.0) == 0.0  # past its estimate: none left


def test_jobs_are_guarded_by_cpu_time_with_a_wall_clock_hang_limit() -> None:
    guards = Guards(guard_factor=2.0, guard_s=1.0)
    job = _Job(budget_ms=500.0, started=10.0, started_cpu_s=3.0)  # 2 s of CPU allowed
    assert guards.job_cpu_s(job) == 2.0 and guards.job_hung_at(job) == 10.0 + HANG_FACTOR * 2.0
    assert not guards.job_overran(job, cpu_s=4.9, now_s=15.0)  # starved: 5 s wall, 1.9 s CPU
    assert guards.job_overran(job, cpu_s=5.1, now_s=12.5)
    assert guards.job_overran(job, cpu_s=3.0, now_s=30.1)  # no CPU used: a hang
    assert guards.job_overran(_Job(500.0, 10.0), cpu_s=None, now_s=12.1)  # no CPU clock: wall


def test_the_expected_wait_counts_the_build_time_left() -> None:
    build = Build(started_s=100.0, estimate_s=0.8, shapes="7 joints x 200 waypoints")
    # One worker, building (0.5 s of its estimate left), nothing queued: before, 0 ms.
    assert expected_wait_ms(1, [], [build], [], idle=0, now_s=100.3) == pytest.approx(500.0)
    # Two workers, one idle: a job starts at once.
    assert expected_wait_ms(2, [], [build], [], idle=1, now_s=100.3) == 0.0
    # ... unless jobs wait: then the build is shared out with them over the workers.
    job = _Job(budget_ms=400.0, started=100.1)  # 200 ms of its budget left
    wait = expected_wait_ms(2, [job], [build], [1000.0], idle=0, now_s=100.3)
    assert wait == pytest.approx((200.0 + 500.0 + 1000.0) / 2)


class _Conn:
    def __init__(self, *messages: Any) -> None:
        self.messages = list(messages)

    def recv(self) -> Any:
        return self.messages.pop(0)

    def poll(self, timeout: float = 0.0) -> bool:
        return bool(self.messages)


def _pool_with(*handles: WorkerHandle, **options: Any) -> PlannerPool:
    pool = PlannerPool(len(handles), None, **options)
    pool._slots = list(handles)
    return pool


def _handle(conn: Any = None, build: Build | None = None) -> WorkerHandle:
    return WorkerHandle(proc=None, conn=conn, spawned_s=0.0, ready=True, pid=4242, build=build)


def _closed(pool: PlannerPool) -> None:
    pool._slots = [None] * pool.workers  # fakes: nothing to stop
    pool.close()


def test_the_pool_keeps_a_workers_build_notice_and_forgets_it_when_built() -> None:
    w = _handle(
        _Conn(("building", BuildNotice(4242, 0.4, "7 joints x 100 waypoints")), ("built", 4242))
    )
    pool = _pool_with(w)
    try:
        before = time.monotonic()
        pool._receive(w)
        assert w.build is not None and w.build.estimate_s == 0.4 and not w.available
        assert w.build.shapes == "7 joints x 100 waypoints" and w.build.started_s >= before
        assert pool.building == 1 and pool.expected_wait_ms(PRIORITY_QUERY) > 0.0
        refusal = pool.wait_refusal(PRIORITY_QUERY, 250.0, 500.0)
        assert refusal is not None and "1 of 1 workers building solvers" in refusal
        pool._receive(w)
        assert w.build is None and w.available and pool.building == 0
        assert pool.expected_wait_ms(PRIORITY_QUERY) == 0.0
        assert pool.wait_refusal(PRIORITY_QUERY, 250.0, 500.0) is None
    finally:
        _closed(pool)


def test_a_build_past_its_limit_is_killed_and_counted_one_within_it_beats(caplog) -> None:
    beats: list[float] = []
    now = time.monotonic()
    hung = _handle(build=Build(now - 31.0, 0.17, "7 joints x 50 waypoints, interior"))
    fine = _handle(build=Build(now - 2.0, 0.17, "7 joints x 60 waypoints, interior"))
    pool = _pool_with(hung, fine, build_timeout_s=30.0, on_beat=lambda: beats.append(1.0))
    replaced: list[WorkerHandle] = []
    pool._replace = lambda w, *, backoff: replaced.append(w)  # type: ignore[method-assign]
    try:
        with caplog.at_level(logging.ERROR, logger="tjd.daemon.workers"):
            pool._check_builds()
        assert replaced == [hung] and pool.build_timeouts == 1
        assert beats  # the build within its limit counts as the planner being alive
        (record,) = caplog.records
        assert "7 joints x 50 waypoints, interior" in record.getMessage()
        assert "after 31.0 s" in record.getMessage() and "limit 30.0 s" in record.getMessage()
        # A reload (SIGHUP) applies to builds running now: max(0.5, 10 x 0.17) s < 2 s.
        pool.set_build_timeout(0.5)
        pool._slots = [fine, None]
        pool._check_builds()
        assert replaced == [hung, fine] and pool.build_timeouts == 2
    finally:
        _closed(pool)
