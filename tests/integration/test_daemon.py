"""One shared `tjd run` process: plan, execute, queue, replace, every rejection code, CLI.

Replaces that need a longer hand-over have their own daemon: test_daemon_replace.py."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.integration._support import (
    AMAX,
    PERIOD_NS,
    ROOT,
    VMAX,
    DaemonProcess,
    assert_continuous_and_within_limits,
    check_values,
    collect_until_idle,
    go_to,
    missed_hand_over,
    quick_task,
    serving,
    trajectory_of,
    wait_idle,
)
from tjd.client import Client, ClientError

pytestmark = pytest.mark.integration

MAX_PAYLOAD = 20_000


@pytest.fixture(scope="module")
def daemon(tmp_module: Path) -> Iterator[tuple[DaemonProcess, Client]]:
    # A generous hand-over: the machine running the tests may be busy (2 shared cores).
    # TJD_FAULT_CRASH_TASK_ID: the planner worker fails on that one task id,
    # so the `internal` code can be provoked over Zenoh too.
    d = DaemonProcess(
        tmp_module,
        sets=[f"planner.max_payload_bytes={MAX_PAYLOAD}", "stream.handover_s=0.2"],
        env={"TJD_FAULT_CRASH_TASK_ID": "planner-bug"},
    )
    with serving(d) as daemon_client:
        yield daemon_client
    assert d.proc.returncode == 0, d.log()


def test_plan_query_answers_a_solution(daemon) -> None:
    _, client = daemon
    task = quick_task("plan-1", [[0, 0], [20, -10], [40, 10]])
    sol = client.plan(task, timeout_s=10)
    assert sol["status"] in ("optimal", "feasible"), sol
    assert sol["task_id"] == "plan-1" and sol["error"] is None and sol["joints"] == ["j1", "j2"]
    assert sol["start_stamp_ns"] is None  # planned, not executed
    traj = trajectory_of(sol)
    assert traj.duration == pytest.approx(sol["duration"]) and 0 < sol["duration"] < 5
    peaks = traj.peaks()
    assert max(peaks["velocity"]) <= VMAX * (1 + 1e-9) and max(peaks["acceleration"]) <= AMAX * (
        1 + 1e-9
    )
    np.testing.assert_allclose(traj.evaluate(traj.duration)[0], [40, 10], atol=1e-9)


def test_execute_streams_the_exact_trajectory_then_holds(daemon) -> None:
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-exec")
    task = quick_task("exec-1", [[0, 0], [30, -20], [10, 25]])
    with client.subscribe_setpoints() as sps, client.subscribe_solutions() as sols:
        sps.settle()
        sol = client.execute(task, timeout_s=10)
        assert sol["status"] in ("optimal", "feasible"), sol
        assert isinstance(sol["start_stamp_ns"], int)
        setpoints = collect_until_idle(sps, {"exec-1"}, timeout_s=10, extra_idle=25)
        time.sleep(0.2)
        solutions = [s for s in sols.drain() if s["task_id"] == "exec-1"]
    assert len(solutions) == 1, "exactly one Solution per task"
    seqs = [sp["seq"] for sp in setpoints]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "seq contiguous"
    stamps = np.array([sp["stamp_ns"] for sp in setpoints], dtype=np.int64)
    assert set(np.diff(stamps).tolist()) == {PERIOD_NS}, "stamps exactly periodic"
    n = check_values(setpoints, sol)
    assert n >= int(sol["duration"] * 1e9 / PERIOD_NS)
    first = next(sp for sp in setpoints if sp["task_id"] == "exec-1")
    assert first["stamp_ns"] == sol["start_stamp_ns"] and first["t"] == 0.0
    last = [sp for sp in setpoints if sp["task_id"] == "exec-1"][-1]
    assert last["t"] >= sol["duration"]  # the last sample carries the end state
    hold = [sp for sp in setpoints if sp["task_id"] is None and sp["stamp_ns"] > last["stamp_ns"]]
    assert len(hold) >= 20
    for sp in hold:
        assert sp["t"] is None
        np.testing.assert_allclose(sp["position"], [10, 25], atol=1e-9)
        assert sp["velocity"] == [0.0, 0.0] and sp["acceleration"] == [0.0, 0.0]


def test_setpoint_and_status_messages_follow_their_schemas(daemon) -> None:
    schemas = pytest.importorskip("tjd.schemas")
    pytest.importorskip("jsonschema")
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-schema")  # setpoints flow once a position is known
    with client.subscribe_setpoints() as sps, client.subscribe_status() as sts:
        sps.settle()
        sp = sps.get(3)
        st = sts.get(3)  # 1 Hz
    schemas.validate("setpoint", sp)
    schemas.validate("status", st)
    assert st["state"] in ("idle", "moving") and st["setpoints_published"] > 0
    assert st["recording"] is None or st["recording"].endswith(".mcap")


def test_status_follows_state_changes_not_only_the_1_hz_tick(daemon) -> None:
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-status")
    with client.subscribe_status() as sts:
        sol = client.execute(quick_task("status-1", [[0, 0], [20, 20]]), timeout_s=10)
        seen = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            st = sts.get(5)
            seen.append(st)
            if st["state"] == "idle" and any(s["state"] == "moving" for s in seen):
                break
    moving = [s for s in seen if s["state"] == "moving"]
    assert moving and moving[0]["active_task"] == "status-1"
    # Published on the change: within 0.3 s of the start, not at the next 1 Hz tick.
    assert moving[0]["stamp_ns"] - sol["start_stamp_ns"] < 300_000_000
    end_ns = sol["start_stamp_ns"] + int(sol["duration"] * 1e9)
    assert seen[-1]["state"] == "idle" and seen[-1]["stamp_ns"] - end_ns < 300_000_000
    assert seen[-1]["tasks_completed"] > moving[0]["tasks_completed"]


def test_queue_of_two_is_continuous_across_the_boundary(daemon) -> None:
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-queue")
    a = quick_task("q-a", [[0, 0], [25, 15]])
    b = quick_task("q-b", [[25, 15], [-10, 30]])
    with client.subscribe_setpoints() as sps, client.subscribe_solutions() as sols:
        sps.settle()
        client.put_task(a)
        client.put_task(b)
        setpoints = collect_until_idle(sps, {"q-a", "q-b"}, timeout_s=10)
        time.sleep(0.1)
        got = {s["task_id"]: s for s in sols.drain()}
    sa, sb = got["q-a"], got["q-b"]
    assert sa["status"] in ("optimal", "feasible") and sb["status"] in ("optimal", "feasible")
    check_values(setpoints, sa)
    check_values(setpoints, sb)
    ids = [sp["task_id"] for sp in setpoints]
    last_a = max(i for i, t in enumerate(ids) if t == "q-a")
    first_b = ids.index("q-b")
    assert first_b == last_a + 1, "b starts on the sample after a's last one"
    assert setpoints[first_b]["stamp_ns"] == sb["start_stamp_ns"]
    np.testing.assert_allclose(
        setpoints[last_a]["position"], setpoints[first_b]["position"], atol=1e-9
    )
    assert_continuous_and_within_limits(setpoints)


def test_infeasible_replace_keeps_the_current_motion(daemon) -> None:
    _, client = daemon
    go_to(client, [-40.0, 0.0], "home-infeasible")
    with client.subscribe_setpoints() as sps:
        sps.settle()
        s1 = client.execute(quick_task("fast-one", [[-40, 0], [40, 0]]), timeout_s=10)
        assert s1["status"] in ("optimal", "feasible")
        while True:
            sp = sps.get(5)
            if sp["task_id"] == "fast-one" and abs(sp["velocity"][0]) > 30:
                break
        # Much lower velocity limits than the current speed: no re-plan can start from here.
        slow = quick_task("slow-replace", [[0, 0], [0, 10]], mode="replace")
        slow["limits"]["velocity"] = [5.0, 5.0]
        s2 = client.execute(slow, timeout_s=10)
        # infeasible; or, on a machine too slow for the 0.2 s hand-over, busy: either way the
        # motion continues
        assert (
            s2["status"] == "infeasible" and s2["error"]["code"] == "infeasible"
        ) or missed_hand_over(s2), s2
        assert "continues" in s2["error"]["message"]
        rest = collect_until_idle(sps, {"fast-one"}, extra_idle=1)
    assert {sp["task_id"] for sp in rest} == {"fast-one", None}
    np.testing.assert_allclose(rest[-1]["position"], [40, 0], atol=1e-9)


def nan_payload() -> bytes:
    text = json.dumps(quick_task("nan", [[0, 0], [1, 1]]))
    return text.replace('"velocity": [100.0, 100.0]', '"velocity": [NaN, 100.0]').encode()


REJECTIONS = [
    ("invalid_json", b"{not json", None, ""),
    (
        "invalid_task",
        json.dumps({"id": "no-limits", "joints": ["j1"], "waypoints": [[0], [1]]}).encode(),
        "no-limits",
        "",
    ),
    (
        "invalid_task",
        json.dumps(dict(quick_task("unknown", [[0, 0], [1, 1]]), colour="red")).encode(),
        "unknown",
        "/colour",
    ),
    (
        "invalid_task",
        json.dumps(quick_task("joints", [[0, 0, 0], [1, 1, 1]])).encode(),
        "joints",
        "/waypoints/0",
    ),
    ("invalid_value", nan_payload(), "nan", "/limits/velocity/0"),
    (
        "invalid_value",
        json.dumps(quick_task("outside", [[0, 0], [95, 0]])).encode(),
        "outside",
        "/waypoints/1/0",
    ),
    ("too_large", json.dumps(quick_task("huge", [[0, 0]] + [[1, 1]] * 2000)).encode(), None, ""),
    (
        "infeasible",
        json.dumps(
            quick_task("fast-start", [[0, 0], [1, 1]], start={"velocity": [500, 0]})
        ).encode(),
        "fast-start",
        "/start/velocity/0",
    ),
    (
        "internal",
        json.dumps(quick_task("planner-bug", [[0, 0], [1, 1]])).encode(),
        "planner-bug",
        "",
    ),
]


@pytest.mark.parametrize(
    "code, payload, task_id, path",
    REJECTIONS,
    ids=[f"{r[0]}-{i}" for i, r in enumerate(REJECTIONS)],
)
def test_plan_query_rejections(
    daemon, code: str, payload: bytes, task_id: str | None, path: str
) -> None:
    _, client = daemon
    sol = client.plan(payload, timeout_s=10)
    assert sol["status"] == ("infeasible" if code == "infeasible" else "rejected")
    assert sol["error"]["code"] == code, sol["error"]
    assert sol["task_id"] == task_id
    if path:
        assert sol["error"]["path"] == path
    assert sol["knots"] is None and sol["intervals"] is None
    # ... and the daemon serves on, its workers restored if one failed.
    assert client.plan(quick_task(f"after-{code}", [[0, 0], [1, 1]]), timeout_s=10)["status"] in (
        "optimal",
        "feasible",
    )


def test_task_rejections_over_zenoh_then_still_serving(daemon) -> None:
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-rej")
    cases = [
        *REJECTIONS,
        (
            "start_mismatch",
            json.dumps(quick_task("mismatch", [[5, 5], [1, 1]])).encode(),
            "mismatch",
            "/waypoints/0",
        ),
        (
            "start_mismatch",
            json.dumps(
                dict(quick_task("other-joints", [[0, 0], [1, 1]]), joints=["a", "b"])
            ).encode(),
            "other-joints",
            "/joints",
        ),
    ]
    with client.subscribe_solutions() as sols:
        for _, payload, _, _ in cases:
            client.put_task(payload)
        got = []
        deadline = time.monotonic() + 10
        while len(got) < len(cases) and time.monotonic() < deadline:
            try:
                got.append(sols.get(0.5))
            except Exception:
                pass
    assert len(got) == len(cases), got
    # One Solution per task (immediate rejections may overtake a task being planned).
    by_id = {s["task_id"]: s for s in got if s["task_id"] is not None}
    assert sorted(s["error"]["code"] for s in got if s["task_id"] is None) == [
        "invalid_json",
        "too_large",
    ]
    for code, _, task_id, path in cases:
        if task_id is None:
            continue
        sol = by_id[task_id]
        assert sol["error"] is not None and sol["error"]["code"] == code, (code, sol)
        if path:
            assert sol["error"]["path"] == path
        assert sol["start_stamp_ns"] is None
    # ... and the daemon still plans and executes.
    ok = client.execute(quick_task("after-rejections", [[0, 0], [5, 5]]), timeout_s=10)
    assert ok["status"] in ("optimal", "feasible")
    with client.subscribe_status() as sts:
        st = sts.get(3)
    assert st["tasks_rejected"] >= len(cases)


def garbage(seed: int) -> bytes:
    """Deterministic junk: random bytes, random JSON values, broken tasks."""
    import random

    rng = random.Random(seed)
    kind = seed % 6
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 1:
        return json.dumps(
            rng.choice([None, 1, "task", [], [1, 2], {"id": 5}, {"id": ""}, True, 1e308])
        ).encode()
    if kind == 2:
        return ("[" * 5000 + "]" * 5000).encode()  # nests too deeply
    if kind == 3:
        t = quick_task(f"g{seed}", [[0, 0], [1, 1]])
        t["limits"]["velocity"] = rng.choice([[-1, 1], [0, 1], ["x", 1], [1], None, [1e400, 1]])
        return json.dumps(t).encode()
    if kind == 4:
        t = quick_task(f"g{seed}", [[0, 0], [1, 1]])
        t[rng.choice(["budget_ms", "min_interval", "method", "mode", "seed", "start"])] = (
            rng.choice([-5, "fast", [], {"x": 1}, 1e9])
        )
        return json.dumps(t).encode()
    return b"\xff\xfe" + rng.randbytes(50)


def test_garbage_never_stops_the_daemon(daemon) -> None:
    _, client = daemon
    payloads = [garbage(i) for i in range(36)] + [b"x" * (3 * 1024 * 1024)]
    for p in payloads:
        sol = client.plan(p, timeout_s=10)
        assert sol["status"] in ("rejected", "infeasible"), (p[:80], sol)
        assert sol["error"]["code"] in (
            "invalid_json",
            "invalid_task",
            "invalid_value",
            "too_large",
        ), sol["error"]
    with client.subscribe_solutions() as sols:
        client.session.delete(f"{client.prefix}/task")  # a DELETE is no task: no Solution
        for p in payloads:
            client.put_task(p)
        got = []
        deadline = time.monotonic() + 10
        while len(got) < len(payloads) and time.monotonic() < deadline:
            try:
                got.append(sols.get(0.5))
            except Exception:
                pass
        time.sleep(0.2)
        got += sols.drain()
    assert len(got) == len(payloads)
    assert all(s["status"] in ("rejected", "infeasible") for s in got)
    assert client.plan(quick_task("alive", [[0, 0], [1, 1]]), timeout_s=10)["status"] in (
        "optimal",
        "feasible",
    )


def test_send_cli_plan_only_and_execute(daemon, tmp_path: Path) -> None:
    d, client = daemon
    go_to(client, [0.0, 0.0], "home-cli")
    pos = wait_idle(client)["position"]
    task_file = tmp_path / "task.yaml"
    import yaml

    task_file.write_text(yaml.safe_dump(quick_task("cli-1", [pos, [0, 10]])))
    base = [
        sys.executable,
        "-m",
        "tjd",
        "send",
        str(task_file),
        "--connect",
        d.endpoint,
        "--timeout",
        "10",
    ]
    out = subprocess.run(
        [*base, "--plan-only", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, out.stderr
    sol = json.loads(out.stdout)
    assert sol["task_id"] == "cli-1" and sol["start_stamp_ns"] is None
    out = subprocess.run(base, cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "cli-1" in out.stdout and "starts at" in out.stdout
    # laid out like `tjd plan`: peaks against the limits, rounded numbers, a readable start time
    assert "duration:" in out.stdout and "objective:" in out.stdout and "margin" in out.stdout, (
        out.stdout
    )
    assert "j2      velocity" in out.stdout and "100.0000" in out.stdout, out.stdout
    assert not re.search(r"\d\.\d{7,}|\d{12,}", out.stdout), (
        out.stdout
    )  # no raw floats or ns stamps
    assert re.search(r"starts at \d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}\+00:00", out.stdout), (
        out.stdout
    )
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"id": "x"}))
    out = subprocess.run(
        [sys.executable, "-m", "tjd", "send", str(bad), "--plan-only", "--connect", d.endpoint],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "invalid_task" in out.stdout
    wait_idle(client)


def test_no_daemon_is_a_client_error(daemon) -> None:
    _, _client = daemon
    other = Client(daemon[0].endpoint, robot="nobody")
    try:
        with pytest.raises(ClientError):
            other.plan(quick_task("x", [[0, 0], [1, 1]]), timeout_s=1)
        assert not other.wait_alive(0.3)
    finally:
        other.close()


def test_a_task_behind_a_failing_one_is_judged_by_where_the_robot_really_will_be(daemon) -> None:
    # A (infeasible: its start velocity breaks the limit) never moves the
    # robot, so B, put right behind it and starting at the robot's position,
    # must be accepted, not rejected against A's end.
    _, client = daemon
    go_to(client, [0.0, 0.0], "home-behind")
    a = quick_task("fails-first", [[0, 0], [9, 9]], start={"velocity": [500, 0]})
    b = quick_task("then-from-here", [[0, 0], [4, -4]])
    with client.subscribe_solutions() as sols:
        client.put_task(a)
        client.put_task(b)
        got: dict[str, dict] = {}
        deadline = time.monotonic() + 10
        while len(got) < 2 and time.monotonic() < deadline:
            try:
                s = sols.get(0.5)
            except Exception:
                continue
            got[s["task_id"]] = s
    assert got["fails-first"]["status"] == "infeasible"
    assert got["then-from-here"]["status"] in ("optimal", "feasible"), got["then-from-here"]
    wait_idle(client)
