#!/usr/bin/env python3
"""Benchmark a real `tjd run` daemon's setpoint stream over loopback Zenoh, side by side in one
run.

For each scenario, each ``stream.realtime`` mode (auto, off) and each
``stream.publisher`` (process: the dedicated publisher process; thread: the
daemon's own thread) a fresh daemon streams while, at the same time and in processes of their
own:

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

    .venv/bin/python tools/bench_daemon.py [--seconds 8] [--realtime auto off]
        [--publisher process thread] [--planning] [--json OUT]

``--planning`` adds the plan round trip and throughput measurements.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import (
    OK_STATUSES,
    ROOT,
    DaemonHarness,
    cpu_seconds,
    free_port,
    group_pids,
    loopback_endpoint,
    percentile,
)
from _plan_load import bench_round_trip, bench_throughput, query_load
from _stream_probes import Floor, Probes, add_probe_arguments, run_probe
from _stream_report import median_rows, print_planning, print_streams, verdicts

from tjd.client import Client
from tjd.core.task import MAX_JOINT_SAMPLES_PER_S
from tjd.daemon.transport import ZENOH_RUNTIME_ENV

PAPER_TASK = ROOT / "configs" / "paper-3dof.yaml"
HOME_TASK = {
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


def start_daemon(
    tmp: Path,
    rate_hz: int,
    *,
    recording: bool,
    workers: int,
    realtime: str = "auto",
    publisher: str = "process",
    zenoh_runtime: str = "zenoh",
    cpu_latency_us: int | None = None,
) -> DaemonHarness:
    """A connected daemon streaming at ``rate_hz``, recording every setpoint when ``recording``."""
    d = DaemonHarness(
        tmp,
        recdir=tmp / "rec",
        sets=[
            f"stream.rate_hz={rate_hz}",
            f"planner.max_joints={MAX_JOINT_SAMPLES_PER_S // rate_hz}",
            f"recording.enabled={'true' if recording else 'false'}",
            "recording.setpoint_every=1",
            f"planner.workers={workers}",
            "stream.queue_max=64",
            "log.level=warning",
            f"stream.realtime={realtime}",
            f"stream.publisher={publisher}",
            f"zenoh.runtime={zenoh_runtime}",
            f"stream.cpu_latency_us={'null' if cpu_latency_us is None else cpu_latency_us}",
        ],
    )
    try:
        d.connect(timeout_s=60)
    except BaseException:
        d.close()
        raise
    return d


def daemon_status(client: Client) -> dict[str, Any]:
    with client.subscribe_status() as st:
        return st.get(3)


def hold(client: Client) -> None:
    """Give the daemon a position so it streams hold setpoints."""
    sol = client.execute(HOME_TASK, timeout_s=30)
    if sol["status"] not in OK_STATUSES:
        raise RuntimeError(f"cannot start streaming: {sol}")


def load_paper_task() -> dict[str, Any]:
    return yaml.safe_load(PAPER_TASK.read_text())


class Scenario(NamedTuple):
    """One streaming measurement: rate [Hz], plan queries per second, recording every setpoint
    or not; ``floor``: a bare Zenoh publisher instead of the daemon, ``tuned`` (floor only): with
    the tuned subscribers and ``zenoh.runtime: shared``, else Zenoh's and zenoh-python's
    defaults on both sides (the daemon's rows always have the tuned subscribers);
    ``cpu_latency_us`` (floor only): held by the floor as ``stream.cpu_latency_us`` would."""

    name: str
    rate_hz: int
    qps: float
    recording: bool
    floor: bool = False
    tuned: bool = True
    cpu_latency_us: int | None = None


FLOORS = tuple(
    Scenario(f"{hz // 1000} kHz, bare Zenoh publisher", hz, 0, False, True, tuned, cpu)
    for hz in (1000, 2000)
    for tuned, cpu in ((False, None), (True, None), (True, 0))
)
SCENARIOS = (
    Scenario("1 kHz, no load", 1000, 0, False),
    Scenario("1 kHz, no load, recording", 1000, 0, True),
    Scenario("1 kHz, 20 plans/s, recording", 1000, 20, True),
    Scenario("2 kHz, no load", 2000, 0, False),
    Scenario("2 kHz, 20 plans/s, recording", 2000, 20, True),
)


def _run_row(d: DaemonHarness, probes: Probes, sc: Scenario, seconds: float, task: dict) -> dict:
    """Wait out one row's measurement (under plan load when the scenario has one); what the
    subscribers, ctl and the daemon's Status said."""
    assert d.client is not None
    before = daemon_status(d.client)
    stop = threading.Event()
    counter = [0]
    loader = (
        threading.Thread(target=query_load, args=(d.client, task, sc.qps, stop, counter))
        if sc.qps > 0
        else None
    )
    pids = group_pids(d.proc.pid)  # the daemon, its publisher process and planner workers
    cpu0, wall0 = sum(cpu_seconds(p) for p in pids), time.monotonic()
    if loader:
        loader.start()
    probes.wait_subscribers(seconds + 30)
    cpu1, wall1 = sum(cpu_seconds(p) for p in pids), time.monotonic()
    probes.ctl.wait(30)
    stop.set()
    if loader:
        loader.join()
    return {
        "before": before,
        "after": daemon_status(d.client),
        "queries_per_s": counter[0] / max(1e-9, wall1 - wall0),
        "cpu_core_fraction": (cpu1 - cpu0) / (wall1 - wall0),
        **_probe_results(probes),
    }


def _probe_results(probes: Probes) -> dict[str, Any]:
    return {
        "subs": {mode: json.loads(out.read_text()) for mode, out in probes.sub_out.items()},
        "ctl": json.loads(probes.ctl_out.read_text()),
    }


def _sub_fields(sc: Scenario, data: dict[str, Any], tag: str) -> dict[str, Any]:
    lat_us = [x / 1e3 for x in data["lat_ns"][int(0.2 * sc.rate_hz) :]]  # warming up
    half_period_us = 0.5e6 / sc.rate_hz
    return {
        f"{tag}_policy": data["policy"],
        f"{tag}_samples": data["n"],
        f"{tag}_gaps": data["gaps"],
        f"{tag}_p50_us": percentile(lat_us, 50),
        f"{tag}_p99_us": percentile(lat_us, 99),
        f"{tag}_max_us": max(lat_us) if lat_us else float("nan"),
        f"{tag}_late_fraction": sum(1 for x in lat_us if x > half_period_us) / max(1, len(lat_us)),
    }


def _row(
    sc: Scenario, realtime: str, publisher: str, tuning: tuple[str, int | None], m: dict[str, Any]
) -> dict[str, Any]:
    """The printed and JSON row of one measurement ``m`` (see :func:`_run_row`); ``sub_*`` is
    the SCHED_FIFO subscriber, ``other_*`` the SCHED_OTHER one; ``tuning``: the publisher's
    ``zenoh.runtime`` ("defaults" for the untuned floor) and ``stream.cpu_latency_us``."""
    ctl_us = [x / 1e3 for x in m["ctl"]["lat_ns"]]
    row: dict[str, Any] = {
        "scenario": sc.name,
        "zenoh": tuning[0],
        "cpu_latency": "-" if tuning[1] is None else str(tuning[1]),
        "rate_hz": sc.rate_hz,
        "recording": sc.recording,
        "realtime": realtime,
        "publisher": publisher,
        "policy": m["ctl"]["policy"],
        "ctl_policy": m["ctl"]["policy"],
        "queries_per_s": m.get("queries_per_s", 0.0),
        **_sub_fields(sc, m["subs"]["auto"], "sub"),
        **_sub_fields(sc, m["subs"]["off"], "other"),
        "gaps": m["subs"]["auto"]["gaps"],
        "missing": m["subs"]["auto"]["missing"],
        "control_p50_us": percentile(ctl_us, 50),
        "control_p99_us": percentile(ctl_us, 99),
        "control_max_us": max(ctl_us),
        "control_miss_fraction": sum(1 for x in ctl_us if x > 0.5e6 / sc.rate_hz)
        / max(1, len(ctl_us)),
    }
    if "after" not in m:  # the bare Zenoh floor: no daemon
        nan = float("nan")
        row.update(daemon_misses=0, daemon_published=0, daemon_miss_fraction=nan)
        row.update(daemon_p99_us=nan, daemon_max_lateness_us=nan, cpu_core_fraction=nan)
        return row
    before, after = m["before"], m["after"]
    published = after["setpoints_published"] - before["setpoints_published"]
    misses = after["deadline_misses"] - before["deadline_misses"]
    scheduling = after.get("scheduling") or {}
    row.update(
        published_by=scheduling.get("publisher", "?"),
        policy=scheduling.get("policy"),
        daemon_misses=misses,
        daemon_published=published,
        daemon_miss_fraction=misses / max(1, published),
        daemon_p99_us=after["lateness_us"]["since_start"]["p99_us"],
        daemon_max_lateness_us=after["max_lateness_us"],
        cpu_core_fraction=m["cpu_core_fraction"],
        recording_dropped=after.get("recording_dropped"),
    )
    return row


def bench_floor(tmp: Path, sc: Scenario, seconds: float, *, realtime: str) -> dict[str, Any]:
    """A bare Zenoh publisher instead of the daemon, measured by the same probes."""
    tag = f"floor-{sc.rate_hz}-{realtime}-{int(sc.tuned)}-{sc.cpu_latency_us}"
    endpoint = loopback_endpoint(free_port())
    with Floor(endpoint, sc.rate_hz, seconds + 5, realtime, sc.tuned, sc.cpu_latency_us):
        time.sleep(0.5)
        probes = Probes(tmp, tag, endpoint, sc.rate_hz, seconds, realtime, sc.tuned)
        probes.wait_subscribers(seconds + 30)
        probes.ctl.wait(30)
        tuning = ("shared" if sc.tuned else "defaults", sc.cpu_latency_us)
        return _row(sc, realtime, "bare", tuning, _probe_results(probes))


def bench_stream(
    tmp: Path,
    sc: Scenario,
    seconds: float,
    *,
    realtime: str,
    publisher: str,
    zenoh_runtime: str,
    cpu_latency_us: int | None,
    workers: int,
    task: dict[str, Any],
) -> dict[str, Any]:
    tag = f"{sc.rate_hz}-{int(sc.recording)}-{int(sc.qps)}-{realtime}-{publisher}"
    tag += f"-{zenoh_runtime}-{cpu_latency_us}"
    with start_daemon(
        tmp,
        sc.rate_hz,
        recording=sc.recording,
        workers=workers,
        realtime=realtime,
        publisher=publisher,
        zenoh_runtime=zenoh_runtime,
        cpu_latency_us=cpu_latency_us,
    ) as d:
        assert d.client is not None
        hold(d.client)
        time.sleep(0.5)
        probes = Probes(tmp, tag, d.endpoint, sc.rate_hz, seconds, realtime)
        tuning = (zenoh_runtime, cpu_latency_us)
        return _row(sc, realtime, publisher, tuning, _run_row(d, probes, sc, seconds, task))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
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
        choices=["auto", "process", "thread"],
        help="stream.publisher values to measure (auto: the daemon's default)",
    )
    ap.add_argument(
        "--zenoh-runtime",
        nargs="+",
        default=["zenoh"],
        choices=["shared", "zenoh"],
        help="zenoh.runtime values to measure the daemon with (default: zenoh, the daemon's)",
    )
    ap.add_argument(
        "--cpu-latency",
        nargs="+",
        default=["none"],
        help="stream.cpu_latency_us values to measure the daemon with ('none': null; default)",
    )
    ap.add_argument("--runs", type=int, default=3, help="interleaved runs; medians are printed")
    ap.add_argument(
        "--scenarios",
        nargs="+",
        choices=list(SCENARIO_KEYS),
        help="rows to measure (default: all)",
    )
    ap.add_argument(
        "--planning", action="store_true", help="also measure plan round trip and throughput"
    )
    ap.add_argument(
        "--in-flight", type=int, default=8, help="concurrent plan queries for the throughput run"
    )
    ap.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    add_probe_arguments(ap)  # hidden: how the probes used to be started
    return ap.parse_args(argv)


def bench_planning(
    tmp: Path, task: dict[str, Any], args: argparse.Namespace, publisher: str
) -> dict[str, Any]:
    """Plan round trip and sustained throughput on a 500 Hz daemon that does not record, at
    the daemon's default budget (8 in flight at the paper file's 1000 ms are refused `busy`),
    its setpoints put by ``publisher`` (which shares the 2 cores with the planner)."""
    task = {k: v for k, v in task.items() if k != "budget_ms"}
    with start_daemon(tmp, 500, recording=False, workers=args.workers, publisher=publisher) as d:
        assert d.client is not None
        d.client.plan(task, timeout_s=30)  # warm-up
        return {
            "publisher": publisher,
            "round_trip": bench_round_trip(d.client, task, 20 if args.quick else 100),
            "throughput": bench_throughput(
                d.client, task, 2.0 if args.quick else 5.0, args.in_flight
            ),
        }


def recording_cost(rows: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, float]:
    """CPU [fraction of a core] of recording every setpoint at 1 kHz, per realtime and publisher."""
    rec_cost = {}
    for rt in args.realtime:
        for pub in args.publisher:
            same = [r for r in rows if r["realtime"] == rt and r["publisher"] == pub]
            off = next((r for r in same if r["scenario"] == "1 kHz, no load"), None)
            on = next((r for r in same if r["scenario"] == "1 kHz, no load, recording"), None)
            if off and on:
                rec_cost[f"{rt}, {pub}"] = on["cpu_core_fraction"] - off["cpu_core_fraction"]
    return rec_cost


#: ``--scenarios`` keys.
SCENARIO_KEYS = {
    "floor": ("bare Zenoh publisher",),
    "1k": ("1 kHz, no load",),
    "1k-rec": ("1 kHz, no load, recording",),
    "1k-load": ("1 kHz, 20 plans/s, recording",),
    "2k": ("2 kHz, no load",),
    "2k-load": ("2 kHz, 20 plans/s, recording",),
}


def _picked(sc: Scenario, args: argparse.Namespace) -> bool:
    if args.quick and sc.rate_hz != 1000:
        return False
    keys = args.scenarios or list(SCENARIO_KEYS)
    if sc.floor:
        return "floor" in keys
    return any(sc.name in SCENARIO_KEYS[k] for k in keys if k != "floor")


def _measure(
    tmp: Path,
    sc: Scenario,
    seconds: float,
    rt: str,
    pub: str,
    zrt: str,
    cpu: str,
    args: argparse.Namespace,
    task: dict[str, Any],
) -> dict[str, Any]:
    if sc.floor:
        return bench_floor(tmp, sc, seconds, realtime=rt)
    return bench_stream(
        tmp,
        sc,
        seconds,
        realtime=rt,
        publisher=pub,
        zenoh_runtime=zrt,
        cpu_latency_us=None if cpu == "none" else int(cpu),
        workers=args.workers,
        task=task,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rc = run_probe(args)
    if rc is not None:
        return rc
    # zenoh.runtime (and the probes' tuning) decide, not a ZENOH_RUNTIME of the caller's.
    os.environ.pop(ZENOH_RUNTIME_ENV, None)
    # SIGTERM runs the finally blocks too: no daemon of a stopped benchmark is left streaming.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    seconds = 2.0 if args.quick else args.seconds
    task = load_paper_task()
    results: dict[str, Any] = {
        "cpus": os.cpu_count(),
        "workers": args.workers,
        "load_avg_start": os.getloadavg(),
    }
    scenarios = [sc for sc in (*FLOORS, *SCENARIOS) if _picked(sc, args)]
    runs: list[list[dict[str, Any]]] = []
    with tempfile.TemporaryDirectory(prefix="tjd-bench-") as tmpdir:
        tmp = Path(tmpdir)
        if args.planning:
            results["planning"] = [bench_planning(tmp, task, args, p) for p in args.publisher]
        for _ in range(args.runs):  # interleaved: each run measures every row once
            load = os.getloadavg()[0]
            rows = [
                _measure(tmp, sc, seconds, rt, pub, zrt, cpu, args, task)
                for rt in args.realtime
                for sc in scenarios
                for pub in (("bare",) if sc.floor else args.publisher)
                for zrt in (("-",) if sc.floor else args.zenoh_runtime)
                for cpu in (("-",) if sc.floor else args.cpu_latency)
            ]
            for r in rows:
                r["load_avg"] = load
            runs.append(rows)
    results["runs"] = runs
    rows = median_rows(runs)
    results["streams"] = rows
    rec_cost = results["recording_cost_core_fraction"] = recording_cost(rows, args)
    results["load_avg_end"] = os.getloadavg()
    print(
        f"machine: {results['cpus']} CPUs, load average {results['load_avg_start'][0]:.2f} -> "
        f"{results['load_avg_end'][0]:.2f}; planner workers {args.workers}; {seconds:g} s per row; "
        f"medians of {args.runs} run(s)"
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
