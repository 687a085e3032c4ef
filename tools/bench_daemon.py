#!/usr/bin/env python3
"""Benchmark a real `tjd run` daemon over loopback Zenoh, side by side in one run.

Measures, with the daemon and an independent subscriber process:

1. plan-query round trip for the paper's task (p50 / p99), sequential queries;
2. sustained plan queries per second (several queries in flight);
3. setpoint lateness at 500 Hz and 1 kHz while 20 plan queries/s are solved:
   as seen by the independent subscriber (arrival - stamp_ns: wake-up
   lateness + serialisation + transport) p50 / p99 / max, gaps in ``seq``,
   and the daemon's own accounting (Status: deadline_misses, max_lateness_us);
4. recording on vs off at 1 kHz with ``recording.setpoint_every=1``: daemon
   CPU (user+sys seconds per wall second from /proc/<pid>/stat, children
   excluded) while streaming.

Targets (issue 3): round trip p50 <= 5 ms; >= 200 plans/s; at 1 kHz p99
lateness <= 1 ms and zero gaps; recording every setpoint <= 5 % of a core.

    .venv/bin/python tools/bench_daemon.py [--quick] [--workers N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAPER_TASK = ROOT / "configs" / "paper-3dof.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    vs = sorted(values)
    i = min(len(vs) - 1, max(0, int(round(q / 100.0 * (len(vs) - 1)))))
    return vs[i]


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` in [s] (threads included, children not)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


# --------------------------------------------------------------------------- #
# the independent subscriber process


def subscriber_main(endpoint: str, prefix: str, out: str, duration: float) -> int:
    import zenoh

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
        gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
        missing = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]) if b > a + 1)
        # Drop the first 0.2 s: the subscription warming up.
        Path(out).write_text(json.dumps({"n": len(seqs), "gaps": gaps, "missing": missing, "lat_ns": lat}))
    return 0


def control_main(rate_hz: int, seconds: float, out: str) -> int:
    """The machine's own noise: a bare absolute-deadline loop (no Zenoh, no JSON), same clock code."""
    from tjd.daemon.schedule import SystemClock, Ticker

    clock = SystemClock()
    period = int(round(1e9 / rate_hz))
    ticker = Ticker(period, clock)
    lat = []
    for _ in range(int(seconds * rate_hz)):
        tick = ticker.wait_next()
        lat.append(clock.monotonic_ns() - tick.deadline_mono_ns)
    Path(out).write_text(json.dumps(lat))
    return 0


# --------------------------------------------------------------------------- #


class Daemon:
    def __init__(self, tmp: Path, rate_hz: int, *, recording: bool, workers: int) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log = open(tmp / f"daemon-{self.port}.log", "wb")
        cmd = [sys.executable, "-m", "tjd", "run", "--set", f"zenoh.listen=[{self.endpoint}]",
               "--set", f"stream.rate_hz={rate_hz}", "--set", f"recording.enabled={'true' if recording else 'false'}",
               "--set", f"recording.dir={tmp / 'rec'}", "--set", "recording.setpoint_every=1",
               "--set", f"planner.workers={workers}", "--set", "stream.queue_max=64", "--set", "log.level=warning"]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env.pop("NOTIFY_SOCKET", None)
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    break
            except OSError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise RuntimeError("daemon did not start")
                time.sleep(0.05)
        from tjd.client import Client

        self.client = Client(self.endpoint)
        if not self.client.wait_alive(30):
            raise RuntimeError("daemon not alive")
        while True:
            try:
                self.client.plan(b"x", timeout_s=1)
                break
            except Exception:
                time.sleep(0.05)

    def close(self) -> None:
        self.client.close()
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()

    def status(self) -> dict[str, Any]:
        with self.client.subscribe_status() as st:
            return st.get(3)

    def hold(self) -> None:
        """Give the daemon a position so it streams hold setpoints."""
        task = {"id": "bench-home", "joints": ["j1", "j2", "j3"], "waypoints": [[120, -10, 0], [120.5, -10, 0]],
                "limits": {"velocity": [100, 95, 100], "acceleration": [70, 75, 75], "jerk": [400, 400, 400]},
                "budget_ms": 200}
        sol = self.client.execute(task, timeout_s=30)
        if sol["status"] not in ("optimal", "feasible"):
            raise RuntimeError(f"cannot start streaming: {sol}")


def load_paper_task() -> dict[str, Any]:
    import yaml

    return yaml.safe_load(PAPER_TASK.read_text())


def bench_round_trip(d: Daemon, task: dict[str, Any], n: int) -> dict[str, float]:
    payload = json.dumps(task)
    times = []
    solve = []
    for _ in range(n):
        t0 = time.perf_counter()
        sol = d.client.plan(payload, timeout_s=30)
        times.append((time.perf_counter() - t0) * 1e3)
        solve.append(sol.get("solve_ms") or 0.0)
    return {"p50_ms": pct(times, 50), "p99_ms": pct(times, 99), "solve_p50_ms": pct(solve, 50), "status": sol["status"]}


def bench_throughput(d: Daemon, task: dict[str, Any], seconds: float, in_flight: int) -> dict[str, float]:
    payload = json.dumps(task)
    done = [0]
    errors = [0]
    stop = time.monotonic() + seconds
    lock = threading.Lock()

    def worker() -> None:
        while time.monotonic() < stop:
            try:
                sol = d.client.plan(payload, timeout_s=30)
                ok = sol["status"] in ("optimal", "feasible")
            except Exception:
                ok = False
            with lock:
                if ok:
                    done[0] += 1
                else:
                    errors[0] += 1

    t0 = time.monotonic()
    threads = [threading.Thread(target=worker) for _ in range(in_flight)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.monotonic() - t0
    return {"plans_per_s": done[0] / wall, "errors": errors[0], "in_flight": in_flight}


def query_load(d: Daemon, task: dict[str, Any], rate: float, stop: threading.Event, counter: list[int]) -> None:
    payload = json.dumps(task)
    period = 1.0 / rate
    nxt = time.monotonic()
    pending: list[threading.Thread] = []

    def one() -> None:
        try:
            d.client.plan(payload, timeout_s=30)
            counter[0] += 1
        except Exception:
            pass

    while not stop.is_set():
        th = threading.Thread(target=one, daemon=True)
        th.start()
        pending.append(th)
        nxt += period
        stop.wait(max(0.0, nxt - time.monotonic()))
    for th in pending:
        th.join(timeout=30)


def bench_stream(tmp: Path, rate_hz: int, seconds: float, *, recording: bool, qps: float, workers: int,
                 task: dict[str, Any]) -> dict[str, Any]:
    d = Daemon(tmp, rate_hz, recording=recording, workers=workers)
    try:
        d.hold()
        time.sleep(0.5)
        out = tmp / f"sub-{rate_hz}-{int(recording)}.json"
        sub = subprocess.Popen([sys.executable, __file__, "--subscriber", d.endpoint, "tjd/arm", str(out), str(seconds)],
                               cwd=ROOT, stdout=subprocess.PIPE, text=True)
        assert sub.stdout is not None
        sub.stdout.readline()  # "ready"
        time.sleep(0.3)
        ctl_out = tmp / f"ctl-{rate_hz}-{int(recording)}.json"
        ctl = subprocess.Popen([sys.executable, __file__, "--control", str(rate_hz), str(seconds - 0.5), str(ctl_out)],
                               cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        before = d.status()
        stop = threading.Event()
        counter = [0]
        loader = threading.Thread(target=query_load, args=(d, task, qps, stop, counter)) if qps > 0 else None
        cpu0, wall0 = cpu_seconds(d.proc.pid), time.monotonic()
        if loader:
            loader.start()
        sub.wait(seconds + 30)
        cpu1, wall1 = cpu_seconds(d.proc.pid), time.monotonic()
        ctl.wait(30)
        ctl_us = [x / 1e3 for x in json.loads(ctl_out.read_text())]
        stop.set()
        if loader:
            loader.join()
        after = d.status()
        data = json.loads(out.read_text())
        lat_us = [x / 1e3 for x in data["lat_ns"][int(0.2 * rate_hz):]]
        return {
            "rate_hz": rate_hz, "recording": recording, "queries_per_s": counter[0] / max(1e-9, wall1 - wall0),
            "samples": data["n"], "gaps": data["gaps"], "missing": data["missing"],
            "sub_p50_us": pct(lat_us, 50), "sub_p99_us": pct(lat_us, 99), "sub_max_us": max(lat_us) if lat_us else float("nan"),
            "daemon_misses": after["deadline_misses"] - before["deadline_misses"],
            "daemon_max_lateness_us": after["max_lateness_us"],
            "cpu_core_fraction": (cpu1 - cpu0) / (wall1 - wall0),
            "recording_dropped": after.get("recording_dropped"),
            "control_p50_us": pct(ctl_us, 50), "control_p99_us": pct(ctl_us, 99), "control_max_us": max(ctl_us),
        }
    finally:
        d.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument("--workers", type=int, default=1, help="planner.workers for the daemon (default 1)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per streaming measurement")
    ap.add_argument("--in-flight", type=int, default=8, help="concurrent plan queries for the throughput run")
    ap.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    ap.add_argument("--subscriber", nargs=4, metavar=("ENDPOINT", "PREFIX", "OUT", "SECONDS"), help=argparse.SUPPRESS)
    ap.add_argument("--control", nargs=3, metavar=("RATE", "SECONDS", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.control:
        r, sec, o = args.control
        return control_main(int(r), float(sec), o)
    if args.subscriber:
        e, p, o, s = args.subscriber
        return subscriber_main(e, p, o, float(s))
    seconds = 3.0 if args.quick else args.seconds
    task = load_paper_task()
    results: dict[str, Any] = {"cpus": os.cpu_count(), "workers": args.workers, "load_avg_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="tjd-bench-") as tmpdir:
        tmp = Path(tmpdir)
        d = Daemon(tmp, 500, recording=False, workers=args.workers)
        try:
            d.client.plan(task, timeout_s=30)  # warm-up
            results["round_trip"] = bench_round_trip(d, task, 20 if args.quick else 100)
            results["throughput"] = bench_throughput(d, task, 2.0 if args.quick else 5.0, args.in_flight)
        finally:
            d.close()
        streams = []
        for rate in (500, 1000):
            streams.append(bench_stream(tmp, rate, seconds, recording=False, qps=20, workers=args.workers, task=task))
        rec_off = bench_stream(tmp, 1000, seconds, recording=False, qps=0, workers=args.workers, task=task)
        rec_on = bench_stream(tmp, 1000, seconds, recording=True, qps=0, workers=args.workers, task=task)
        results["streams"] = streams
        results["recording"] = {"off": rec_off, "on": rec_on,
                                "cost_core_fraction": rec_on["cpu_core_fraction"] - rec_off["cpu_core_fraction"]}
    results["load_avg_end"] = os.getloadavg()

    rt, tp = results["round_trip"], results["throughput"]
    print(f"machine: {results['cpus']} CPUs, load average {results['load_avg_start'][0]:.2f} -> {results['load_avg_end'][0]:.2f}; planner workers {args.workers}")
    print(f"plan round trip (paper task, {rt['status']}): p50 {rt['p50_ms']:.2f} ms, p99 {rt['p99_ms']:.2f} ms "
          f"(planner solve_ms p50 {rt['solve_p50_ms']:.2f})   target p50 <= 5 ms")
    print(f"sustained plan queries: {tp['plans_per_s']:.1f} /s with {tp['in_flight']} in flight ({tp['errors']} errors)   target >= 200 /s")
    print("setpoints while ~20 plan queries/s are solved (independent subscriber: arrival - stamp):")
    head = (f"  {'rate':>6} {'rec':>4} {'q/s':>5} {'samples':>8} {'gaps':>5} {'p50 us':>8} {'p99 us':>8} {'max us':>9} "
            f"{'misses':>7} {'dmn max us':>10} | {'ctl p50':>7} {'ctl p99':>8} {'ctl max':>8}")

    def row(s: dict[str, Any]) -> str:
        return (f"  {s['rate_hz']:>6} {'on' if s['recording'] else 'off':>4} {s['queries_per_s']:>5.1f} {s['samples']:>8} {s['gaps']:>5} "
                f"{s['sub_p50_us']:>8.0f} {s['sub_p99_us']:>8.0f} {s['sub_max_us']:>9.0f} {s['daemon_misses']:>7} "
                f"{s['daemon_max_lateness_us']:>10.0f} | {s['control_p50_us']:>7.0f} {s['control_p99_us']:>8.0f} {s['control_max_us']:>8.0f}")

    print(head)
    for s in streams:
        print(row(s))
    print("   target at 1 kHz: p99 <= 1000 us, zero gaps. ctl = a bare deadline loop in its own process at the same")
    print("   time (no Zenoh, no JSON): the machine's own scheduling noise.")
    print("setpoints without plan load, recording off / on (1 kHz, setpoint_every=1):")
    print(head)
    print(row(results["recording"]["off"]))
    print(row(results["recording"]["on"]))
    r = results["recording"]
    print(f"recording at 1 kHz, every setpoint: daemon CPU {r['off']['cpu_core_fraction'] * 100:.1f} % of a core off, "
          f"{r['on']['cpu_core_fraction'] * 100:.1f} % on -> cost {r['cost_core_fraction'] * 100:.1f} % "
          f"(dropped {r['on']['recording_dropped']}, gaps {r['on']['gaps']})   target <= 5 %")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
