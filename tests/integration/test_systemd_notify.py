"""sd_notify end to end: a real daemon process and a datagram socket bound by the test.

READY once serving, STATUS, WATCHDOG at half of WATCHDOG_USEC, RELOADING
(+ MONOTONIC_USEC) then READY around SIGHUP, no WATCHDOG while the setpoint
loop is stalled (injected with TJD_FAULT_STALL_S + SIGUSR1), STOPPING on
SIGTERM.
"""

from __future__ import annotations

import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from tests.integration._support import DaemonProcess

pytestmark = pytest.mark.integration

WATCHDOG_USEC = 400_000  # pings expected every 0.2 s
STALL_S = 2.5


class Datagrams:
    """Messages received on the notify socket, each with its arrival time."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.05)
        self.items: list[tuple[float, str]] = []

    def pump(self, seconds: float, until=None) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.items.append((time.monotonic(), data.decode()))
            if until is not None and until():
                return

    def times(self, field: str, since: float = 0.0) -> list[float]:
        return [t for t, m in self.items if t >= since and field in m.split("\n")]

    def messages(self, since: float = 0.0) -> list[str]:
        return [m for t, m in self.items if t >= since]


def test_notify_protocol_watchdog_period_reload_stall_and_stop(tmp_path: Path) -> None:
    path = str(tmp_path / "notify.sock")
    dg = Datagrams(path)
    config = tmp_path / "config.yaml"
    config.write_text("planner:\n  weights: {time: 1.0, jerk: 0.05}\n")
    d = DaemonProcess(
        tmp_path,
        sets=["recording.enabled=false", "stream.max_late_fraction=1"],
        args=["--config", str(config)],
        env={
            "NOTIFY_SOCKET": path,
            "WATCHDOG_USEC": str(WATCHDOG_USEC),
            "TJD_FAULT_STALL_S": str(STALL_S),
        },
    )
    try:
        dg.pump(30, until=lambda: bool(dg.times("READY=1")))
        [ready_t] = dg.times("READY=1")
        assert any(line.startswith("STATUS=") for m in dg.messages() for line in m.split("\n"))

        # WATCHDOG=1 at half of WATCHDOG_USEC.
        dg.pump(2.5, until=lambda: len(dg.times("WATCHDOG=1", since=ready_t)) >= 8)
        pings = dg.times("WATCHDOG=1", since=ready_t)
        assert len(pings) >= 8, dg.messages()
        period = float(np.median(np.diff(pings)))
        assert 0.5 * WATCHDOG_USEC / 2e6 < period < 1.5 * WATCHDOG_USEC / 2e6, period

        # SIGHUP: RELOADING=1 with MONOTONIC_USEC, then READY=1 again.
        t_hup = time.monotonic()
        d.proc.send_signal(signal.SIGHUP)
        dg.pump(10, until=lambda: bool(dg.times("READY=1", since=t_hup)))
        reload_msgs = [m for m in dg.messages(since=t_hup) if "RELOADING=1" in m]
        assert reload_msgs and any(
            line.startswith("MONOTONIC_USEC=") for line in reload_msgs[0].split("\n")
        )
        assert dg.times("RELOADING=1", since=t_hup)[0] <= dg.times("READY=1", since=t_hup)[0]

        # A stalled setpoint loop must let the watchdog fire: pings stop.
        t_stall = time.monotonic()
        d.proc.send_signal(signal.SIGUSR1)

        def resumed_after_a_pause() -> bool:  # a later ping changes neither assert below
            pings = dg.times("WATCHDOG=1", since=t_stall)
            gaps = np.diff([t_stall, *pings])
            return bool(pings) and pings[-1] > t_stall + STALL_S and gaps.max() > 1.0

        dg.pump(STALL_S + 2.0, until=resumed_after_a_pause)
        pings = dg.times("WATCHDOG=1", since=t_stall)
        gaps = np.diff([t_stall, *pings, time.monotonic()])
        assert gaps.max() > 1.0, f"the watchdog kept being fed during a {STALL_S} s stall: {pings}"
        # ... and resume once the loop runs again.
        assert pings and pings[-1] > t_stall + STALL_S, "pings did not resume after the stall"

        t_term = time.monotonic()
        d.proc.send_signal(signal.SIGTERM)
        dg.pump(5, until=lambda: bool(dg.times("STOPPING=1", since=t_term)))
        assert dg.times("STOPPING=1", since=t_term)
    finally:
        assert d.terminate() == 0, d.log()
        dg.sock.close()
