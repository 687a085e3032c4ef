"""The dedicated publisher process and what feeds it, without a daemon: endpoints and lead, the
feeding lead_ns ahead (idle too) on a fake clock, the process's hardening (spin, mlockall, gc)
and thread promotion; one real process over Zenoh on loopback."""

from __future__ import annotations

import errno
import os
import threading
from unittest import mock

import pytest
from _fake_clock import FakeClock

from tests.integration._support import free_port
from tjd.daemon import realtime
from tjd.daemon.executor import Executor
from tjd.daemon.realtime import RealtimeMode, enter_realtime
from tjd.daemon.schedule import LatenessStats, Ticker
from tjd.daemon.stream import Streamer, StreamHooks

PERIOD = 1_000_000


# ------------------------------------------------------ the publisher process


def test_publisher_endpoints_and_lead() -> None:
    from tjd.config import ZenohConfig
    from tjd.daemon.publisher import lead_ns_for, publisher_endpoints

    assert publisher_endpoints(ZenohConfig(listen=("tcp/0.0.0.0:7447", "tcp/[::]:7448"))) == [
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:7448",
    ]
    assert (
        publisher_endpoints(ZenohConfig(listen=("tcp/127.0.0.1:0",))) == []
    )  # the port is not known yet
    assert publisher_endpoints(
        ZenohConfig(mode="client", listen=(), connect=("tcp/10.0.0.2:7447",))
    ) == ["tcp/10.0.0.2:7447"]
    assert lead_ns_for(2_000_000, 0.05) == 12_500_000  # a quarter of the hand-over
    assert lead_ns_for(2_000_000, 0.003) == 2_000_000  # at least a period
    assert lead_ns_for(1_000_000, 10.0) == 20_000_000  # at most 20 ms


def _denied(*_a: object) -> None:
    raise PermissionError(errno.EPERM, "Operation not permitted")


def test_auto_publisher_is_the_process_only_with_fifo_and_a_cpu_to_spare() -> None:
    granted: list[tuple[int, int]] = []

    def grant(_pid: int, policy: int, param: os.sched_param) -> None:
        granted.append((policy, param.sched_priority))

    with mock.patch.object(os, "sched_setscheduler", grant):
        assert realtime.auto_publisher_refusal(RealtimeMode.AUTO, 33, cpus=2) is None
        assert realtime.auto_publisher_refusal(RealtimeMode.ON, 33, cpus=8) is None
        one_cpu = realtime.auto_publisher_refusal(RealtimeMode.AUTO, 33, cpus=1)
        off = realtime.auto_publisher_refusal(RealtimeMode.OFF, 33, cpus=8)
    assert granted == [(os.SCHED_FIFO, 33)] * 2  # asked of the OS, on the probe thread
    assert one_cpu is not None and "one CPU" in one_cpu
    assert off is not None and "stream.realtime is off" in off
    with mock.patch.object(os, "sched_setscheduler", _denied):
        refused = realtime.auto_publisher_refusal(RealtimeMode.AUTO, 33, cpus=2)
    assert refused is not None and "SCHED_FIFO priority 33 not permitted" in refused
    assert "LimitRTPRIO=33" in refused


def test_fifo_probe_leaves_the_calling_thread_as_it_was() -> None:
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    realtime.fifo_refusal(1)  # permitted (root) or not: either way only the probe asked
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_publisher_plan_follows_stream_publisher() -> None:
    from tjd.config import load_config
    from tjd.daemon.stream import PublisherPlan, publisher_plan

    listen = "zenoh.listen=[tcp/127.0.0.1:7447]"

    def plan(*sets: str) -> PublisherPlan:
        return publisher_plan(load_config(None, [listen, *sets]), "tjd/arm/setpoint", PERIOD, 0)

    assert load_config(None, []).stream.publisher == "auto"
    assert plan("stream.publisher=thread") == (None, 0, "stream.publisher is thread")
    spec, lead_ns, why = plan("stream.publisher=process", "stream.realtime=off")
    assert spec is not None and lead_ns > 0 and why == "stream.publisher is process"
    spec, _, why = plan("stream.publisher=auto", "stream.realtime=off")
    assert spec is None and why.startswith("stream.publisher is auto and stream.realtime is off")
    with (
        mock.patch.object(os, "sched_setscheduler", lambda *a: None),
        mock.patch.object(os, "sched_getaffinity", lambda _pid: {0, 1}),
    ):
        spec, _, why = plan("stream.publisher=auto")
    assert spec is not None and why.startswith("stream.publisher is auto, SCHED_FIFO is permitted")


def test_publisher_process_puts_every_sample_in_order_never_early(tmp_path) -> None:
    import json
    import time

    zenoh = pytest.importorskip("zenoh")
    from tjd.config import ZenohConfig
    from tjd.daemon.publisher import PublisherLink, PublisherSpec

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    got: list[tuple[int, int]] = []  # (monotonic ns at arrival, k)
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(
            "tjd/test/setpoint",
            lambda smp: got.append((time.monotonic_ns(), json.loads(smp.payload.to_bytes())["k"])),
        )
        start = time.monotonic_ns() + 300_000_000
        spec = PublisherSpec(
            ZenohConfig(listen=()),
            (endpoint,),
            "tjd/test/setpoint",
            PERIOD,
            start,
            RealtimeMode.OFF,
            1,
        )
        link = PublisherLink(spec)
        try:
            assert link.start()["policy"] == "SCHED_OTHER"
            time.sleep(0.2)  # the subscription reaches the publisher's session through this one
            k0 = max(
                0, -(-(time.monotonic_ns() + 200_000_000 - start) // PERIOD)
            )  # deadlines still ahead
            for k in range(k0, k0 + 200):
                link.send(k, json.dumps({"k": k}))
            deadline = time.monotonic() + 10
            while len(got) < 200 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.8)  # one figures refresh while idle
            figures = link.figures
            assert figures.published() == 200 and figures.heartbeat_age_s() < 1.0
            assert figures.summary(False).samples == 200
        finally:
            link.stop()
        sub.undeclare()
    assert [k for _, k in got] == list(range(k0, k0 + 200))
    # Put at (never before) each deadline: arrival is after it.
    assert all(t >= start + k * PERIOD for t, k in got)


def test_publisher_that_cannot_connect_says_why() -> None:
    from tjd.config import ZenohConfig
    from tjd.daemon import publisher
    from tjd.errors import TjdError

    spec = publisher.PublisherSpec(
        ZenohConfig(listen=()),
        ("tcp/127.0.0.1:9",),
        "tjd/x/setpoint",
        PERIOD,
        0,
        RealtimeMode.OFF,
        1,
    )
    link = publisher.PublisherLink(spec)
    with pytest.raises(TjdError, match="cannot open its Zenoh session"):
        link.start()


class FakeLink:
    """What the streamer hands a publisher process: (monotonic ns when sent, k, body)."""

    def __init__(self, clock: FakeClock, stop: threading.Event, n: int) -> None:
        self.clock, self.stop, self.n = clock, stop, n
        self.sent: list[tuple[int, int, str]] = []
        self.pid = 1

        class _Figures:
            @staticmethod
            def heartbeat_age_s() -> float:
                return 0.0

        self.figures = _Figures()

    def send(self, k: int, body: str) -> None:
        self.sent.append((self.clock.monotonic_ns(), k, body))
        if len(self.sent) >= self.n:
            self.stop.set()


def test_a_publisher_process_is_fed_lead_ns_ahead_while_idle_too() -> None:
    import json

    clock = FakeClock()
    ticker = Ticker(PERIOD, clock)
    executor = Executor(PERIOD, ticker.start_real_ns, initial_position=[0.0, 0.0])
    executor.held_joints = ("a", "b")
    stop = threading.Event()
    link = FakeLink(clock, stop, 50)
    lead = 5 * PERIOD
    streamer = Streamer(
        ticker,
        executor,
        LatenessStats(PERIOD),
        None,
        StreamHooks(beat=lambda: None, state_changed=lambda: None),
        stop,
        mode=RealtimeMode.OFF,
        lead_ns=lead,
    )
    streamer.link = link  # type: ignore[assignment]
    streamer.scheduling = enter_realtime(RealtimeMode.OFF, 1, PERIOD)
    streamer._loop()
    assert [k for _, k, _ in link.sent] == list(range(50))
    # Holding (no segment): each sample goes out lead_ns (and half a period) before its deadline.
    assert [t for t, _, _ in link.sent] == [
        max(ticker.deadline(0), ticker.deadline(k) - lead - PERIOD // 2) for k in range(50)
    ]
    msgs = [json.loads(body) for _, _, body in link.sent]
    assert [m["seq"] for m in msgs] == list(range(50)) and {m["task_id"] for m in msgs} == {None}
    # The timeline is taken up to lead_ns ahead: a task arriving now starts after those samples.
    assert executor.next_k == 51  # the 50 sent and the next one, encoded ahead


def test_publisher_spin_is_bounded_by_a_fraction_of_the_period() -> None:
    from tjd.daemon.publisher import MAX_FIFO_SPIN_NS, spin_ns_for

    assert spin_ns_for(1_000_000, True) == MAX_FIFO_SPIN_NS == 150_000
    assert spin_ns_for(500_000, True) == 75_000  # 2 kHz: 15 % of a period
    assert spin_ns_for(1_000_000, False) == 50_000  # SCHED_OTHER: the thread's default
    assert spin_ns_for(100_000, False) == 25_000


def test_lock_memory_says_why_not(monkeypatch) -> None:
    import ctypes

    class FakeLibc:
        @staticmethod
        def mlockall(flags: int) -> int:
            assert flags in (7, 3)  # MCL_CURRENT | MCL_FUTURE (| MCL_ONFAULT)
            ctypes.set_errno(errno.ENOMEM)
            return -1

    monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: FakeLibc())
    why = realtime.lock_memory()
    assert why is not None and "LimitMEMLOCK" in why and "Cannot allocate memory" in why

    class GoodLibc:
        @staticmethod
        def mlockall(flags: int) -> int:
            return 0

    monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: GoodLibc())
    assert realtime.lock_memory() is None


def test_publisher_hardening_is_reported(monkeypatch) -> None:
    import gc

    from tjd.daemon import publisher

    monkeypatch.setattr(publisher, "lock_memory", lambda: "mlockall refused (test)")
    try:
        detail = publisher._harden(
            {"reason": "permitted by the OS", "policy": "SCHED_FIFO"}, 150_000
        )
        assert not gc.isenabled()
    finally:
        gc.unfreeze()
        gc.enable()
    assert detail["publisher"] == "process" and detail["memory_locked"] is False
    assert detail["spin_us"] == 150.0 and detail["policy"] == "SCHED_FIFO"
    assert "dedicated publisher process" in detail["reason"]
    assert "memory not locked: mlockall refused (test)" in detail["reason"]
    assert "garbage collector off" in detail["reason"]


def test_promote_threads_lifts_the_rest_with_reset_on_fork() -> None:
    import io

    names = {"11": "tx-0", "12": "python", "13": "tjd-setpoint", "14": "net-0"}
    policies = {11: os.SCHED_OTHER, 12: os.SCHED_OTHER, 13: os.SCHED_FIFO, 14: os.SCHED_OTHER}
    calls: list[tuple[int, int, int]] = []

    def setscheduler(tid: int, policy: int, param: os.sched_param) -> None:
        calls.append((tid, policy, param.sched_priority))
        policies[tid] = policy

    def fake_open(path: str, *a: object, **k: object) -> io.StringIO:
        return io.StringIO(names[path.split("/")[4]] + "\n")

    fifo_reset = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
    with (
        mock.patch.object(realtime.os, "listdir", lambda _p: list(names)),
        mock.patch.object(realtime.os, "sched_getscheduler", lambda tid: policies[tid]),
        mock.patch.object(realtime.os, "sched_setscheduler", setscheduler),
        mock.patch("builtins.open", fake_open),
    ):
        carriers, helpers = set(), set()
        assert realtime.promote_threads(("tx-",), 39, carriers) == ["tx-0"]
        assert sorted(realtime.promote_threads(None, 1, helpers)) == ["net-0", "python"]
        # Each thread is looked at once.
        assert realtime.promote_threads(None, 1, helpers) == []
    assert calls == [(11, fifo_reset, 39), (12, fifo_reset, 1), (14, fifo_reset, 1)] or sorted(
        calls
    ) == [(11, fifo_reset, 39), (12, fifo_reset, 1), (14, fifo_reset, 1)]
