#!/usr/bin/env python3
"""Benchmark a real `tjd run` daemon's setpoint stream over loopback Zenoh, side by side in one run.

For each scenario, each ``stream.realtime`` mode (auto, off) and each
``stream.publisher`` (process: the dedicated publisher process; thread: the
daemon's own thread) a fresh daemon streams while, at the same time and in processes of their own:

- an independent subscriber measures arrival lateness (arrival - stamp_ns:
  wake-up + serialisation + transport) and gaps in ``seq``; in ``auto`` it
  runs SCHED_FIFO like a real-time controller would (when allowed);
- "ctl", a bare absolute-deadline loop (no Zenoh, no JSON) with the same
  scheduling as the daemon's stream: the machine's own noise.

Scenarios: 1 kHz without plan load (recording off, then on: the recording
cost in CPU), 1 kHz with 20 plan queries/s of the paper task and every
setpoint recorded, 2 kHz without load and with it. Printed per row: p50 /
p99 / max subscriber lateness, daemon-counted misses (> half a period
late), gaps, the daemon's own p99 (Status), ctl p99, daemon CPU.

Targets (issue 11): 1 kHz no load p99 <= 300 us, misses <= 0.01 %; 1 kHz
with load p99 <= 500 us, misses <= 0.1 %, zero gaps; 2 kHz the same miss
rates; recording every setpoint <= 3 % of a core; realtime off: the
daemon's p99 within 2x the bare loop's.

    .venv/bin/python tools/bench_daemon.py [--seconds 8] [--realtime auto off] [--publisher process thread] [--planning] [--json OUT]

``--planning`` adds the plan round trip and throughput measurements.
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
from typing import Any, NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tjd.core.task import MAX_JOINT_SAMPLES_PER_S  # noqa: E402 - after the path set-up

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
# helper processes: the independent subscriber and the bare loop


def _realtime_like_daemon(mode: str, priority: int, period_ns: int) -> str:
    """Give the calling process's main thread the scheduling the daemon's stream gets; returns its policy."""
    from tjd.daemon.realtime import RealtimeMode, enter_realtime

    return enter_realtime(RealtimeMode(mode), priority, period_ns).policy.value


def subscriber_main(
    endpoint: str, prefix: str, out: str, duration: float, mode: str, rate_hz: float
) -> int:
    import zenoh

    # Before zenoh.open: Zenoh's threads inherit the policy (a real-time controller's would).
    policy = _realtime_like_daemon(mode, 30, int(round(1e9 / rate_hz)))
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
        Path(out).write_text(
            json.dumps(
                {"n": len(seqs), "gaps": gaps, "missing": missing, "lat_ns": lat, "policy": policy}
            )
        )
    return 0


def control_main(rate_hz: int, seconds: float, out: str, mode: str) -> int:
    """The machine's own noise: a bare absolute-deadline loop (no Zenoh, no JSON), the daemon's clock code and scheduling."""
    from tjd.daemon.schedule import SystemClock, Ticker

    period = int(round(1e9 / rate_hz))
    policy = _realtime_like_daemon(mode, 40, period)
    clock = SystemClock(
        spin_ns=0 if policy == "SCHED_FIFO" else 50_000
    )  # as the daemon's stream does
    ticker = Ticker(period, clock)
    lat = []
    for _ in range(int(seconds * rate_hz)):
        tick = ticker.wait_next()
        lat.append(clock.monotonic_ns() - tick.deadline_mono_ns)
    Path(out).write_text(json.dumps({"lat_ns": lat, "policy": policy}))
    return 0


# --------------------------------------------------------------------------- #


class Daemon:
    def __init__(
        self,
        tmp: Path,
        rate_hz: int,
        *,
        recording: bool,
        workers: int,
        realtime: str = "auto",
        publisher: str = "process",
    ) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log_path = tmp / f"daemon-{self.port}.log"
        self.log = open(self.log_path, "wb")
        cmd = [
            sys.executable,
            "-m",
            "tjd",
            "run",
            "--set",
            f"zenoh.listen=[{self.endpoint}]",
            "--set",
            f"stream.rate_hz={rate_hz}",
            "--set",
            f"planner.max_joints={MAX_JOINT_SAMPLES_PER_S // rate_hz}",
            "--set",
            f"recording.enabled={'true' if recording else 'false'}",
            "--set",
            f"recording.dir={tmp / 'rec'}",
            "--set",
            "recording.setpoint_every=1",
            "--set",
            f"planner.workers={workers}",
            "--set",
            "stream.queue_max=64",
            "--set",
            "log.level=warning",
            "--set",
            f"stream.realtime={realtime}",
            "--set",
            f"stream.publisher={publisher}",
        ]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env.pop("NOTIFY_SOCKET", None)
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=self.log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    break
            except OSError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise RuntimeError(f"daemon did not start: {self.log_path.read_text()[-2000:]}")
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
        task = {
            "id": "bench-home",
            "joints": ["j1", "j2", "j3"],
            "waypoints": [[120, -10, 0], [120.5, -10, 0]],
            "limits": {
                "velocity": [100, 95, 100],
                "acceleration": [70, 75, 75],
                "jerk": [400, 400, 400],
            },
            "budget_ms": 200,
        }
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
    return {
        "p50_ms": pct(times, 50),
        "p99_ms": pct(times, 99),
        "solve_p50_ms": pct(solve, 50),
        "status": sol["status"],
    }


def bench_throughput(
    d: Daemon, task: dict[str, Any], seconds: float, in_flight: int
) -> dict[str, float]:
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


def query_load(
    d: Daemon, task: dict[str, Any], rate: float, stop: threading.Event, counter: list[int]
) -> None:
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


class Scenario(NamedTuple):
    """One streaming measurement: rate [Hz], plan queries per second, recording every setpoint or not."""

    name: str
    rate_hz: int
    qps: float
    recording: bool


SCENARIOS = (
    Scenario("1 kHz, no load", 1000, 0, False),
    Scenario("1 kHz, no load, recording", 1000, 0, True),
    Scenario("1 kHz, 20 plans/s, recording", 1000, 20, True),
    Scenario("2 kHz, no load", 2000, 0, False),
    Scenario("2 kHz, 20 plans/s, recording", 2000, 20, True),
)


def bench_stream(
    tmp: Path,
    sc: Scenario,
    seconds: float,
    *,
    realtime: str,
    publisher: str,
    workers: int,
    task: dict[str, Any],
) -> dict[str, Any]:
    d = Daemon(
        tmp,
        sc.rate_hz,
        recording=sc.recording,
        workers=workers,
        realtime=realtime,
        publisher=publisher,
    )
    tag = f"{sc.rate_hz}-{int(sc.recording)}-{int(sc.qps)}-{realtime}-{publisher}"
    try:
        d.hold()
        time.sleep(0.5)
        out = tmp / f"sub-{tag}.json"
        sub = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--subscriber",
                d.endpoint,
                "tjd/arm",
                str(out),
                str(seconds),
                realtime,
                str(sc.rate_hz),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        assert sub.stdout is not None
        sub.stdout.readline()  # "ready"
        time.sleep(0.3)
        ctl_out = tmp / f"ctl-{tag}.json"
        ctl = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--control",
                str(sc.rate_hz),
                str(seconds - 0.5),
                str(ctl_out),
                realtime,
            ],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        before = d.status()
        stop = threading.Event()
        counter = [0]
        loader = (
            threading.Thread(target=query_load, args=(d, task, sc.qps, stop, counter))
            if sc.qps > 0
            else None
        )
        cpu0, wall0 = cpu_seconds(d.proc.pid), time.monotonic()
        if loader:
            loader.start()
        sub.wait(seconds + 30)
        cpu1, wall1 = cpu_seconds(d.proc.pid), time.monotonic()
        ctl.wait(30)
        ctl_data = json.loads(ctl_out.read_text())
        ctl_us = [x / 1e3 for x in ctl_data["lat_ns"]]
        stop.set()
        if loader:
            loader.join()
        after = d.status()
        data = json.loads(out.read_text())
        lat_us = [
            x / 1e3 for x in data["lat_ns"][int(0.2 * sc.rate_hz) :]
        ]  # the subscription warming up
        half_period_us = 0.5e6 / sc.rate_hz
        published = after["setpoints_published"] - before["setpoints_published"]
        return {
            "scenario": sc.name,
            "rate_hz": sc.rate_hz,
            "recording": sc.recording,
            "realtime": realtime,
            "publisher": publisher
            if "dedicated publisher" in str((after.get("scheduling") or {}).get("reason"))
            else "thread",
            "policy": (after.get("scheduling") or {}).get("policy"),
            "sub_policy": data["policy"],
            "ctl_policy": ctl_data["policy"],
            "queries_per_s": counter[0] / max(1e-9, wall1 - wall0),
            "samples": data["n"],
            "gaps": data["gaps"],
            "missing": data["missing"],
            "sub_p50_us": pct(lat_us, 50),
            "sub_p99_us": pct(lat_us, 99),
            "sub_max_us": max(lat_us) if lat_us else float("nan"),
            "sub_late_fraction": sum(1 for x in lat_us if x > half_period_us) / max(1, len(lat_us)),
            "daemon_misses": after["deadline_misses"] - before["deadline_misses"],
            "daemon_published": published,
            "daemon_miss_fraction": (after["deadline_misses"] - before["deadline_misses"])
            / max(1, published),
            "daemon_p99_us": after["lateness_us"]["since_start"]["p99_us"],
            "daemon_max_lateness_us": after["max_lateness_us"],
            "cpu_core_fraction": (cpu1 - cpu0) / (wall1 - wall0),
            "recording_dropped": after.get("recording_dropped"),
            "control_p50_us": pct(ctl_us, 50),
            "control_p99_us": pct(ctl_us, 99),
            "control_max_us": max(ctl_us),
        }
    finally:
        d.close()


def verdicts(rows: list[dict[str, Any]], rec_cost: dict[str, float]) -> list[str]:
    """The issue's targets, each judged on this run's rows."""
    out = []

    def find(name: str, rt: str, pub: str) -> dict[str, Any] | None:
        return next(
            (
                r
                for r in rows
                if r["scenario"] == name and r["realtime"] == rt and r["publisher"] == pub
            ),
            None,
        )

    def say(label: str, ok: bool, detail: str) -> None:
        out.append(f"  {'MET    ' if ok else 'NOT MET'} {label}: {detail}")

    for name, p99_max, miss_max, need_no_gaps in (
        ("1 kHz, no load", 300, 1e-4, False),
        ("1 kHz, 20 plans/s, recording", 500, 1e-3, True),
        ("2 kHz, no load", None, 1e-4, False),
        ("2 kHz, 20 plans/s, recording", None, 1e-3, True),
    ):
        for pub in ("process", "thread"):
            r = find(name, "auto", pub)
            if r is None:
                continue
            ok = (
                r["daemon_miss_fraction"] <= miss_max
                and (p99_max is None or r["sub_p99_us"] <= p99_max)
                and (not need_no_gaps or r["gaps"] == 0)
            )
            p99 = f"p99 {r['sub_p99_us']:.0f} us (<= {p99_max}), " if p99_max is not None else ""
            say(
                f"{name} [{r['policy']}, {pub}]",
                ok,
                f"{p99}misses {100 * r['daemon_miss_fraction']:.3f} % (<= {100 * miss_max:g} %), gaps {r['gaps']}",
            )
    for key, cost in rec_cost.items():
        say(
            f"recording every setpoint at 1 kHz [{key}]",
            cost <= 0.03,
            f"{100 * cost:.1f} % of a core (<= 3 %)",
        )
    for r in rows:
        if r["realtime"] == "off":
            ratio = r["daemon_p99_us"] / max(1.0, r["control_p99_us"])
            say(
                f"off, {r['publisher']}, {r['scenario']}: daemon p99 within 2x the bare loop's",
                ratio <= 2.0,
                f"daemon {r['daemon_p99_us']:.0f} us vs ctl {r['control_p99_us']:.0f} us ({ratio:.1f}x)",
            )
    return out


def print_planning(results: dict[str, Any]) -> None:
    rt, tp = results["round_trip"], results["throughput"]
    print(
        f"plan round trip (paper task, {rt['status']}): p50 {rt['p50_ms']:.2f} ms, p99 {rt['p99_ms']:.2f} ms "
        f"(planner solve_ms p50 {rt['solve_p50_ms']:.2f})"
    )
    print(
        f"sustained plan queries: {tp['plans_per_s']:.1f} /s with {tp['in_flight']} in flight ({tp['errors']} errors)"
    )


def print_streams(rows: list[dict[str, Any]]) -> None:
    head = (
        f"  {'scenario':<29} {'rt':>4} {'pub':>7} {'policy':>6} {'q/s':>5} {'samples':>7} {'gaps':>4} {'p50':>6} {'p99':>7} {'max':>8} "
        f"{'misses':>14} {'dmn p99':>7} {'cpu %':>5} | {'ctl p50':>7} {'ctl p99':>7} {'ctl max':>8}"
    )
    print(
        "setpoint lateness [us] at an independent subscriber (arrival - stamp); misses: daemon-counted, > half a period late"
    )
    print(head)
    for s in rows:
        misses = f"{s['daemon_misses']} ({100 * s['daemon_miss_fraction']:.3f}%)"
        print(
            f"  {s['scenario']:<29} {s['realtime']:>4} {s['publisher']:>7} {(s['policy'] or '?')[6:]:>6} {s['queries_per_s']:>5.1f} {s['samples']:>7} {s['gaps']:>4} "
            f"{s['sub_p50_us']:>6.0f} {s['sub_p99_us']:>7.0f} {s['sub_max_us']:>8.0f} {misses:>14} {s['daemon_p99_us']:>7.0f} "
            f"{100 * s['cpu_core_fraction']:>5.1f} | {s['control_p50_us']:>7.0f} {s['control_p99_us']:>7.0f} {s['control_max_us']:>8.0f}"
        )
    print(
        "  ctl: a bare deadline loop in its own process at the same time, same scheduling (no Zenoh, no JSON);"
    )
    print("  dmn p99: the daemon's own wake-up lateness (Status lateness_us.since_start).")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument(
        "--workers", type=int, default=1, help="planner.workers for the daemon (default 1)"
    )
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per streaming measurement")
    ap.add_argument(
        "--realtime",
        nargs="+",
        default=["auto", "off"],
        choices=["auto", "on", "off"],
        help="stream.realtime modes to measure",
    )
    ap.add_argument(
        "--publisher",
        nargs="+",
        default=["process", "thread"],
        choices=["process", "thread"],
        help="stream.publisher values to measure",
    )
    ap.add_argument(
        "--planning", action="store_true", help="also measure plan round trip and throughput"
    )
    ap.add_argument(
        "--in-flight", type=int, default=8, help="concurrent plan queries for the throughput run"
    )
    ap.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    ap.add_argument(
        "--subscriber",
        nargs=6,
        metavar=("ENDPOINT", "PREFIX", "OUT", "SECONDS", "REALTIME", "RATE"),
        help=argparse.SUPPRESS,
    )
    ap.add_argument(
        "--control", nargs=4, metavar=("RATE", "SECONDS", "OUT", "REALTIME"), help=argparse.SUPPRESS
    )
    args = ap.parse_args()
    if args.control:
        r, sec, o, mode = args.control
        return control_main(int(r), float(sec), o, mode)
    if args.subscriber:
        e, p, o, sec, mode, rate = args.subscriber
        return subscriber_main(e, p, o, float(sec), mode, float(rate))
    # SIGTERM runs the finally blocks too: no daemon of a stopped benchmark is left streaming.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    seconds = 2.0 if args.quick else args.seconds
    task = load_paper_task()
    results: dict[str, Any] = {
        "cpus": os.cpu_count(),
        "workers": args.workers,
        "load_avg_start": os.getloadavg(),
    }
    scenarios = SCENARIOS[:3] if args.quick else SCENARIOS
    with tempfile.TemporaryDirectory(prefix="tjd-bench-") as tmpdir:
        tmp = Path(tmpdir)
        if args.planning:
            d = Daemon(tmp, 500, recording=False, workers=args.workers)
            try:
                d.client.plan(task, timeout_s=30)  # warm-up
                results["round_trip"] = bench_round_trip(d, task, 20 if args.quick else 100)
                results["throughput"] = bench_throughput(
                    d, task, 2.0 if args.quick else 5.0, args.in_flight
                )
            finally:
                d.close()
        rows = [
            bench_stream(
                tmp, sc, seconds, realtime=rt, publisher=pub, workers=args.workers, task=task
            )
            for rt in args.realtime
            for pub in args.publisher
            for sc in scenarios
        ]
    results["streams"] = rows
    rec_cost = {}
    for rt in args.realtime:
        for pub in args.publisher:
            same = [r for r in rows if r["realtime"] == rt and r["publisher"] == pub]
            off = next((r for r in same if r["scenario"] == "1 kHz, no load"), None)
            on = next((r for r in same if r["scenario"] == "1 kHz, no load, recording"), None)
            if off and on:
                rec_cost[f"{rt}, {pub}"] = on["cpu_core_fraction"] - off["cpu_core_fraction"]
    results["recording_cost_core_fraction"] = rec_cost
    results["load_avg_end"] = os.getloadavg()
    print(
        f"machine: {results['cpus']} CPUs, load average {results['load_avg_start'][0]:.2f} -> {results['load_avg_end'][0]:.2f}; "
        f"planner workers {args.workers}; {seconds:g} s per row"
    )
    if args.planning:
        print_planning(results)
    print_streams(rows)
    print("targets:")
    for line in verdicts(rows, rec_cost):
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
