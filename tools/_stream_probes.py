"""The processes that measure a streaming daemon from outside (tools/bench_daemon.py).

- two independent subscribers, one SCHED_FIFO (priority 30, as a real-time controller would
  run; SCHED_OTHER when the OS refuses, and it says so) and one SCHED_OTHER: arrival lateness
  (arrival - ``stamp_ns``) and gaps in ``seq``; each reports the policy it really ran with.
  ``tuned`` (as a low-latency controller subscribes): the callback runs in the Zenoh thread that
  received the sample (``Callback(indirect=False)``; zenoh-python's default hands each sample
  to a Python thread of its own, one more thread wake-up) and Zenoh's receive tasks run where
  its reactor is (``ZENOH_RUNTIME``, :data:`tjd.daemon.transport.SHARED_RUNTIME`); untuned:
  Zenoh's and zenoh-python's defaults;
- "ctl", a bare absolute-deadline loop (no Zenoh, no JSON) with the daemon's clock code and
  scheduling: the machine's own noise;
- "floor" (:func:`floor_main`), instead of a daemon: a bare Zenoh publisher that puts a
  setpoint-sized JSON at each deadline, scheduled as the daemon's publisher process (SCHED_FIFO
  and its spin, or SCHED_OTHER), with ``zenoh.runtime: shared`` when tuned: what Zenoh and
  Python cost on this machine without tjd.

Each runs in a process of its own (``python tools/_stream_probes.py --subscriber ...``,
``--control ...`` or ``--floor ...``, started by :class:`Probes` and :class:`Floor`) and writes
its samples as JSON.
"""

from __future__ import annotations

import argparse
import gc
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

from tjd.daemon.publisher import spin_ns_for
from tjd.daemon.realtime import RealtimeMode, SchedPolicy, enter_realtime, hold_cpu_latency
from tjd.daemon.schedule import SystemClock, Ticker
from tjd.daemon.transport import SHARED_RUNTIME, ZENOH_RUNTIME_ENV

__all__ = [
    "Floor",
    "Probes",
    "control_main",
    "floor_main",
    "main",
    "probe_env",
    "subscriber_main",
]

#: SCHED_FIFO priority of the real-time subscriber (below the daemon's 40 and its Zenoh's 39).
SUBSCRIBER_PRIORITY = 30


def _realtime_like_daemon(mode: str, priority: int, period_ns: int) -> str:
    """Give the calling process's main thread the scheduling the daemon's stream gets; returns
    its policy."""
    return enter_realtime(RealtimeMode(mode), priority, period_ns).policy.value


def probe_env(tuned: bool) -> dict[str, str]:
    """The environment of a probe process: ``ZENOH_RUNTIME`` shared when ``tuned``, else unset."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop(ZENOH_RUNTIME_ENV, None)
    if tuned:
        env[ZENOH_RUNTIME_ENV] = SHARED_RUNTIME
    return env


def subscriber_main(
    endpoint: str, prefix: str, out: str, duration: float, mode: str, rate_hz: float, tuned: bool
) -> int:
    """``mode`` auto: SCHED_FIFO when allowed (a real-time controller); off: SCHED_OTHER.
    ``tuned``: the callback runs in Zenoh's receiving thread (see the module doc)."""
    # Before zenoh.open: Zenoh's threads inherit the policy (a real-time controller's would).
    policy = _realtime_like_daemon(mode, SUBSCRIBER_PRIORITY, round(1e9 / rate_hz))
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

    handler = zenoh.handlers.Callback(on_sample, indirect=False) if tuned else on_sample
    sub = session.declare_subscriber(f"{prefix}/setpoint", handler)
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


def floor_main(
    endpoint: str, prefix: str, rate_hz: int, seconds: float, mode: str, cpu_latency: str
) -> int:
    """A bare Zenoh peer listening on ``endpoint`` that puts a 3-joint setpoint at each deadline,
    scheduled as the daemon's publisher process (no tjd): Zenoh's and Python's own cost.
    ``cpu_latency``: "none", or [us] to hold as the daemon's ``stream.cpu_latency_us`` does."""
    if cpu_latency != "none":
        _fd, what = hold_cpu_latency(int(cpu_latency))  # an fd: held until the process exits
        print(what, file=sys.stderr)
    period = round(1e9 / rate_hz)
    policy = _realtime_like_daemon(mode, 40, period)
    conf = zenoh.Config()
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    pub = session.declare_publisher(
        f"{prefix}/setpoint",
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )
    gc.freeze()
    gc.disable()
    clock = SystemClock(spin_ns=spin_ns_for(period, policy == SchedPolicy.FIFO.value))
    ticker = Ticker(period, clock)
    print("ready", flush=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        tick = ticker.wait_next()
        msg = {"seq": tick.k, "stamp_ns": tick.stamp_ns, "task_id": None, "t": None}
        msg.update(joints=["j1", "j2", "j3"], position=[120.5, -10.0, 0.0])
        msg.update(velocity=[0.0] * 3, acceleration=[0.0] * 3)
        pub.put(json.dumps(msg))
    session.close()
    return 0


class Floor:
    """A :func:`floor_main` process standing in for the daemon (a context manager)."""

    def __init__(
        self,
        endpoint: str,
        rate_hz: int,
        seconds: float,
        realtime: str,
        tuned: bool,
        cpu_latency_us: int | None = None,
    ) -> None:
        self.endpoint = endpoint
        cpu = "none" if cpu_latency_us is None else str(cpu_latency_us)
        args = [endpoint, "tjd/arm", str(rate_hz), str(seconds), realtime, cpu]
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--floor", *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
            env=probe_env(tuned),
        )
        assert self.proc.stdout is not None
        self.proc.stdout.readline()  # "ready"

    def __enter__(self) -> Floor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.kill()
        self.proc.wait()


class Probes:
    """The two subscribers (``auto``: SCHED_FIFO when allowed; ``off``; both ``tuned`` or not)
    and ctl of one row, writing their JSON to ``tmp``: ``sub_out[policy]``, ``ctl_out``."""

    def __init__(
        self,
        tmp: Path,
        tag: str,
        endpoint: str,
        rate_hz: int,
        seconds: float,
        realtime: str,
        tuned: bool = True,
    ) -> None:
        env = probe_env(tuned)
        self.sub_out: dict[str, Path] = {}
        self.subs: list[subprocess.Popen] = []
        for sub_mode in ("auto", "off"):
            out = self.sub_out[sub_mode] = tmp / f"sub-{sub_mode}-{tag}.json"
            sub_args = [endpoint, "tjd/arm", str(out), str(seconds), sub_mode, str(rate_hz)]
            sub = subprocess.Popen(
                [sys.executable, __file__, "--subscriber", *sub_args, str(int(tuned))],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                text=True,
                env=env,
            )
            assert sub.stdout is not None
            sub.stdout.readline()  # "ready"
            self.subs.append(sub)
        time.sleep(0.3)
        self.ctl_out = tmp / f"ctl-{tag}.json"
        ctl_args = [str(rate_hz), str(seconds - 0.5), str(self.ctl_out), realtime]
        self.ctl = subprocess.Popen(
            [sys.executable, __file__, "--control", *ctl_args], cwd=ROOT, env=env
        )

    def wait_subscribers(self, timeout_s: float) -> None:
        for sub in self.subs:
            sub.wait(timeout_s)


def add_probe_arguments(ap: argparse.ArgumentParser) -> None:
    """The hidden ``--subscriber`` and ``--control`` options that start a probe."""
    ap.add_argument(
        "--subscriber",
        nargs=7,
        metavar=("ENDPOINT", "PREFIX", "OUT", "SECONDS", "REALTIME", "RATE", "TUNED"),
        help=argparse.SUPPRESS,
    )
    ap.add_argument(
        "--control", nargs=4, metavar=("RATE", "SECONDS", "OUT", "REALTIME"), help=argparse.SUPPRESS
    )
    ap.add_argument(
        "--floor",
        nargs=6,
        metavar=("ENDPOINT", "PREFIX", "RATE", "SECONDS", "REALTIME", "CPU_LATENCY"),
        help=argparse.SUPPRESS,
    )


def run_probe(args: argparse.Namespace) -> int | None:
    """Run the probe ``args`` ask for (its exit code), or None when they ask for none."""
    if args.control:
        r, sec, o, mode = args.control
        return control_main(int(r), float(sec), o, mode)
    if args.floor:
        e, p, r, sec, mode, cpu = args.floor
        return floor_main(e, p, int(r), float(sec), mode, cpu)
    if args.subscriber:
        e, p, o, sec, mode, rate, tuned = args.subscriber
        return subscriber_main(e, p, o, float(sec), mode, float(rate), tuned == "1")
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_probe_arguments(ap)
    rc = run_probe(ap.parse_args(argv))
    if rc is None:
        ap.error("one of --subscriber, --control, --floor is needed")
    return rc


if __name__ == "__main__":
    sys.exit(main())
