"""The processes that measure a streaming daemon from outside (tools/bench_daemon.py).

- the independent subscriber: arrival lateness (arrival - ``stamp_ns``) and gaps in ``seq``;
- "ctl", a bare absolute-deadline loop (no Zenoh, no JSON) with the daemon's clock code and
  scheduling: the machine's own noise.

Each runs in a process of its own (``python tools/_stream_probes.py --subscriber ...`` or
``--control ...``, started by :class:`Probes`) and writes its samples as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import ROOT

from tjd.daemon.realtime import RealtimeMode, enter_realtime
from tjd.daemon.schedule import SystemClock, Ticker

__all__ = ["Probes", "control_main", "main", "subscriber_main"]


def _realtime_like_daemon(mode: str, priority: int, period_ns: int) -> str:
    """Give the calling process's main thread the scheduling the daemon's stream gets; returns
    its policy."""
    return enter_realtime(RealtimeMode(mode), priority, period_ns).policy.value


def subscriber_main(
    endpoint: str, prefix: str, out: str, duration: float, mode: str, rate_hz: float
) -> int:
    # Before zenoh.open: Zenoh's threads inherit the policy (a real-time controller's would).
    policy = _realtime_like_daemon(mode, 30, round(1e9 / rate_hz))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    seqs: list[int] = []
    lat: list[int] = []
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        now = time.time_ns()
        msg = json.loads(sample.payload.to_bytes())
        with lock:
            seqs.append(msg["seq"])
            lat.append(now - msg["stamp_ns"])

    sub = session.declare_subscriber(f"{prefix}/setpoint", on_sample)
    print("ready", flush=True)
    time.sleep(duration)
    sub.undeclare()
    session.close()
    with lock:
        steps = [b - a for a, b in pairwise(seqs)]
        gaps = sum(1 for s in steps if s != 1)
        missing = sum(s - 1 for s in steps if s > 1)
        result = {"n": len(seqs), "gaps": gaps, "missing": missing, "lat_ns": lat}
        Path(out).write_text(json.dumps({**result, "policy": policy}))
    return 0


def control_main(rate_hz: int, seconds: float, out: str, mode: str) -> int:
    """The machine's own noise: a bare absolute-deadline loop (no Zenoh, no JSON), the daemon's
    clock code and scheduling."""
    period = round(1e9 / rate_hz)
    policy = _realtime_like_daemon(mode, 40, period)
    # as the daemon's stream does
    clock = SystemClock(spin_ns=0 if policy == "SCHED_FIFO" else 50_000)
    ticker = Ticker(period, clock)
    lat = []
    for _ in range(int(seconds * rate_hz)):
        tick = ticker.wait_next()
        lat.append(clock.monotonic_ns() - tick.deadline_mono_ns)
    Path(out).write_text(json.dumps({"lat_ns": lat, "policy": policy}))
    return 0


class Probes:
    """The subscriber and ctl processes of one row, writing their JSON to ``tmp``."""

    def __init__(
        self, tmp: Path, tag: str, endpoint: str, rate_hz: int, seconds: float, realtime: str
    ) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.sub_out = tmp / f"sub-{tag}.json"
        sub_args = [endpoint, "tjd/arm", str(self.sub_out), str(seconds), realtime]
        self.sub = subprocess.Popen(
            [sys.executable, __file__, "--subscriber", *sub_args, str(rate_hz)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert self.sub.stdout is not None
        self.sub.stdout.readline()  # "ready"
        time.sleep(0.3)
        self.ctl_out = tmp / f"ctl-{tag}.json"
        ctl_args = [str(rate_hz), str(seconds - 0.5), str(self.ctl_out), realtime]
        self.ctl = subprocess.Popen(
            [sys.executable, __file__, "--control", *ctl_args], cwd=ROOT, env=env
        )


def add_probe_arguments(ap: argparse.ArgumentParser) -> None:
    """The hidden ``--subscriber`` and ``--control`` options that start a probe."""
    ap.add_argument(
        "--subscriber",
        nargs=6,
        metavar=("ENDPOINT", "PREFIX", "OUT", "SECONDS", "REALTIME", "RATE"),
        help=argparse.SUPPRESS,
    )
    ap.add_argument(
        "--control", nargs=4, metavar=("RATE", "SECONDS", "OUT", "REALTIME"), help=argparse.SUPPRESS
    )


def run_probe(args: argparse.Namespace) -> int | None:
    """Run the probe ``args`` ask for (its exit code), or None when they ask for none."""
    if args.control:
        r, sec, o, mode = args.control
        return control_main(int(r), float(sec), o, mode)
    if args.subscriber:
        e, p, o, sec, mode, rate = args.subscriber
        return subscriber_main(e, p, o, float(sec), mode, float(rate))
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(ap)
    rc = run_probe(ap.parse_args(argv))
    if rc is None:
        ap.error("one of --subscriber, --control is needed")
    return rc


if __name__ == "__main__":
    sys.exit(main())
