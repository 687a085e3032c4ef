"""A subscriber that never reads must not stall the setpoint stream (issue 14, item 1).

A separate process subscribes to ``tjd/**`` through a ``FifoChannel(1)`` it
never drains, so its Zenoh link backs up into the daemon. Setpoints go out
with congestion control DROP: an independent subscriber still receives every
setpoint (contiguous seq, exactly periodic stamps) on time, the systemd
watchdog keeps being pinged, Status names the congested link and counts the
setpoints published meanwhile, and the log says what happened.

Sizes are chosen so that the stuck link fills within seconds: 16 joints at
1 kHz is ~1.2 MB/s of setpoints. The only timing bound is one no stall could
meet: before the fix Zenoh blocked the loop for 5 s (``wait_before_close``).
"""

from __future__ import annotations

import itertools
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.integration._support import ROOT
from tjd import schemas

from .conftest import fresh_status

pytestmark = pytest.mark.integration

RATE_HZ = 1000
N_JOINTS = 16
# the shipped unit's WatchdogSec=5s: pings every 2.5 s, a restart after 5 s without one
WATCHDOG_USEC = 5_000_000
COLLECT_S = 8.0
#: No setpoint may arrive later than this after its stamp [s]: a BLOCK stall lasts 5 s.
MAX_ARRIVAL_LATENESS_S = 1.0

SLOW_SUBSCRIBER = """
import json, sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
# Capacity 1, never drained: Zenoh's receive thread blocks on the second sample.
sub = session.declare_subscriber("tjd/**", zenoh.handlers.FifoChannel(1))
print("ready", flush=True)
time.sleep(600)
"""


class Datagrams:
    """sd_notify datagrams received on a socket bound by the test, with arrival times (monotonic
    [s])."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.05)
        self.items: list[tuple[float, str]] = []

    def pump(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.items.append((time.monotonic(), data.decode()))

    def times(self, field: str, since: float = 0.0) -> list[float]:
        return [t for t, m in self.items if t >= since and field in m.split("\n")]


def many_joint_task(task_id: str) -> dict[str, Any]:
    """N_JOINTS joints, a few seconds of motion (low velocity limits)."""
    n = N_JOINTS
    return {
        "id": task_id,
        "joints": [f"joint_{i:02d}" for i in range(n)],
        "waypoints": [[0.0] * n, [20.0 + i for i in range(n)], [0.0] * n],
        "limits": {"velocity": [20.0] * n, "acceleration": [100.0] * n, "jerk": [1000.0] * n},
        "budget_ms": 2000,
    }


class ArrivalSubscriber:
    """An independent subscriber (own session) noting (arrival CLOCK_REALTIME ns, seq, stamp_ns)."""

    def __init__(self, endpoint: str, key: str) -> None:
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self._raw: list[tuple[int, bytes]] = []
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(key, self._on)

    def _on(self, sample: Any) -> None:
        # As little work as possible in Zenoh's thread (decoded in take()): on a
        # starved core a slow callback backs this subscriber's own link up, and
        # DROP would then cost it samples that the stuck subscriber did not.
        raw = (time.time_ns(), sample.payload.to_bytes())
        with self._lock:
            self._raw.append(raw)

    def take(self) -> list[tuple[int, int, int]]:
        with self._lock:
            raw, self._raw = self._raw, []
        return [(now, (m := json.loads(data))["seq"], m["stamp_ns"]) for now, data in raw]

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def test_never_reading_subscriber_does_not_stall_the_stream(daemon_factory, tmp_path: Path) -> None:
    sock = str(tmp_path / "notify.sock")
    dg = Datagrams(sock)
    d, client = daemon_factory(
        # joints x rate within what the stream carries (16000 joint samples/s);
        # max_late_fraction 1: the watchdog judges the loop's beat here, not a
        # loaded machine's lateness (tests/faults/test_admission.py covers that).
        sets=[
            f"stream.rate_hz={RATE_HZ}",
            f"planner.max_joints={N_JOINTS}",
            "stream.max_late_fraction=1",
            "recording.enabled=false",
        ],
        env={"NOTIFY_SOCKET": sock, "WATCHDOG_USEC": str(WATCHDOG_USEC)},
    )
    period_ns = 1_000_000_000 // RATE_HZ
    sol = client.execute(many_joint_task("slow-sub-move"), timeout_s=30)
    assert sol["status"] in ("optimal", "feasible"), sol
    assert sol["duration"] > 2.0, sol["duration"]
    arrivals = ArrivalSubscriber(d.endpoint, f"tjd/{d.robot}/setpoint")
    slow = subprocess.Popen(
        [sys.executable, "-c", SLOW_SUBSCRIBER, d.endpoint],
        cwd=str(ROOT),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert slow.stdout is not None and slow.stdout.readline().strip() == "ready"
        arrivals.take()  # from here on the slow subscriber is attached
        t0 = time.monotonic()
        dg.pump(COLLECT_S)  # the watchdog pings meanwhile
        items = arrivals.take()
        pings = dg.times("WATCHDOG=1", since=t0)
        st = fresh_status(
            client, time.time_ns(), timeout_s=10, until=lambda s: bool(s.get("congested_links"))
        )
    finally:
        slow.kill()
        slow.wait(10)
        arrivals.close()

    # The stream went on, complete and on time, for the independent subscriber.
    assert len(items) >= 0.9 * COLLECT_S * RATE_HZ, len(items)
    seqs = [s for _, s, _ in items]
    gaps = [(a, b) for a, b in itertools.pairwise(seqs) if b != a + 1]
    assert not gaps, f"seq gaps at the independent subscriber: {gaps[:5]}"
    stamps = [st_ns for _, _, st_ns in items]
    assert all(b - a == period_ns for a, b in itertools.pairwise(stamps))
    worst_s = max(arr - stamp for arr, _, stamp in items) / 1e9
    assert worst_s < MAX_ARRIVAL_LATENESS_S, f"a setpoint arrived {worst_s:.3f} s after its stamp"

    # The watchdog was pinged throughout: never the 2 s without one that gets the unit restarted.
    edges = [t0, *pings, t0 + COLLECT_S]
    worst_ping_gap = max(b - a for a, b in itertools.pairwise(edges))
    assert worst_ping_gap < WATCHDOG_USEC / 1e6, (
        f"{worst_ping_gap:.2f} s without WATCHDOG=1 ({len(pings)} pings)"
    )

    print(
        f"slow subscriber: {len(items)} setpoints, no gap, "
        f"worst arrival {1e3 * worst_s:.1f} ms after stamp, "
        f"{len(pings)} pings, longest without one {worst_ping_gap:.2f} s"
    )

    # The daemon saw it: the link is named in Status and the log, setpoints counted.
    assert st.get("congested_links"), st
    schemas.validate("status", st)
    assert st["setpoints_congested"] > 0, st
    assert st["max_lateness_us"] < MAX_ARRIVAL_LATENESS_S * 1e6, st
    log_text = d.log()
    assert "congested" in log_text and st["congested_links"][0] in log_text, log_text[-2000:]
