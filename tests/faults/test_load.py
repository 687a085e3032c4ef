"""Load: a burst of thousands of task puts.

The queue stays bounded (Status ``queued`` <= ``stream.queue_max``), the
excess gets ``busy``, every task gets exactly one Solution, the daemon's
memory stays bounded and the setpoint stream keeps its rate (contiguous seq,
exactly periodic stamps) through the burst.
"""

from __future__ import annotations

import collections
import time
from typing import Any

import pytest

from tests.integration._support import PERIOD_NS, quick_task, wait_idle

from .conftest import assert_contiguous, fresh_status, round_trip_task, rss_kb

pytestmark = pytest.mark.integration

BURST = 2000
QUEUE_MAX = 16
RSS_GROWTH_KB = 100 * 1024


def test_burst_of_2000_tasks(daemon_factory) -> None:
    d, client = daemon_factory(
        sets=[f"stream.queue_max={QUEUE_MAX}", "stream.initial_position=[0,0]"]
    )
    # Move once so the daemon streams (it is silent before it knows the joints), then settle.
    first = client.execute(round_trip_task("load-warmup", [3.0, 3.0]), timeout_s=10)
    assert first["status"] in ("optimal", "feasible"), first
    wait_idle(client)
    rss_before = rss_kb(d.proc.pid)
    st0 = fresh_status(client, time.time_ns())

    tasks = _burst_tasks()
    ids = {t["id"] for t in tasks}

    sps = client.subscribe_setpoints()
    sts = client.subscribe_status()
    sols = client.subscribe_solutions()
    try:
        pre = [sps.get(2.0)]  # the stream is running before the burst starts
        t0 = time.monotonic()
        wall0 = time.time_ns()
        for t in tasks:
            client.put_task(t)
        t_burst = time.monotonic() - t0
        deadline = time.monotonic() + 60
        got = _one_solution_each(sols, ids, deadline)
        t_solutions = time.monotonic() - t0
        # Keep streaming 0.5 s past the last Solution: a late duplicate would show, and
        # the setpoints must cover the whole burst on the wall clock.
        wall_end = time.time_ns() + 500_000_000
        setpoints = pre + _setpoints_until(sps, wall_end, deadline + 5)
        for s in sols.drain():
            got[s["task_id"]].append(s)
        rss_after = rss_kb(d.proc.pid)
        statuses = sts.drain()
    finally:
        for sub in (sps, sts, sols):
            sub.close()

    verdicts = _assert_one_right_verdict_each(got, ids, t_burst)
    busy = verdicts["busy"]
    peak_queued = _assert_queue_bounded(statuses)
    st = fresh_status(client, time.time_ns(), until=lambda s: s["tasks_received"] >= BURST + 1)
    assert st["tasks_received"] == BURST + 1, st  # + the warm-up
    assert st["tasks_rejected"] == busy + verdicts["start_mismatch"], (st, verdicts)

    # Setpoint rate held through the burst: no gap, exactly periodic, and it ran the whole time.
    assert_contiguous(setpoints)
    assert setpoints[0]["stamp_ns"] <= wall0 and setpoints[-1]["stamp_ns"] >= wall_end, (
        "setpoints cover the burst"
    )
    assert rss_after - rss_before < RSS_GROWTH_KB, f"VmRSS grew {rss_before} -> {rss_after} kB"
    assert d.proc.poll() is None
    print(
        f"burst {BURST} puts in {t_burst:.2f} s, all Solutions after {t_solutions:.2f} s: "
        f"{dict(verdicts)}; peak Status queued {peak_queued}; "
        f"{len(setpoints)} setpoints, no gap; VmRSS {rss_before} -> {rss_after} kB; "
        f"deadline_misses {st0['deadline_misses']} -> {st['deadline_misses']}, "
        f"max lateness {st['max_lateness_us']:.0f} us"
    )


def _burst_tasks() -> list[dict[str, Any]]:
    """The burst: ``BURST`` tasks, every other one valid but not starting where the robot is."""
    tasks = []
    for i in range(BURST):
        if i % 2:  # valid, but not where the robot is
            tasks.append(quick_task(f"load-{i}", [[5.0, 5.0], [0.0, 0.0]]))
        else:  # valid and chainable: home -> small step -> home
            tasks.append(round_trip_task(f"load-{i}", [1.0 + (i % 7), -1.0], budget_ms=30))
    return tasks


def _one_solution_each(sols: Any, ids: set[str], deadline: float) -> dict[str, list[dict]]:
    """The Solutions received, by task id, until each of ``ids`` has one (or the monotonic
    ``deadline`` passed): none may be missing."""
    got: dict[str, list[dict]] = collections.defaultdict(list)
    while len(got) < len(ids) and time.monotonic() < deadline:
        try:
            s = sols.get(max(0.01, deadline - time.monotonic()))
        except Exception:
            break
        got[s["task_id"]].append(s)
    missing = ids - set(got)
    assert not missing, f"{len(missing)} tasks got no Solution (e.g. {sorted(missing)[:5]})"
    return got


def _setpoints_until(sps: Any, wall_end: int, give_up: float) -> list[dict[str, Any]]:
    """The setpoints received until one stamped at ``wall_end`` [ns] or later (or until the
    monotonic time ``give_up``)."""
    setpoints = []
    while time.monotonic() < give_up:
        sp = sps.get(2.0)
        setpoints.append(sp)
        if sp["stamp_ns"] >= wall_end:
            break
    return setpoints


def _assert_one_right_verdict_each(
    got: dict[str, list[dict]], ids: set[str], t_burst: float
) -> collections.Counter[str]:
    """Exactly one Solution per task of the burst, none for another id: at least the first
    ``QUEUE_MAX`` admitted and at least half ``busy``, a wrong start never accepted, a right
    one planned unless ``busy``. Returns how many got each verdict (status or error code)."""
    dup = {k: len(v) for k, v in got.items() if len(v) != 1}
    assert not dup, f"tasks with more than one Solution: {dict(list(dup.items())[:5])}"
    assert set(got) == ids, f"Solutions for unknown ids: {sorted(set(got) - ids)[:5]}"
    verdicts = collections.Counter(
        s["status"] if s["status"] in ("optimal", "feasible") else s["error"]["code"]
        for v in got.values()
        for s in v
    )
    assert set(verdicts) <= {"optimal", "feasible", "busy", "start_mismatch"}, verdicts
    busy = verdicts["busy"]
    admitted = BURST - busy
    assert admitted >= QUEUE_MAX, f"an idle daemon admits the first {QUEUE_MAX} tasks: {verdicts}"
    assert busy >= BURST // 2, f"the excess of a {t_burst:.2f} s burst gets busy: {verdicts}"
    # Odd tasks (wrong start) are never planned OK; admitted even ones are.
    for v in got.values():
        s = v[0]
        i = int(s["task_id"].split("-")[1])
        if i % 2 and s["status"] in ("optimal", "feasible"):
            raise AssertionError(f"a task with the wrong start was accepted: {s}")
        if not i % 2 and s["status"] not in ("optimal", "feasible"):
            assert s["error"]["code"] == "busy", s
    return verdicts


def _assert_queue_bounded(statuses: list[dict[str, Any]]) -> int:
    """Queue bounded in every Status published during the burst; returns its peak."""
    assert statuses, "no Status during the burst"
    peak_queued = max(st["queued"] for st in statuses)
    assert peak_queued <= QUEUE_MAX, f"Status queued {peak_queued} > stream.queue_max {QUEUE_MAX}"
    assert peak_queued > 0, "the burst never showed in Status queued"
    return peak_queued


def _soak_checker(period_ns: int, **kwargs: object) -> object:
    """tools/soak.py's independent SetpointChecker."""
    import importlib.util
    import sys

    from tests.integration._support import ROOT

    spec = importlib.util.spec_from_file_location("tjd_tools_soak", ROOT / "tools" / "soak.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.SetpointChecker(period_ns, **kwargs)


def test_burst_of_replace_tasks_mid_move_stays_continuous(daemon_factory) -> None:
    """50 replace tasks put back to back while moving: one Solution each, no jump, no limit
    broken."""
    # A 0.5 s hand-over: a re-plan's budget is the time left until it, and on a loaded
    # machine the default 0.05 s left every replace 'busy' (none accepted, nothing to check).
    _d, client = daemon_factory(
        sets=["stream.initial_position=[0,0]", "stream.queue_max=100", "stream.handover_s=0.5"]
    )
    checker: Any = _soak_checker(PERIOD_NS, check_endpoints=False)
    move = quick_task("replace-long", [[0, 0], [60, 60], [-60, 60], [0, 0]])
    move["limits"]["velocity"] = [50.0, 50.0]
    checker.add_task(move)
    n = 50
    with client.subscribe_setpoints() as sps, client.subscribe_solutions() as sols:
        sol = client.execute(move, timeout_s=10)
        assert sol["status"] in ("optimal", "feasible"), sol
        while sps.get(5.0)["task_id"] != "replace-long":
            pass
        for i in range(n):
            t = quick_task(
                f"replace-{i}", [[0, 0], [10.0 + i % 20, -10.0]], mode="replace"
            )  # budget: to the hand-over
            checker.add_task(t)
            client.put_task(t)
        got: dict[str, list[dict]] = collections.defaultdict(list)
        deadline = time.monotonic() + 30
        while len(got) < n and time.monotonic() < deadline:
            s = sols.get(max(0.01, deadline - time.monotonic()))
            if s["task_id"] != move["id"]:
                got[s["task_id"]].append(s)
        assert len(got) == n and all(len(v) == 1 for v in got.values()), {
            k: len(v) for k, v in got.items()
        }
        # A short replace can end before the next one starts (a hold in between): wait for
        # a hold sample after the end of every accepted trajectory, not just for any hold.
        ends = [
            v[0]["start_stamp_ns"] + int(v[0]["duration"] * 1e9)
            for v in got.values()
            if v[0]["status"] in ("optimal", "feasible")
        ]
        setpoints = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            sp = sps.get(5.0)
            setpoints.append(sp)
            if sp["task_id"] is None and ends and sp["stamp_ns"] > max(ends):
                break
    for sp in setpoints:
        checker.feed(sp)
    ok = [k for k, v in got.items() if v[0]["status"] in ("optimal", "feasible")]
    assert ok, "no replace was accepted"
    assert checker.ok, (dict(checker.violations), checker.examples[:5])
    assert checker.seq_gaps == 0 and checker.boundaries >= 2
    # The last accepted replace is where the robot ends.
    last = max(ok, key=lambda k: int(k.split("-")[1]))
    target = [10.0 + int(last.split("-")[1]) % 20, -10.0]
    assert setpoints[-1]["task_id"] is None and setpoints[-1]["position"] == pytest.approx(
        target, abs=1e-9
    )


def test_sigterm_during_a_burst_answers_and_records_every_received_task(daemon_factory) -> None:
    import signal

    from tjd.recording import read_recording, recording_files

    d, client = daemon_factory(sets=["stream.initial_position=[0,0]"])
    sols = client.subscribe_solutions()
    sts = client.subscribe_status()
    for i in range(BURST):
        client.put_task(quick_task(f"stop-{i}", [[5.0, 5.0], [0.0, 0.0]]))
    time.sleep(0.05)  # the burst is arriving: stop in the middle of it
    t0 = time.monotonic()
    d.proc.send_signal(signal.SIGTERM)
    rc = d.proc.wait(10)
    stop_s = time.monotonic() - t0
    time.sleep(0.3)  # what was published before the session closed has arrived by now
    answered = {s["task_id"] for s in sols.drain()}
    final = sts.drain()[-1]
    sols.close()
    sts.close()
    assert rc == 0 and stop_s < 2.0, (rc, stop_s)
    recorded = set()
    for f in recording_files(d.recdir):
        rec = read_recording(f)
        assert not rec.recovered, rec.describe()
        recorded |= {m["id"] for _, _, m in rec.by_topic("/tjd/task")}
    received = final["tasks_received"]
    assert received > 0
    assert len(answered) == received, f"daemon received {received} tasks, answered {len(answered)}"
    assert len(recorded) == received, f"daemon received {received} tasks, recorded {len(recorded)}"
