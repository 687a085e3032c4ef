"""sd_notify datagrams against a real AF_UNIX socket, and the watchdog health gate."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tjd.daemon.sdnotify import Notifier, WatchdogGate


class Receiver:
    """A bound AF_UNIX datagram socket standing in for systemd's notify socket."""

    def __init__(self, address: str, env_name: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.env_name = env_name

    def recv(self, timeout: float = 2.0) -> str:
        self.sock.settimeout(timeout)
        return self.sock.recv(65536).decode("utf-8")

    def nothing(self, timeout: float = 0.05) -> bool:
        self.sock.settimeout(timeout)
        try:
            self.sock.recv(65536)
        except TimeoutError:
            return True
        return False

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(params=["path", "abstract"])
def receiver(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Receiver]:
    if request.param == "path":
        path = str(tmp_path / "notify.sock")
        rx = Receiver(path, path)
    else:
        name = f"tjd-test-{uuid.uuid4().hex}"
        rx = Receiver("\0" + name, "@" + name)
    yield rx
    rx.close()


def test_messages_are_exact_datagrams(receiver: Receiver) -> None:
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name}) as n:
        assert n.enabled
        assert n.ready() is True
        assert receiver.recv() == "READY=1"
        assert n.ready("serving tjd/arm") is True
        assert receiver.recv() == "READY=1\nSTATUS=serving tjd/arm"
        assert n.status("idle, 0 queued") is True
        assert receiver.recv() == "STATUS=idle, 0 queued"
        assert n.watchdog() is True
        assert receiver.recv() == "WATCHDOG=1"
        assert n.stopping() is True
        assert receiver.recv() == "STOPPING=1"
        assert n.notify(ERRNO=5, EXTEND_TIMEOUT_USEC=2000000) is True
        assert receiver.recv() == "ERRNO=5\nEXTEND_TIMEOUT_USEC=2000000"
        assert receiver.nothing()


def test_reloading_carries_monotonic_usec(receiver: Receiver) -> None:
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name}) as n:
        before = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        assert n.reloading() is True
        after = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        lines = receiver.recv().split("\n")
        assert lines[0] == "RELOADING=1"
        key, _, value = lines[1].partition("=")
        assert key == "MONOTONIC_USEC"
        assert value.isdigit()
        assert before <= int(value) <= after
        assert len(lines) == 2


def test_newlines_in_status_cannot_inject_fields(receiver: Receiver) -> None:
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name}) as n:
        n.status("bad\nREADY=1")
        assert receiver.recv() == "STATUS=bad READY=1"


def test_silent_without_notify_socket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.setenv("WATCHDOG_USEC", "5000000")
    n = Notifier.from_env()
    assert not n.enabled
    assert n.watchdog_interval_s is None
    for call in (
        n.ready,
        n.watchdog,
        n.reloading,
        n.stopping,
        lambda: n.status("x"),
        lambda: n.notify(A=1),
    ):
        assert call() is False
    assert n._sock is None  # no socket was even created
    n.close()
    n.close()


def test_watchdog_interval_and_pid(receiver: Receiver) -> None:
    env = {"NOTIFY_SOCKET": receiver.env_name, "WATCHDOG_USEC": "5000000"}
    with Notifier.from_env(env) as n:
        assert n.watchdog_enabled
        assert n.watchdog_interval_s == pytest.approx(2.5)
    with Notifier.from_env(dict(env, WATCHDOG_PID=str(os.getpid()))) as n:
        assert n.watchdog_interval_s == pytest.approx(2.5)
        assert n.watchdog() is True
        assert receiver.recv() == "WATCHDOG=1"
    # The watchdog belongs to another process: this one must not ping it,
    # but its other messages still go out.
    other_pid = os.getpid() + 1
    with Notifier.from_env(dict(env, WATCHDOG_PID=str(other_pid))) as n:
        assert not n.watchdog_enabled
        assert n.watchdog_interval_s is None
        assert n.watchdog() is False
        assert receiver.nothing()
        assert n.status("still talking") is True
        assert receiver.recv() == "STATUS=still talking"


@pytest.mark.parametrize("value", ["", "abc", "0", "-5"])
def test_bad_watchdog_usec_means_no_watchdog(receiver: Receiver, value: str) -> None:
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name, "WATCHDOG_USEC": value}) as n:
        assert n.watchdog_interval_s is None
        assert n.enabled


def test_send_errors_never_raise_and_log_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    missing = str(tmp_path / "nobody-listens.sock")
    caplog.set_level(logging.DEBUG, logger="tjd.daemon.sdnotify")
    with Notifier.from_env({"NOTIFY_SOCKET": missing, "WATCHDOG_USEC": "1000000"}) as n:
        assert n.enabled
        for _ in range(5):
            assert n.ready() is False
            assert n.watchdog() is False
    records = [r for r in caplog.records if r.name == "tjd.daemon.sdnotify"]
    assert len(records) == 1
    assert records[0].levelno == logging.DEBUG
    assert "nobody-listens.sock" in records[0].getMessage()


def test_close_twice_and_after_close(receiver: Receiver) -> None:
    n = Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name})
    assert n.ready() is True
    receiver.recv()
    n.close()
    n.close()
    assert not n.enabled
    assert n.status("late") is False
    assert receiver.nothing()


def test_unset_environment(receiver: Receiver, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NOTIFY_SOCKET", receiver.env_name)
    monkeypatch.setenv("WATCHDOG_USEC", "4000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    with Notifier.from_env(unset_environment=True) as n:
        for key in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
            assert key not in os.environ
        assert n.watchdog_interval_s == pytest.approx(2.0)
        assert n.ready() is True
        assert receiver.recv() == "READY=1"


def test_concurrent_senders_each_datagram_intact(receiver: Receiver) -> None:
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name}) as n:

        def worker(k: int) -> None:
            for i in range(20):
                n.status(f"w{k} #{i}")

        threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
        got: list[str] = []
        for t in threads:
            t.start()
        for _ in range(80):
            got.append(receiver.recv())
        for t in threads:
            t.join(timeout=5)
        assert sorted(got) == sorted(f"STATUS=w{k} #{i}" for k in range(4) for i in range(20))


# --------------------------------------------------------------------------- #
# WatchdogGate


def test_gate_all_fresh_then_one_stalls() -> None:
    gate = WatchdogGate()
    now = 100.0
    gate.beat("setpoint_loop", now)
    gate.beat("planner", now)
    assert gate.components == ("planner", "setpoint_loop")
    assert gate.healthy(now + 0.5, max_age_s=1.0)
    # The setpoint loop keeps beating, the planner stalls.
    for step in range(1, 30):
        t = now + 0.1 * step
        gate.beat("setpoint_loop", t)
        assert gate.healthy(t, 1.0) == (t - now <= 1.0 + 1e-9), t
    assert gate.stale(now + 2.9, 1.0) == ["planner"]
    # Recovery: one beat makes it healthy again.
    gate.beat("planner", now + 3.0)
    assert gate.healthy(now + 3.0, 1.0)


def test_gate_boundary_and_registration_grace() -> None:
    gate = WatchdogGate()
    assert gate.healthy(0.0, 1.0)  # nothing registered
    gate.register("setpoint_loop")  # no grace: must beat before healthy
    assert not gate.healthy(0.0, 1.0)
    assert gate.stale(0.0, 1.0) == ["setpoint_loop"]
    gate.beat("setpoint_loop", 10.0)
    assert gate.healthy(11.0, 1.0)  # exactly max_age is still fresh
    assert not gate.healthy(11.001, 1.0)
    gate.register("planner", now_s=11.0)  # grace from registration
    gate.beat("setpoint_loop", 11.5)
    assert gate.healthy(11.5, 1.0)
    assert gate.stale(12.2, 1.0) == ["planner"]
    assert gate.stale(12.6, 1.0) == ["planner", "setpoint_loop"]
    gate.unregister("planner")
    gate.unregister("planner")
    gate.beat("setpoint_loop", 12.2)
    assert gate.healthy(12.2, 1.0)
    with pytest.raises(ValueError, match="max_age_s must be > 0"):
        gate.healthy(12.2, 0.0)


def test_gate_default_clock_is_monotonic() -> None:
    gate = WatchdogGate()
    gate.beat("setpoint_loop")
    assert gate.healthy(max_age_s=5.0)
    assert not gate.healthy(time.monotonic() + 10.0, max_age_s=5.0)


def test_gate_drives_watchdog_pings(receiver: Receiver) -> None:
    """The daemon's rule: ping only when healthy, so a stall stops the pings."""
    gate = WatchdogGate()
    sent = []
    with Notifier.from_env({"NOTIFY_SOCKET": receiver.env_name, "WATCHDOG_USEC": "2000000"}) as n:
        for step in range(10):
            t = float(step)
            if step < 5:
                gate.beat("setpoint_loop", t)
            if gate.healthy(t, max_age_s=n.watchdog_interval_s or 1.0):
                sent.append(n.watchdog())
        assert sent == [True] * 6  # beats at 0..4, still fresh at t=5 (age 1.0)
        for _ in sent:
            assert receiver.recv() == "WATCHDOG=1"
        assert receiver.nothing()
