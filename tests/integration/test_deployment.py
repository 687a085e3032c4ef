"""Overload, SIGTERM while moving, and the routed deployment (router + two daemons)."""

from __future__ import annotations

import json
import signal
import socket
import time
from pathlib import Path

import pytest

from tests.integration._support import (
    Client,
    DaemonProcess,
    collect_until_idle,
    free_port,
    quick_task,
    wait_idle,
)

pytestmark = pytest.mark.integration


def test_burst_beyond_queue_max_gets_busy_and_every_task_a_solution(start_daemon) -> None:
    queue_max = 4
    # The queue bound is under test, not admission's wait bound: quick_task's
    # 2 s budget would make the third queued task's expected wait exceed it.
    _, client = start_daemon(
        sets=[
            f"stream.queue_max={queue_max}",
            "planner.max_wait_ms=120000",
            "recording.enabled=false",
        ]
    )
    first = client.execute(quick_task("burst-home", [[0, 0], [1, 1]]), timeout_s=10)
    assert first["status"] in ("optimal", "feasible")
    wait_idle(client)
    n = 14
    tasks = [
        quick_task(f"burst-{i}", [[1, 1], [6, 6]] if i % 2 == 0 else [[6, 6], [1, 1]])
        for i in range(n)
    ]
    with client.subscribe_solutions() as sols:
        for t in tasks:
            client.put_task(t)
        got: dict[str, list[dict]] = {}
        deadline = time.monotonic() + 20
        while sum(len(v) for v in got.values()) < n and time.monotonic() < deadline:
            try:
                s = sols.get(0.5)
            except Exception:
                continue
            got.setdefault(s["task_id"], []).append(s)
        time.sleep(0.3)
        for s in sols.drain():
            got.setdefault(s["task_id"], []).append(s)
    assert sorted(got) == sorted(t["id"] for t in tasks), "no lost Solutions"
    assert all(len(v) == 1 for v in got.values()), "exactly one Solution per task"
    codes = {tid: (v[0]["error"] or {}).get("code") for tid, v in got.items()}
    busy = [tid for tid, c in codes.items() if c == "busy"]
    accepted = [tid for tid, c in codes.items() if c is None]
    # The active task frees a slot as it starts, so one or two more than queue_max may get in.
    assert len(busy) >= n - queue_max - 2, codes
    assert queue_max <= len(accepted) <= queue_max + 2, codes
    assert set(codes.values()) <= {None, "busy", "start_mismatch"}, codes
    assert "burst-0" in accepted  # the first ones are admitted
    for tid in busy:
        assert "queue" in got[tid][0]["error"]["message"]
    # Still serving afterwards.
    wait_idle(client, timeout_s=15)
    assert client.plan(quick_task("after-burst", [[0, 0], [1, 1]]), timeout_s=10)["status"] in (
        "optimal",
        "feasible",
    )


def test_sigterm_while_moving_exits_0_within_2_s_with_a_valid_recording(start_daemon) -> None:
    # The daemon's first plan of this shape builds its solver, and no closed-form point
    # meets its position limits: on a loaded machine (taskset -c 0 beside two busy
    # processes, 1 run in 19) the build took half of a 2 s budget, and the answer was
    # busy. The recording must hold this one task: a budget no build runs out of.
    budget = ["planner.max_budget_ms=10000", "planner.max_wait_ms=10000"]
    daemon, client = start_daemon(sets=["recording.flush_seconds=0.2", *budget])
    task = quick_task("term", [[-80, -80], [80, 80], [-80, 80]], budget_ms=10_000)
    sol = client.execute(task, timeout_s=30)
    assert sol["status"] in ("optimal", "feasible") and sol["duration"] > 1.0, sol["error"]
    with client.subscribe_setpoints() as sps:
        while True:  # well under way: >= 200 setpoints recorded
            sp = sps.get(5)
            if sp["task_id"] == "term" and sp["t"] > 0.4:
                break
    t0 = time.monotonic()
    daemon.proc.send_signal(signal.SIGTERM)
    rc = daemon.proc.wait(10)
    elapsed = time.monotonic() - t0
    assert rc == 0, daemon.log()
    print(f"shutdown took {elapsed:.3f} s")
    assert elapsed < 2.0, f"shutdown took {elapsed:.2f} s"
    from mcap.reader import make_reader

    files = sorted(Path(daemon.recdir).glob("*.mcap"))
    assert files, "a recording was written"
    topics: dict[str, int] = {}
    solutions = []
    with open(files[-1], "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == "/tjd/solution":
                solutions.append(json.loads(message.data))
    # The readiness probe (plan query b"x") is recorded too: on /tjd/rejected with its Solution.
    assert topics.get("/tjd/task") == 1 and topics.get("/tjd/rejected", 0) >= 1
    assert [s["task_id"] for s in solutions if s["task_id"] is not None] == ["term"]
    assert topics.get("/tjd/setpoint", 0) >= 200 and topics.get("/tjd/status", 0) >= 1


def test_replace_not_ready_before_the_hand_over_keeps_the_current_motion(start_daemon) -> None:
    # A 3 ms hand-over leaves no time to plan: every replace must be refused.
    _, client = start_daemon(sets=["stream.handover_s=0.003", "recording.enabled=false"])
    with client.subscribe_setpoints() as sps:
        s1 = client.execute(quick_task("keep", [[0, 0], [60, 60]]), timeout_s=10)
        assert s1["status"] in ("optimal", "feasible")
        while True:
            sp = sps.get(5)
            if sp["task_id"] == "keep" and sp["t"] > 0.1:
                break
        s2 = client.execute(
            quick_task("too-late", [[0, 0], [-50, 0]], mode="replace"), timeout_s=10
        )
        assert s2["status"] == "rejected" and s2["error"]["code"] == "busy", s2
        assert "hand-over" in s2["error"]["message"] and "continues" in s2["error"]["message"]
        rest = collect_until_idle(sps, {"keep"}, extra_idle=1)
    assert {sp["task_id"] for sp in rest} == {"keep", None}
    assert rest[-1]["position"] == pytest.approx([60, 60], abs=1e-9)


def test_sighup_reloads_live_keys_and_rejects_a_bad_config(start_daemon, tmp_path: Path) -> None:
    cfg = tmp_path / "tjd.yaml"
    cfg.write_text("planner:\n  budget_ms: 80\nlog:\n  level: info\n")
    daemon, client = start_daemon(sets=["recording.enabled=false"], args=["--config", str(cfg)])
    cfg.write_text("planner:\n  budget_ms: 40\nstream:\n  queue_max: 3\nlog:\n  level: info\n")
    daemon.proc.send_signal(signal.SIGHUP)
    deadline = time.monotonic() + 5
    while "reloaded" not in daemon.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    log = daemon.log()
    assert "configuration reloaded" in log
    assert "need a restart" in log and "stream.queue_max" in log
    assert "planner.budget_ms" not in log.split("need a restart")[1].splitlines()[0]  # applied live
    cfg.write_text("planner:\n  budget: 40\n")  # unknown key
    daemon.proc.send_signal(signal.SIGHUP)
    deadline = time.monotonic() + 5
    while "rejected" not in daemon.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "planner.budget" in daemon.log() and "keeping the old one" in daemon.log()
    assert client.plan(quick_task("after-hup", [[0, 0], [1, 1]]), timeout_s=10)["status"] in (
        "optimal",
        "feasible",
    )
    with client.subscribe_setpoints() as sps:
        client.execute(quick_task("after-hup", [[0, 0], [1, 1]]), timeout_s=10)
        a, b = sps.get(5), sps.get(5)
    assert b["stamp_ns"] - a["stamp_ns"] == 2_000_000
    assert daemon.proc.poll() is None


def test_systemd_notify_ready_watchdog_stopping(tmp_path: Path) -> None:
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    d = DaemonProcess(
        tmp_path,
        sets=["recording.enabled=false"],
        env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "400000"},
    )
    messages: list[str] = []

    def read_until(pred, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                messages.append(sock.recv(4096).decode())
            except TimeoutError:
                continue
            if pred():
                return

    try:
        read_until(lambda: any("READY=1" in m for m in messages), 30)
        assert any("READY=1" in m for m in messages), messages
        ready = next(m for m in messages if "READY=1" in m)
        assert "STATUS=" in ready or any(m.startswith("STATUS=") for m in messages)
        # The daemon holds no position yet, but the loop runs: the watchdog is fed.
        read_until(lambda: sum("WATCHDOG=1" in m for m in messages) >= 3, 5)
        assert sum("WATCHDOG=1" in m for m in messages) >= 3
        d.proc.send_signal(signal.SIGTERM)
        read_until(lambda: any("STOPPING=1" in m for m in messages), 5)
        assert any("STOPPING=1" in m for m in messages)
    finally:
        assert d.terminate() == 0, d.log()
        sock.close()


def test_sigterm_during_a_burst_answers_every_received_task(start_daemon) -> None:
    daemon, client = start_daemon(
        sets=["stream.queue_max=64", "stream.initial_position=[1,1]", "recording.enabled=false"]
    )
    n = 30
    with client.subscribe_solutions() as sols:
        for i in range(n):
            # method ga: 50 generations a task, so that 30 of them cannot all be planned
            # before the SIGTERM however fast the machine (sqp plans these in ~10 ms each)
            waypoints = [[1, 1], [6, 6]] if i % 2 == 0 else [[6, 6], [1, 1]]
            client.put_task(quick_task(f"stop-{i}", waypoints, method="ga"))
        time.sleep(0.05)
        t0 = time.monotonic()
        daemon.proc.send_signal(signal.SIGTERM)
        rc = daemon.proc.wait(10)
        elapsed = time.monotonic() - t0
        time.sleep(0.3)
        got = sols.drain()
    assert rc == 0 and elapsed < 2.0, (rc, elapsed)
    ids = [s["task_id"] for s in got]
    assert sorted(ids) == sorted(f"stop-{i}" for i in range(n)), (
        "one Solution for every task, even on shutdown"
    )
    late = [s for s in got if s["error"] and "shutting down" in s["error"]["message"]]
    assert late and all(s["error"]["code"] == "busy" for s in late)  # the shutdown path ran


def open_router(port: int):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def test_routed_deployment_two_robots_each_answer_only_their_keys(tmp_path: Path) -> None:
    rport = free_port()
    router = open_router(rport)
    endpoint = f"tcp/127.0.0.1:{rport}"
    zsets = ["zenoh.mode=client", f"zenoh.connect=[{endpoint}]", "zenoh.listen=[]"]
    daemons: list[DaemonProcess] = []
    clients: list[Client] = []
    try:
        for robot in ("arm", "left"):
            daemons.append(
                DaemonProcess(
                    tmp_path, robot=robot, zenoh_sets=zsets, sets=["recording.enabled=false"]
                )
            )
        for d in daemons:
            c = Client(endpoint, robot=d.robot, mode="client")
            clients.append(c)
            d.wait_ready(c)
        arm, left = clients
        # Both daemons are on the routed network ...
        tokens = sorted(
            str(r.ok.key_expr)
            for r in arm.session.liveliness().get("tjd/*/alive", timeout=2)
            if r.ok
        )
        assert tokens == ["tjd/arm/alive", "tjd/left/alive"]
        # ... and each answers only its own plan key: exactly one reply each.
        for robot in ("arm", "left"):
            payload = json.dumps(quick_task(f"routed-{robot}", [[0, 0], [3, 3]]))
            replies = list(arm.session.get(f"tjd/{robot}/plan", payload=payload, timeout=10))
            assert len(replies) == 1
            sol = json.loads(replies[0].ok.payload.to_bytes())
            assert sol["task_id"] == f"routed-{robot}" and sol["status"] in ("optimal", "feasible")
        # Executing on one robot moves only that robot.
        with arm.subscribe_setpoints() as arm_sp, left.subscribe_setpoints() as left_sp:
            sol = arm.execute(quick_task("routed-move", [[0, 0], [4, -4]]), timeout_s=10)
            assert sol["status"] in ("optimal", "feasible")
            got = [arm_sp.get(5) for _ in range(20)]
            assert {sp["task_id"] for sp in got} & {"routed-move"}
            time.sleep(0.2)
            assert left_sp.drain() == [], "the other robot has no position and publishes nothing"
        with left.subscribe_status() as st:
            status = st.get(3)
        assert status["tasks_received"] == 0
    finally:
        for c in clients:
            c.close()
        for d in daemons:
            assert d.terminate() == 0, d.log()
        router.close()


def test_client_mode_daemon_waits_for_its_router(tmp_path: Path) -> None:
    rport = free_port()
    endpoint = f"tcp/127.0.0.1:{rport}"
    zsets = ["zenoh.mode=client", f"zenoh.connect=[{endpoint}]", "zenoh.listen=[]"]
    d = DaemonProcess(tmp_path, zenoh_sets=zsets, sets=["recording.enabled=false"])
    router = None
    client = None
    try:
        deadline = time.monotonic() + 30
        while "no Zenoh router reachable" not in d.log() and time.monotonic() < deadline:
            assert d.proc.poll() is None, d.log()
            time.sleep(0.1)
        assert "no Zenoh router reachable" in d.log()
        router = open_router(rport)
        client = Client(endpoint, mode="client")
        d.wait_ready(client, timeout_s=20)
        assert client.plan(quick_task("late-router", [[0, 0], [1, 1]]), timeout_s=10)["status"] in (
            "optimal",
            "feasible",
        )
    finally:
        if client is not None:
            client.close()
        assert d.terminate() == 0, d.log()
        if router is not None:
            router.close()
