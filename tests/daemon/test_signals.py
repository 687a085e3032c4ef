"""Signal handlers only queue; the daemon's loop dispatches them (tjd.daemon.signals)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration._support import free_port
from tjd.config.loader import Config
from tjd.daemon.service import STOP_SIGNALS, Daemon
from tjd.daemon.signals import SignalQueue, dispatch, signal_name


class Owner:
    """Records which ``handle_<name>`` ran, in order."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def handle_term(self) -> None:
        self.calls.append("term")

    def handle_hup(self) -> None:
        self.calls.append("hup")


def test_the_handler_only_queues_and_take_returns_in_arrival_order() -> None:
    q = SignalQueue()
    q.handler(signal.SIGHUP, None)
    q.handler(signal.SIGTERM, None)
    q.put(signal.SIGHUP)
    assert q.take(0.0) == [signal.SIGHUP, signal.SIGTERM, signal.SIGHUP]
    assert q.take(0.0) == []


def test_wakeup_ends_a_wait_without_a_signal() -> None:
    q = SignalQueue()
    q.wakeup()
    t0 = time.monotonic()
    assert q.take(30.0) == []  # the wake-up, not the timeout
    assert time.monotonic() - t0 < 10.0
    q.wakeup()
    assert q.wait_for(STOP_SIGNALS, 30.0) is None


def test_wait_for_returns_a_stop_signal_and_holds_the_others_for_take() -> None:
    q = SignalQueue()
    for s in (signal.SIGHUP, signal.SIGUSR1, signal.SIGTERM, signal.SIGHUP):
        q.put(s)
    assert q.wait_for(STOP_SIGNALS, 30.0) == signal.SIGTERM
    # held first, then what is still queued; no wait although the first came from the hold
    assert q.take(30.0) == [signal.SIGHUP, signal.SIGUSR1, signal.SIGHUP]
    assert q.wait_for(STOP_SIGNALS, 0.0) is None


def test_dispatch_calls_handle_name_in_order_and_skips_unhandled() -> None:
    owner = Owner()
    dispatch(owner, [signal.SIGHUP, signal.SIGUSR2, signal.SIGTERM])
    assert owner.calls == ["hup", "term"]
    assert signal_name(signal.SIGTERM) == "term" and signal_name(signal.SIGUSR1) == "usr1"


def test_a_real_signal_is_queued_by_the_installed_handler() -> None:
    q = SignalQueue()
    old = signal.getsignal(signal.SIGUSR2)
    try:
        q.install([signal.SIGUSR2])
        assert signal.getsignal(signal.SIGUSR2) == q.handler  # a bound method, no lambda
        os.kill(os.getpid(), signal.SIGUSR2)
        assert q.take(10.0) == [signal.SIGUSR2]
    finally:
        signal.signal(signal.SIGUSR2, old)


def test_every_signal_the_daemon_installs_has_its_handle_method(monkeypatch) -> None:
    monkeypatch.setenv("TJD_FAULT_STALL_S", "0.1")  # SIGUSR1 too
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    daemon = Daemon(Config())
    handled = daemon._handled_signals()
    assert set(handled) == {signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGUSR1}
    for s in handled:
        assert callable(getattr(daemon, f"handle_{signal_name(s)}")), s
    daemon.handle_usr1()
    assert daemon._stall_requested.is_set()
    daemon.signals.put(signal.SIGINT)
    assert daemon._stop_requested(30.0) and daemon._stop.is_set()


@pytest.mark.integration
def test_sigterm_stops_a_daemon_still_waiting_for_its_router(tmp_path: Path) -> None:
    # Nothing listens on the port (the daemon's own closed listener): the client waits.
    port = free_port()
    log = tmp_path / "daemon.log"
    cmd = [
        sys.executable,
        "-m",
        "tjd",
        "run",
        "--set",
        "zenoh.mode=client",
        "--set",
        f"zenoh.connect=[tcp/127.0.0.1:{port}]",
        "--set",
        "zenoh.listen=[]",
        "--set",
        "recording.enabled=false",
    ]
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "no Zenoh router reachable" not in log.read_text() and time.monotonic() < deadline:
            assert proc.poll() is None, log.read_text()
            time.sleep(0.1)
        assert "no Zenoh router reachable" in log.read_text()
        proc.send_signal(signal.SIGHUP)  # held while waiting: no reload, no READY
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    text = log.read_text()
    assert "stopped" in text and "configuration reloaded" not in text
