#!/usr/bin/env python3
"""Soak a tjd daemon with random valid tasks and check every setpoint independently.

::

    python tools/soak.py --seconds 10          # CI-sized
    python tools/soak.py --long                # 10 minutes, peak RSS reported
    python tools/soak.py --connect tcp/127.0.0.1:7447 --robot arm --pid 1234

Without ``--connect`` the script starts its own ``python -m tjd run`` on a free
loopback port (its own process group, killed on exit) with recording on in a
temporary directory. Random tasks (random waypoints, limits, weights, method)
are queued back to back, each starting exactly where the previous accepted
one ends, with an occasional pause so that hold -> move boundaries occur too.

The checker (:class:`SetpointChecker`, tools/_setpoint_checker.py) uses none of
tjd's trajectory code. For every setpoint it checks ``seq``, ``stamp_ns`` and
``t``; the reported velocity / acceleration and the position against the task's
limits, holds at rest; finite differences of the positions against the velocity /
acceleration / jerk limits; the reported values against the positions; and
continuity and the end points at every task boundary.

Prints a summary with counts; ``--json`` adds one JSON line. Exit 0 when no
check failed, 1 otherwise, 2 when the daemon could not be started/reached.
"""

from __future__ import annotations

import argparse
import json
import queue
import random
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import OK_STATUSES, DaemonHarness, group_pids, proc_status_kb, wait_ready
from _setpoint_checker import MAX_EXAMPLES, SetpointChecker, TaskLimits
from _soak_recording import judge_with_recording, stream_ok

from tjd.client import Client
from tjd.errors import ErrorCode

__all__ = ["SetpointChecker", "TaskLimits", "main", "random_task"]

#: What a Status in the summary keeps.
STATUS_KEYS = (
    "tasks_received",
    "tasks_rejected",
    "setpoints_published",
    "deadline_misses",
    "max_lateness_us",
    "recording_dropped",
    "planner_restarts",
    "planner_build_timeouts",
    "setpoints_congested",
    "congested_links",
)


def random_task(
    rng: random.Random, task_id: str, start: Sequence[float], *, budget_ms: float = 50.0
) -> dict[str, Any]:
    """A valid random task from ``start`` (shape (N,)): 2..5 waypoints, random limits, weights
    and method."""
    n = len(start)
    m = rng.randint(2, 4)
    wps = [list(map(float, start))]
    for _ in range(m - 1):  # short hops: many task boundaries per minute
        wps.append([float(np.clip(x + rng.uniform(-20.0, 20.0), -80.0, 80.0)) for x in wps[-1]])
    method = "ga" if rng.random() < 0.1 else "sqp"
    return {
        "id": task_id,
        "joints": [f"j{i + 1}" for i in range(n)],
        "waypoints": wps,
        "limits": {
            "velocity": [rng.uniform(60.0, 250.0) for _ in range(n)],
            "acceleration": [rng.uniform(200.0, 1500.0) for _ in range(n)],
            "jerk": [rng.uniform(1000.0, 20000.0) for _ in range(n)],
            "position_min": [-130.0] * n,
            "position_max": [130.0] * n,
        },
        "weights": {"time": 1.0, "jerk": rng.choice([0.0, 1e-4, 1e-3, 0.02])},
        "min_interval": 0.01,
        "method": method,
        "budget_ms": budget_ms,
        "mode": "queue",
    }


def _group_rss_kb(pgid: int) -> int:
    """Summed VmRSS [kB] of the daemon and its planner workers."""
    return sum(proc_status_kb(pid, "VmRSS") or 0 for pid in group_pids(pgid))


# --------------------------------------------------------------------------- the soak


class Soak:
    """One soak against a connected client: :meth:`run` returns the summary dict.

    ``pid``: the daemon's, for its RSS; ``pgid``: its process group's, for the RSS of the
    daemon and its workers (None: not measured).
    """

    def __init__(
        self,
        client: Client,
        *,
        seconds: float,
        rate_hz: int,
        joints: int,
        seed: int,
        pid: int | None,
        pgid: int | None,
        verbose: bool,
    ) -> None:
        self.client, self.seconds, self.rate_hz, self.joints = client, seconds, rate_hz, joints
        self.seed, self.pid, self.pgid, self.verbose = seed, pid, pgid, verbose
        self.rng = random.Random(seed)
        self.checker = SetpointChecker(round(1e9 / rate_hz))
        self.status: dict[str, Any] | None = None
        self.verdicts: Counter = Counter()
        self.unexpected: list[str] = []
        self.rss_peak = self.rss_first = self.group_peak = 0
        self.chain: list[float] = []
        self.last_end_ns = 0
        self.outstanding: str | None = None
        self.sent_at = 0.0
        self.n = 0
        self.pause_until = 0.0
        self.next_rss = 0.0
        self.t_start = 0.0

    def run(self) -> dict[str, Any]:
        self.sps = self.client.subscribe_setpoints()
        self.sols = self.client.subscribe_solutions()
        self.sts = self.client.subscribe_status()
        try:
            self._locate()
            self.t_start = time.monotonic()
            self._send_until(self.t_start + self.seconds)
            self._finish()
            elapsed = time.monotonic() - self.t_start
        finally:
            self.sps.close()
            self.sols.close()
            self.sts.close()
        return self.summary(elapsed)

    def _locate(self) -> None:
        """Where is the robot? The daemon's hold position, or anywhere if it never moved."""
        try:
            first = self.sps.get(1.0)
            self.chain = [float(x) for x in first["position"]]
            self.checker.feed(first)
        except queue.Empty:
            self.chain = [self.rng.uniform(-30.0, 30.0) for _ in range(self.joints)]

    def _send_until(self, t_end: float) -> None:
        """Queue random tasks back to back until ``t_end`` (monotonic [s]), checking all along."""
        while True:
            now = time.monotonic()
            for sp in self.sps.drain():
                self.checker.feed(sp)
            self._take_solutions()
            if self.outstanding is not None and now - self.sent_at > 10.0:
                self.unexpected.append(f"no Solution for {self.outstanding} within 10 s")
                break
            for st in self.sts.drain():
                self.status = st
            if now >= self.next_rss:
                self._sample_memory(now)
            if now >= t_end:
                if self.outstanding is None:
                    break
            elif self.outstanding is None and now >= self.pause_until:
                self._send_next(now)
            time.sleep(0.005)

    def _take_solutions(self) -> None:
        for s in self.sols.drain():
            if s.get("task_id") != self.outstanding:
                self.unexpected.append(f"Solution for an unknown task: {str(s)[:200]}")
                continue
            self.outstanding = None
            if s["status"] in OK_STATUSES:
                self.verdicts[s["status"]] += 1
                end_ns = int(s["start_stamp_ns"]) + int(s["duration"] * 1e9)
                self.last_end_ns = max(self.last_end_ns, end_ns)
                self.chain = self.checker.tasks[s["task_id"]].last.tolist()
            else:
                code = (s.get("error") or {}).get("code")
                self.verdicts[code] += 1
                # a valid task from the right start: nothing else is acceptable
                if code != ErrorCode.INFEASIBLE:
                    self.unexpected.append(f"task {s['task_id']} {s['status']} {s.get('error')}")

    def _send_next(self, now: float) -> None:
        lead_ns = self.last_end_ns - time.time_ns()
        if lead_ns >= 400_000_000:  # keep ~0.4 s queued: back to back, no idle gap
            return
        task = random_task(self.rng, f"soak-{self.seed}-{self.n}", self.chain)
        self.checker.add_task(task)
        self.client.put_task(task)
        self.outstanding, self.sent_at = task["id"], now
        self.n += 1
        if self.rng.random() < 0.08:  # now and then let it go idle: hold -> move boundaries
            self.pause_until = now + max(0.0, lead_ns / 1e9) + 0.6

    def _sample_memory(self, now: float) -> None:
        rss = (proc_status_kb(self.pid, "VmRSS") or 0) if self.pid is not None else 0
        self.rss_first = self.rss_first or rss
        self.rss_peak = max(self.rss_peak, rss)
        if self.pgid is not None:
            self.group_peak = max(self.group_peak, _group_rss_kb(self.pgid))
        self.next_rss = now + 1.0
        if self.verbose:
            st, c = self.status, self.checker
            lat = (
                ""
                if st is None
                else f"  misses {st['deadline_misses']}"
                f"  max lateness {st['max_lateness_us']:.0f} us"
            )
            print(
                f"  t={now - self.t_start:6.1f} s  tasks {self.n}  setpoints {c.samples}  "
                f"violations {sum(c.violations.values())}  VmRSS {rss} kB{lat}",
                flush=True,
            )

    def _finish(self) -> None:
        """Let the last task finish and a few hold samples follow; then the newest Status."""
        deadline = time.monotonic() + 30.0
        holds = 0
        while time.monotonic() < deadline and (
            time.time_ns() < self.last_end_ns + 50_000_000 or holds < 10
        ):
            try:
                sp = self.sps.get(1.0)
            except queue.Empty:
                break
            self.checker.feed(sp)
            holds = holds + 1 if sp["task_id"] is None else 0
        for sp in self.sps.drain():
            self.checker.feed(sp)
        latest = self.sts.drain()  # the newest Status, after the end
        if latest:
            self.status = latest[-1]
        else:
            try:
                self.status = self.sts.get(3.0)
            except queue.Empty:
                pass

    def summary(self, elapsed: float) -> dict[str, Any]:
        c, pid, st = self.checker, self.pid, self.status
        summary = {
            "seconds": round(elapsed, 2),
            "rate_hz": self.rate_hz,
            "tasks_sent": self.n,
            "verdicts": dict(self.verdicts),
            "tasks_executed": len(c.tasks_seen),
            "setpoints_checked": c.samples,
            "moving_setpoints": c.moving_samples,
            "task_boundaries": c.boundaries,
            "seq_gaps": c.seq_gaps,
            "missing_seqs": [list(r) for r in c.missing],
            "violations": dict(c.violations),
            "violation_examples": c.examples,
            "unexpected": self.unexpected[:MAX_EXAMPLES],
            "peak_ratio_to_limit": {k: round(v, 6) for k, v in c.peak_ratio.items()},
            "daemon_rss_kb": {
                "first": self.rss_first or None,
                "last": proc_status_kb(pid, "VmRSS") if pid is not None else None,
                "peak_sampled": self.rss_peak or None,
                "VmHWM": proc_status_kb(pid, "VmHWM") if pid is not None else None,
                "group_peak_sampled": self.group_peak or None,
            },
            "daemon_status": None if st is None else {k: st.get(k) for k in STATUS_KEYS},
            # where a seq gap was lost: this side's queue, or a link the daemon saw congested
            "subscriber_dropped": self.sps.dropped,
            "stream_scheduling": None
            if st is None or not st.get("scheduling")
            else {k: st["scheduling"].get(k) for k in ("policy", "publisher", "reason")},
        }
        summary["ok"] = stream_ok(summary)
        return summary


def soak(client: Client, **options: Any) -> dict[str, Any]:
    """Run the soak against a connected client (options: :class:`Soak`'s); the summary dict."""
    return Soak(client, **options).run()


def format_summary(s: dict[str, Any]) -> str:
    """The summary as aligned text lines."""
    rows = [
        ("duration [s]", s["seconds"]),
        ("setpoint rate [Hz]", s["rate_hz"]),
        ("tasks sent", s["tasks_sent"]),
        ("verdicts", ", ".join(f"{k} {v}" for k, v in sorted(s["verdicts"].items())) or "-"),
        ("tasks executed (seen in setpoints)", s["tasks_executed"]),
        ("setpoints checked", s["setpoints_checked"]),
        ("  of which moving", s["moving_setpoints"]),
        ("task boundaries checked", s["task_boundaries"]),
        ("seq gaps", s["seq_gaps"]),
        ("violations", ", ".join(f"{k} {v}" for k, v in sorted(s["violations"].items())) or "none"),
        (
            "peak |value| / limit",
            ", ".join(f"{k} {v:.4f}" for k, v in s["peak_ratio_to_limit"].items()),
        ),
    ]
    rss = s["daemon_rss_kb"]
    if rss["first"] is not None:
        rows.append(
            (
                "daemon VmRSS first / last / peak [kB]",
                f"{rss['first']} / {rss['last']} / {rss['peak_sampled']}",
            )
        )
        rows.append(("daemon VmHWM [kB]", rss["VmHWM"]))
        if rss["group_peak_sampled"]:
            rows.append(("daemon + workers peak RSS [kB]", rss["group_peak_sampled"]))
    st = s["daemon_status"]
    if st:
        rows.append(
            (
                "daemon deadline misses / max lateness [us]",
                f"{st['deadline_misses']} / {st['max_lateness_us']:.0f}",
            )
        )
        rows.append(
            ("daemon tasks received / rejected", f"{st['tasks_received']} / {st['tasks_rejected']}")
        )
        rows.append(
            (
                "setpoints while a link was congested",
                f"{st['setpoints_congested']} {st['congested_links'] or ''}".rstrip(),
            )
        )
    rows.append(("subscriber queue drops", s["subscriber_dropped"]))
    rec = s.get("recording_check")
    if rec is not None:
        rows.append(
            (
                "recording: setpoints / seq gaps / violations",
                f"{rec['setpoints']} / {rec['seq_gaps']} / "
                + (", ".join(f"{k} {v}" for k, v in sorted(rec["violations"].items())) or "none"),
            )
        )
        rows.append(
            (
                "missed here: in the recording / never published",
                f"{rec['wire_lost']} / {rec['never_published']}",
            )
        )
    if s["stream_scheduling"]:
        rows.append(("stream scheduling", s["stream_scheduling"]))
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    extra = [] if rec is None else rec["violation_examples"] + rec["errors"]
    for ex in s["violation_examples"] + s["unexpected"] + [f"recording: {e}" for e in extra]:
        lines.append(f"  ! {ex}")
    lines.append("RESULT: " + ("PASS" if s["ok"] else "FAIL"))
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--seconds", type=float, default=10.0, help="how long to send tasks [s] (default 10)"
    )
    p.add_argument("--long", action="store_true", help="10 minutes (600 s), progress every second")
    p.add_argument(
        "--rate", type=int, default=500, help="setpoint rate of the daemon started here [Hz]"
    )
    p.add_argument("--joints", type=int, default=3, help="joints per task (default 3)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument(
        "--connect", metavar="ENDPOINT", help="soak a running daemon instead of starting one"
    )
    p.add_argument("--robot", default=None, help="robot name of the --connect daemon (default arm)")
    p.add_argument("--pid", type=int, default=None, help="pid of the --connect daemon, for RSS")
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        default=None,
        help="Zenoh JSON5 file for the soak's own session (e.g. usrpwd credentials)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra `tjd run --set` for the daemon started here",
    )
    p.add_argument(
        "--max-wire-loss",
        type=float,
        default=0.0,
        help="fraction of setpoints the subscriber may miss when the daemon's recording has "
        "them (lost by Zenoh's congestion control DROP on a loaded machine; default 0)",
    )
    p.add_argument("--json", action="store_true", help="also print the summary as one JSON line")
    p.add_argument("-v", "--verbose", action="store_true", help="progress every second")
    return p.parse_args(argv)


def _soak_endpoint(
    args: argparse.Namespace, endpoint: str, robot: str, pid: int | None, seconds: float
) -> dict[str, Any]:
    """Connect to the daemon at ``endpoint`` and soak it; the summary."""
    client = Client(endpoint, robot=robot, config_file=args.zenoh_config)
    try:
        wait_ready(client)
        print(
            f"soak: {seconds:g} s of random tasks on {endpoint} (tjd/{robot}), seed {args.seed}",
            flush=True,
        )
        return soak(
            client,
            seconds=seconds,
            rate_hz=args.rate,
            joints=args.joints,
            seed=args.seed,
            pid=pid,
            pgid=None if args.connect else pid,
            verbose=args.verbose or args.long,
        )
    finally:
        client.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit code."""
    args = parse_args(argv)
    seconds = 600.0 if args.long else args.seconds
    with tempfile.TemporaryDirectory(prefix="tjd-soak-") as tmp:
        daemon: DaemonHarness | None = None
        try:
            if args.connect:
                summary = _soak_endpoint(args, args.connect, args.robot or "arm", args.pid, seconds)
            else:
                daemon = DaemonHarness(
                    Path(tmp), sets=["robot=soak", f"stream.rate_hz={args.rate}", *args.sets]
                )
                daemon.wait_listening()
                summary = _soak_endpoint(args, daemon.endpoint, "soak", daemon.proc.pid, seconds)
        except Exception as exc:
            print(f"soak: cannot run: {type(exc).__name__}: {exc}", file=sys.stderr)
            if daemon is not None:
                print(daemon.log_tail(), file=sys.stderr)
            return 2
        finally:
            rc = daemon.close() if daemon is not None else None
        if daemon is not None:
            judge_with_recording(summary, daemon.recdir, args.max_wire_loss)
            summary["daemon_exit_code"] = rc
            if rc != 0:
                summary["ok"] = False
                summary["unexpected"].append(f"daemon exit code {rc} after SIGTERM")
    print(format_summary(summary))
    if args.json:
        print(json.dumps(summary))
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
