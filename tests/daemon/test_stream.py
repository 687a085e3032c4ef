"""The streaming thread's parts without Zenoh: scheduling modes, lateness percentiles,
the encode-ahead loop on a fake clock, the Zenoh tuning and the link table parser."""

from __future__ import annotations

import errno
import os
import threading
from unittest import mock

import numpy as np
import pytest
from _fake_clock import FakeClock

from tjd.config import load_config
from tjd.daemon import links, realtime
from tjd.daemon import stream as stream_mod
from tjd.daemon.executor import Executor
from tjd.daemon.realtime import RealtimeMode, SchedPolicy, enter_realtime
from tjd.daemon.schedule import HISTOGRAM_MAX_US, LatenessStats, Ticker
from tjd.daemon.stream import Streamer, StreamHooks
from tjd.daemon.transport import tune_zenoh_config, wait_before_drop_us
from tjd.errors import ConfigError

PERIOD = 1_000_000


def _denied(*_a: object) -> None:
    raise PermissionError(errno.EPERM, "Operation not permitted")


# ------------------------------------------------------------ scheduling modes


def test_realtime_auto_falls_back_and_says_why() -> None:
    with mock.patch.object(os, "sched_setscheduler", _denied):
        sched = enter_realtime(RealtimeMode.AUTO, 40, PERIOD)
    assert sched.policy is SchedPolicy.OTHER and sched.priority == 0
    assert "not permitted" in sched.reason and "LimitRTPRIO=40" in sched.reason
    assert sched.to_dict()["policy"] == "SCHED_OTHER"
    assert "stream.realtime auto" in sched.describe()


def test_realtime_on_refuses_to_run_without_it() -> None:
    with (
        mock.patch.object(os, "sched_setscheduler", _denied),
        pytest.raises(ConfigError) as err,
    ):
        enter_realtime(RealtimeMode.ON, 40, PERIOD)
    assert err.value.key == "stream.realtime" and "not permitted" in str(err.value)


def test_realtime_off_never_asks() -> None:
    calls = []
    with mock.patch.object(os, "sched_setscheduler", lambda *a: calls.append(a)):
        sched = enter_realtime(RealtimeMode.OFF, 40, PERIOD)
    assert calls == [] and sched.policy is SchedPolicy.OTHER and "off" in sched.reason


def test_realtime_granted_reports_fifo() -> None:
    calls = []
    with mock.patch.object(os, "sched_setscheduler", lambda *a: calls.append(a)):
        sched = enter_realtime(RealtimeMode.AUTO, 33, PERIOD)
    assert calls and calls[0][1] == os.SCHED_FIFO and calls[0][2].sched_priority == 33
    assert sched.policy is SchedPolicy.FIFO and sched.priority == 33


def test_switch_interval_is_a_tenth_of_a_period_within_bounds() -> None:
    assert realtime.switch_interval_s(1_000_000) == pytest.approx(100e-6)
    assert realtime.switch_interval_s(500_000) == pytest.approx(50e-6)
    assert realtime.switch_interval_s(1_000_000_000) == pytest.approx(0.005)


def test_config_realtime_values() -> None:
    assert load_config(None, []).stream.realtime == "auto"
    # YAML 1.1 reads bare on/off as booleans: they mean the words.
    assert load_config(None, ["stream.realtime=on"]).stream.realtime == "on"
    assert load_config(None, ["stream.realtime=off"]).stream.realtime == "off"
    with pytest.raises(ConfigError) as err:
        load_config(None, ["stream.realtime=always"])
    assert err.value.key == "stream.realtime"
    with pytest.raises(ConfigError):
        load_config(None, ["stream.realtime_priority=100"])


# ----------------------------------------------------------- lateness windows


def test_recent_window_is_exact_and_rolls() -> None:
    stats = LatenessStats(PERIOD)  # window: one second = 1000 samples
    assert stats.window == 1000
    for us in range(3000):
        stats.record(us * 1000)
    recent = stats.recent()
    assert recent.samples == 1000
    assert recent.p50_us == 2499.0  # nearest rank 500 of 2000..2999
    assert recent.p99_us == 2989.0
    assert recent.max_us == 2999.0


def test_overall_histogram_percentiles_and_overflow() -> None:
    stats = LatenessStats(PERIOD)
    rng = np.random.default_rng(3)
    values_us = rng.integers(0, 900, size=5000)
    for v in values_us:
        stats.record(int(v) * 1000 + 500)  # mid-bucket
    stats.record((HISTOGRAM_MAX_US + 5000) * 1000)  # one beyond the histogram
    overall = stats.overall()
    exact = np.sort(np.append(values_us * 1000 + 500, (HISTOGRAM_MAX_US + 5000) * 1000)) / 1e3
    n = exact.size
    assert overall.samples == n
    # Upper bucket edge: at most 1 us above the exact nearest-rank value.
    for q, got in ((0.5, overall.p50_us), (0.99, overall.p99_us)):
        want = exact[int(np.ceil(q * n)) - 1]
        assert want <= got <= want + 1.0
    assert overall.max_us == HISTOGRAM_MAX_US + 5000


def test_empty_stats() -> None:
    stats = LatenessStats(PERIOD)
    assert stats.recent().samples == 0 and stats.overall().to_dict() == {
        "samples": 0,
        "p50_us": 0.0,
        "p99_us": 0.0,
        "max_us": 0.0,
    }


# ----------------------------------------------------- encode-ahead stream loop


class FakePublisher:
    def __init__(
        self, clock: FakeClock, stop: threading.Event, n: int, put_cost_ns: int = 0
    ) -> None:
        self.clock, self.stop, self.n, self.put_cost_ns = clock, stop, n, put_cost_ns
        self.sent: list[tuple[int, str]] = []  # (monotonic ns at put, body)

    def put(self, body: str) -> None:
        self.sent.append((self.clock.monotonic_ns(), body))
        self.clock.stall(self.put_cost_ns)
        if len(self.sent) >= self.n:
            self.stop.set()


def test_stream_loop_publishes_each_sample_once_in_order_at_its_deadline() -> None:
    import json

    clock = FakeClock()
    ticker = Ticker(PERIOD, clock)
    executor = Executor(PERIOD, ticker.start_real_ns, initial_position=[0.0, 0.0])
    executor.held_joints = ("a", "b")
    stop = threading.Event()
    pub = FakePublisher(clock, stop, 200, put_cost_ns=300_000)  # every put costs 0.3 periods
    stats = LatenessStats(PERIOD)
    beats = []
    streamer = Streamer(
        ticker,
        executor,
        stats,
        pub,
        StreamHooks(beat=lambda: beats.append(1), state_changed=lambda: None),
        stop,
        mode=RealtimeMode.OFF,
    )
    streamer.scheduling = enter_realtime(RealtimeMode.OFF, 1, PERIOD)
    streamer._loop()  # on this thread: the fake clock is not thread-safe
    msgs = [json.loads(body) for _, body in pub.sent]
    assert [m["seq"] for m in msgs] == list(range(200))
    assert [m["stamp_ns"] - msgs[0]["stamp_ns"] for m in msgs] == [k * PERIOD for k in range(200)]
    # Sampling and encoding happen before the deadline: each put starts exactly on it.
    assert [t - ticker.deadline(k) for k, (t, _) in enumerate(pub.sent)] == [0] * 200
    assert stats.samples == 200 and stats.max_lateness_ns == 0 and stats.deadline_misses == 0
    assert streamer.published == 200 and beats
    fields = streamer.status_fields()
    assert (
        fields["setpoints_published"] == 200
        and fields["lateness_us"]["since_start"]["samples"] == 200
    )
    assert fields["scheduling"]["policy"] == "SCHED_OTHER" and fields["congested_links"] == []


# -------------------------------------------------------------- Zenoh tuning


def test_tune_zenoh_config_caps_wait_and_grows_the_real_time_queue() -> None:
    zenoh = pytest.importorskip("zenoh")
    conf = zenoh.Config()
    assert tune_zenoh_config(conf, PERIOD) == wait_before_drop_us(PERIOD) == 250
    assert (
        conf.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop") == "250"
    )
    assert conf.get_json("transport/link/tx/queue/size/real_time") == "16"
    # A smaller value the user chose is kept.
    conf.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "20")
    assert tune_zenoh_config(conf, PERIOD) == 20
    assert wait_before_drop_us(500_000) == 125 and wait_before_drop_us(10_000) == 10


def test_config_cpu_latency_values() -> None:
    assert load_config(None).stream.cpu_latency_us is None
    assert load_config(None, ["stream.cpu_latency_us=0"]).stream.cpu_latency_us == 0
    for bad, rule in (("-1", "must be >= 0, got -1"), ("fast", "must be an integer")):
        with pytest.raises(ConfigError) as info:
            load_config(None, [f"stream.cpu_latency_us={bad}"])
        assert info.value.key == "stream.cpu_latency_us" and rule in str(info.value)


def test_hold_cpu_latency_writes_the_request_and_says_why_not(tmp_path) -> None:
    import struct

    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    fd, what = realtime.hold_cpu_latency(0, str(device))
    try:
        assert fd is not None and "held at <= 0 us" in what
        assert struct.unpack("i", device.read_bytes()) == (0,)  # the kernel's binary format
    finally:
        os.close(fd)
    fd, what = realtime.hold_cpu_latency(0, str(tmp_path / "missing"))
    assert fd is None and "cannot open" in what and "needs root" in what


def test_streamer_holds_the_cpu_latency_while_it_runs_and_reports_it(monkeypatch, tmp_path) -> None:
    fd = os.open(tmp_path / "request", os.O_WRONLY | os.O_CREAT)
    asked: list[int] = []
    monkeypatch.setattr(stream_mod, "hold_cpu_latency", lambda us: (asked.append(us) or fd, "ok"))
    ticker = Ticker(PERIOD, FakeClock())
    executor = Executor(PERIOD, ticker.start_real_ns, initial_position=[0.0])
    hooks = StreamHooks(beat=lambda: None, state_changed=lambda: None)
    streamer = Streamer(
        ticker, executor, LatenessStats(PERIOD), None, hooks, threading.Event(), cpu_latency_us=0
    )
    streamer._hold_cpu_latency()  # what start() does first
    streamer.scheduling = enter_realtime(RealtimeMode.OFF, 1, PERIOD)
    assert asked == [0] and streamer.status_fields()["scheduling"]["cpu_latency_us"] == 0
    streamer.join(1.0)  # released with the stream
    with pytest.raises(OSError):
        os.fstat(fd)
    assert streamer.status_fields()["scheduling"]["cpu_latency_us"] is None


# --------------------------------------------------------------- link table


def test_proc_net_addresses() -> None:
    assert links._address("0100007F:8FE2") == "127.0.0.1:36834"
    assert links._address("00000000000000000000000001000000:1D27") == "[::1]:7463"


def test_own_links_are_listed_with_their_send_queue() -> None:
    import socket

    if not os.path.exists("/proc/self/net/tcp"):
        pytest.skip("no /proc/self/net/tcp")
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    cli = socket.create_connection(srv.getsockname())
    peer, _ = srv.accept()
    try:
        peer.setblocking(False)
        sent = 0
        try:
            while True:  # the client never reads: fill the send queue
                sent += peer.send(b"x" * 65536)
        except BlockingIOError:
            pass
        port = cli.getsockname()[1]
        mine = [link for link in links.tcp_links() if link.peer == f"127.0.0.1:{port}"]
        assert len(mine) == 1 and mine[0].unsent_bytes > 0
        congested = links.congested_links(
            threshold_bytes=min(sent, links.CONGESTED_UNSENT_BYTES) // 2
        )
        assert f"127.0.0.1:{port}" in [link.peer for link in congested]
    finally:
        for s in (cli, peer, srv):
            s.close()


# ---------------------------------------------------- recording what was sent


def test_recorder_keeps_the_published_bytes(tmp_path) -> None:
    import json

    from mcap.reader import make_reader

    from tjd.recording import Recorder, recording_files

    msgs = [
        {
            "seq": i,
            "stamp_ns": 1_765_000_000_000_000_000 + i * PERIOD,
            "task_id": None,
            "t": None,
            "joints": ["a"],
            "position": [0.1 * i],
            "velocity": [0.0],
            "acceleration": [0.0],
        }
        for i in range(5)
    ]
    bodies = [json.dumps(m, separators=(",", ":")) for m in msgs]
    with Recorder(tmp_path, setpoint_every=2) as rec:
        for m, body in zip(msgs, bodies, strict=True):
            rec.record_setpoint(m, log_time_ns=m["stamp_ns"], encoded=body)
    [path] = recording_files(tmp_path)
    with open(path, "rb") as f:
        got = [
            (msg.publish_time, msg.data)
            for _, ch, msg in make_reader(f).iter_messages()
            if ch.topic == "/tjd/setpoint"
        ]
    assert got == [(msgs[i]["stamp_ns"], bodies[i].encode()) for i in (0, 2, 4)]
