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

The checker uses none of tjd's trajectory code. For every setpoint it checks:

- ``seq`` contiguous, ``stamp_ns`` exactly one period apart, ``t`` advancing
  by one period within a task and 0 at its first sample;
- reported velocity / acceleration within the task's limits, position within
  its position limits; hold samples (``task_id`` null) at rest;
- finite differences of the positions: first / second / third differences
  divided by dt, dt^2, dt^3 within the velocity / acceleration / jerk limits
  of the tasks in the window (a k-th difference of a piecewise-cubic is a
  weighted average of the k-th derivative, so the bound is exact up to
  rounding);
- reported values consistent with the positions: |dq/dt - mean(v)| <= J dt^2/12
  (trapezoid rule, J the jerk bound) and |dv/dt - mean(a)| <= J dt/2;
- at each task boundary position, velocity and acceleration continuous
  (|dq| <= V dt, |dv| <= A dt, |da| <= J dt), the first sample at the task's
  first waypoint and its last sample at its last waypoint.

Prints a summary with counts; ``--json`` adds one JSON line. Exit 0 when no
check failed, 1 otherwise, 2 when the daemon could not be started/reached.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

__all__ = ["SetpointChecker", "TaskLimits", "main", "random_task"]

#: Relative slack on limits: rounding only (as tjd.core.verify).
LIMIT_RTOL = 1e-9
EPS = np.finfo(float).eps
MAX_EXAMPLES = 20  # violation examples kept for the summary


@dataclass(frozen=True)
class TaskLimits:
    """Limits and end points of one task, each shape (N,), in the task's units."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray | None
    position_min: np.ndarray | None
    position_max: np.ndarray | None
    first: np.ndarray
    last: np.ndarray

    @staticmethod
    def of(task: dict[str, Any]) -> TaskLimits:
        lim = task["limits"]

        def arr(key: str) -> np.ndarray | None:
            return None if lim.get(key) is None else np.asarray(lim[key], dtype=float)

        wp = np.asarray(task["waypoints"], dtype=float)
        return TaskLimits(
            arr("velocity"),
            arr("acceleration"),
            arr("jerk"),
            arr("position_min"),  # type: ignore[arg-type]
            arr("position_max"),
            wp[0],
            wp[-1],
        )


@dataclass
class _Sample:
    seq: int
    stamp_ns: int
    task_id: str | None
    t: float | None
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


@dataclass
class SetpointChecker:
    """Feed setpoints in order (:meth:`feed`); violations are counted by kind.

    ``period_ns``: the setpoint period [ns]. Tasks must be registered with
    :meth:`add_task` before their first setpoint arrives.
    """

    period_ns: int
    #: False for streams with replace-mode tasks: their first waypoint is replaced by
    #: the hand-over state and the task they cut short never reaches its last one.
    check_endpoints: bool = True
    tasks: dict[str, TaskLimits] = field(default_factory=dict)
    violations: Counter = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)
    samples: int = 0
    moving_samples: int = 0
    boundaries: int = 0
    seq_gaps: int = 0
    tasks_seen: set = field(default_factory=set)
    peak_ratio: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(
            ("velocity", "acceleration", "fd_velocity", "fd_acceleration", "fd_jerk"), 0.0
        )
    )
    _win: list[_Sample] = field(default_factory=list)

    @property
    def dt(self) -> float:
        return self.period_ns / 1e9

    def add_task(self, task: dict[str, Any]) -> None:
        """Register a task (its id, limits, waypoints) before it executes."""
        self.tasks[task["id"]] = TaskLimits.of(task)

    def _fail(self, kind: str, sp: _Sample, detail: str) -> None:
        self.violations[kind] += 1
        if len(self.examples) < MAX_EXAMPLES:
            self.examples.append(f"{kind} at seq {sp.seq} (task {sp.task_id!r}): {detail}")

    def _bound(self, window: Sequence[_Sample], name: str) -> np.ndarray | None:
        """Largest limit ``name`` of the tasks in ``window`` (holds contribute 0); None if a task has none."""
        out: np.ndarray | None = None
        for s in window:
            if s.task_id is None:
                lim = np.zeros_like(s.q)
            else:
                tl = self.tasks.get(s.task_id)
                if tl is None:
                    return None
                lim = getattr(tl, name)
                if lim is None:
                    return None
            out = lim if out is None else np.maximum(out, lim)
        return out

    def _ratio(self, key: str, value: np.ndarray, bound: np.ndarray) -> None:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(bound > 0, np.abs(value) / bound, 0.0)
        self.peak_ratio[key] = max(self.peak_ratio[key], float(np.max(r)))

    def feed(self, msg: dict[str, Any]) -> None:
        """Check one setpoint message (in publication order)."""
        sp = _Sample(
            int(msg["seq"]),
            int(msg["stamp_ns"]),
            msg["task_id"],
            msg["t"],
            np.asarray(msg["position"], dtype=float),
            np.asarray(msg["velocity"], dtype=float),
            np.asarray(msg["acceleration"], dtype=float),
        )
        self.samples += 1
        dt = self.dt
        prev = self._win[-1] if self._win else None
        if prev is not None:
            if sp.seq != prev.seq + 1:
                self.seq_gaps += 1
                self._fail("seq_gap", sp, f"previous seq {prev.seq}")
                self._win = []  # differences across a gap mean nothing
                prev = None
            elif sp.stamp_ns - prev.stamp_ns != self.period_ns:
                self._fail("stamp_period", sp, f"stamp step {sp.stamp_ns - prev.stamp_ns} ns")
        self._check_sample(sp)
        if prev is not None and prev.task_id != sp.task_id:
            self._check_boundary(prev, sp)
        if (
            prev is not None
            and sp.task_id is not None
            and prev.task_id == sp.task_id
            and prev.t is not None
            and sp.t is not None
            and abs(sp.t - prev.t - dt) > 1e-9
        ):
            self._fail("t_step", sp, f"t {prev.t} -> {sp.t}")
        self._win.append(sp)
        if len(self._win) > 4:
            self._win.pop(0)
        self._check_differences()

    def _check_sample(self, sp: _Sample) -> None:
        if sp.task_id is None:
            if np.any(sp.v != 0.0) or np.any(sp.a != 0.0):
                self._fail("hold_not_at_rest", sp, f"v {sp.v.tolist()} a {sp.a.tolist()}")
            return
        tl = self.tasks.get(sp.task_id)
        if tl is None:
            self._fail("unknown_task", sp, "setpoint of a task never sent")
            return
        self.moving_samples += 1
        self.tasks_seen.add(sp.task_id)
        for name, value in (("velocity", sp.v), ("acceleration", sp.a)):
            lim = getattr(tl, name)
            self._ratio(name, value, lim)
            if np.any(np.abs(value) > lim * (1 + LIMIT_RTOL)):
                self._fail(f"reported_{name}", sp, f"{value.tolist()} vs limit {lim.tolist()}")
        tol = 1e-9 * (1 + np.abs(sp.q))
        if tl.position_min is not None and np.any(sp.q < tl.position_min - tol):
            self._fail("position_min", sp, f"{sp.q.tolist()} vs {tl.position_min.tolist()}")
        if tl.position_max is not None and np.any(sp.q > tl.position_max + tol):
            self._fail("position_max", sp, f"{sp.q.tolist()} vs {tl.position_max.tolist()}")

    def _check_boundary(self, prev: _Sample, sp: _Sample) -> None:
        self.boundaries += 1
        if not self.check_endpoints:
            return
        atol = 1e-9 * (1 + np.abs(sp.q))
        if prev.task_id is not None:
            tl = self.tasks.get(prev.task_id)
            if tl is not None and np.any(np.abs(prev.q - tl.last) > atol):
                self._fail(
                    "end_not_last_waypoint", prev, f"{prev.q.tolist()} vs {tl.last.tolist()}"
                )
        if sp.task_id is not None:
            tl = self.tasks.get(sp.task_id)
            if tl is not None and np.any(np.abs(sp.q - tl.first) > atol):
                self._fail(
                    "start_not_first_waypoint", sp, f"{sp.q.tolist()} vs {tl.first.tolist()}"
                )
            if sp.t is None or sp.t < 0 or sp.t > self.dt:
                self._fail("start_t", sp, f"t {sp.t}")

    def _check_differences(self) -> None:
        w = self._win
        dt = self.dt
        q = np.array([s.q for s in w])
        scale = 1.0 + float(np.max(np.abs(q)))
        err_q = 64 * EPS * scale  # rounding in the daemon's evaluation and in JSON
        last = w[-1]
        if len(w) >= 2:
            pair = w[-2:]
            fd_v = (pair[1].q - pair[0].q) / dt
            vb = self._bound(pair, "velocity")
            if vb is not None:
                self._ratio("fd_velocity", fd_v, vb)
                if np.any(np.abs(fd_v) > vb * (1 + LIMIT_RTOL) + 2 * err_q / dt):
                    self._fail("fd_velocity", last, f"dq/dt {fd_v.tolist()} vs {vb.tolist()}")
            jb = self._bound(pair, "jerk")
            ab = self._bound(pair, "acceleration")
            # Continuity of the reported values (at task boundaries above all).
            for name, dx, bound in (
                ("jump_velocity", pair[1].v - pair[0].v, ab),
                ("jump_acceleration", pair[1].a - pair[0].a, jb),
            ):
                if bound is not None and np.any(
                    np.abs(dx) > bound * dt * (1 + 1e-6) + 1e-9 * (1 + bound * dt)
                ):
                    self._fail(name, last, f"step {dx.tolist()} > {(bound * dt).tolist()}")
            if jb is not None:
                mean_v = (pair[0].v + pair[1].v) / 2
                tol = jb * dt * dt / 12 * (1 + 1e-6) + 2 * err_q / dt + 1e-9 * (1 + np.abs(mean_v))
                if np.any(np.abs(fd_v - mean_v) > tol):
                    self._fail(
                        "velocity_vs_positions",
                        last,
                        f"dq/dt {fd_v.tolist()} vs mean v {mean_v.tolist()}",
                    )
                fd_a = (pair[1].v - pair[0].v) / dt
                mean_a = (pair[0].a + pair[1].a) / 2
                tol = jb * dt / 2 * (1 + 1e-6) + 1e-9 * (
                    1 + np.abs(mean_a) + (ab if ab is not None else 0) * dt
                )
                if np.any(np.abs(fd_a - mean_a) > tol):
                    self._fail(
                        "acceleration_vs_velocities",
                        last,
                        f"dv/dt {fd_a.tolist()} vs mean a {mean_a.tolist()}",
                    )
        if len(w) >= 3:
            tri = w[-3:]
            d2 = (tri[2].q - 2 * tri[1].q + tri[0].q) / dt**2
            ab = self._bound(tri, "acceleration")
            if ab is not None:
                self._ratio("fd_acceleration", d2, ab)
                if np.any(np.abs(d2) > ab * (1 + LIMIT_RTOL) + 4 * err_q / dt**2):
                    self._fail("fd_acceleration", last, f"d2q/dt2 {d2.tolist()} vs {ab.tolist()}")
        if len(w) >= 4:
            d3 = (w[3].q - 3 * w[2].q + 3 * w[1].q - w[0].q) / dt**3
            jb = self._bound(w, "jerk")
            if jb is not None:
                self._ratio("fd_jerk", d3, jb)
                if np.any(np.abs(d3) > jb * (1 + LIMIT_RTOL) + 8 * err_q / dt**3):
                    self._fail("fd_jerk", last, f"d3q/dt3 {d3.tolist()} vs {jb.tolist()}")

    @property
    def ok(self) -> bool:
        return not self.violations


def random_task(
    rng: random.Random, task_id: str, start: Sequence[float], *, budget_ms: float = 50.0
) -> dict[str, Any]:
    """A valid random task from ``start`` (shape (N,)): 2..5 waypoints, random limits, weights and method."""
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


# --------------------------------------------------------------------------- daemon handling


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kb(pid: int, key: str) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _group_pids(pgid: int) -> list[int]:
    """Live (non-zombie) processes of process group ``pgid``."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != b"Z":
            out.append(int(name))
    return out


def _group_rss_kb(pgid: int) -> int:
    """Summed VmRSS [kB] of the daemon and its planner workers."""
    return sum(_kb(pid, "VmRSS") or 0 for pid in _group_pids(pgid))


class OwnDaemon:
    """``python -m tjd run`` on a free loopback port, in its own process group. A context manager."""

    def __init__(self, rate_hz: int, workdir: Path, extra_sets: Sequence[str] = ()) -> None:
        self.port = _free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log_path = workdir / "daemon.log"
        sets = [
            f"zenoh.listen=[{self.endpoint}]",
            f"recording.dir={workdir / 'recordings'}",
            "robot=soak",
            f"stream.rate_hz={rate_hz}",
            *extra_sets,
        ]
        cmd = [sys.executable, "-m", "tjd", "run", *[a for s in sets for a in ("--set", s)]]
        env = dict(
            os.environ,
            PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        )
        env.pop("NOTIFY_SOCKET", None)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            cmd,
            cwd=str(ROOT),
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self._closed = False

    def wait_listening(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.proc.returncode}: {self.log_tail()}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"daemon not listening on {self.port}: {self.log_tail()}")

    def log_tail(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-3000:]
        except OSError:
            return ""

    def close(self) -> int | None:
        """SIGTERM (clean stop, MCAP finished), then SIGKILL to whatever is left of the group."""
        if self._closed:
            return self.proc.returncode
        self._closed = True
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
        # Leftover workers: only while the group has members (a pid is not reused
        # as long as a process group of that id exists).
        if self.proc.poll() is None or _group_pids(self.proc.pid):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        self._log.close()
        return self.proc.returncode

    def __enter__(self) -> OwnDaemon:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _wait_ready(client: Any, timeout_s: float = 30.0) -> None:
    if not client.wait_alive(timeout_s):
        raise RuntimeError("daemon liveliness token not seen")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            client.plan(b"x", timeout_s=1.0)
            return
        except Exception:
            time.sleep(0.05)
    raise RuntimeError("daemon plan queryable not reachable")


# --------------------------------------------------------------------------- the soak


def soak(
    client: Any,
    *,
    seconds: float,
    rate_hz: int,
    joints: int,
    seed: int,
    pid: int | None,
    pgid: int | None,
    verbose: bool,
) -> dict[str, Any]:
    """Run the soak against a connected client; returns the summary dict."""
    rng = random.Random(seed)
    period_ns = round(1e9 / rate_hz)
    checker = SetpointChecker(period_ns)
    sps = client.subscribe_setpoints()
    sols = client.subscribe_solutions()
    sts = client.subscribe_status()
    status: dict[str, Any] | None = None
    verdicts: Counter = Counter()
    unexpected: list[str] = []
    rss_peak = rss_first = group_peak = 0
    try:
        # Where is the robot? The daemon's hold position, or anywhere if it never moved.
        try:
            first = sps.get(1.0)
            chain = [float(x) for x in first["position"]]
            checker.feed(first)
            if len(chain) != joints:
                joints = len(chain)
        except queue.Empty:
            chain = [rng.uniform(-30.0, 30.0) for _ in range(joints)]
        t_start = time.monotonic()
        t_end = t_start + seconds
        last_end_ns = 0
        outstanding: str | None = None
        sent_at = 0.0
        n = 0
        pause_until = 0.0
        next_rss = 0.0
        while True:
            now = time.monotonic()
            for sp in sps.drain():
                checker.feed(sp)
            for s in sols.drain():
                if s.get("task_id") != outstanding:
                    unexpected.append(f"Solution for an unknown task: {str(s)[:200]}")
                    continue
                outstanding = None
                if s["status"] in ("optimal", "feasible"):
                    verdicts[s["status"]] += 1
                    last_end_ns = max(
                        last_end_ns, int(s["start_stamp_ns"]) + int(s["duration"] * 1e9)
                    )
                    chain = checker.tasks[s["task_id"]].last.tolist()
                else:
                    code = (s.get("error") or {}).get("code")
                    verdicts[code] += 1
                    if (
                        code != "infeasible"
                    ):  # a valid task from the right start: nothing else is acceptable
                        unexpected.append(f"task {s['task_id']} {s['status']} {s.get('error')}")
            if outstanding is not None and now - sent_at > 10.0:
                unexpected.append(f"no Solution for {outstanding} within 10 s")
                break
            for st in sts.drain():
                status = st
            if now >= next_rss:
                rss = (_kb(pid, "VmRSS") or 0) if pid is not None else 0
                rss_first = rss_first or rss
                rss_peak = max(rss_peak, rss)
                if pgid is not None:
                    group_peak = max(group_peak, _group_rss_kb(pgid))
                next_rss = now + 1.0
                if verbose:
                    lat = (
                        ""
                        if status is None
                        else (
                            f"  misses {status['deadline_misses']}"
                            f"  max lateness {status['max_lateness_us']:.0f} us"
                        )
                    )
                    print(
                        f"  t={now - t_start:6.1f} s  tasks {n}  setpoints {checker.samples}  "
                        f"violations {sum(checker.violations.values())}  VmRSS {rss} kB{lat}",
                        flush=True,
                    )
            if now >= t_end:
                if outstanding is None:
                    break
            elif outstanding is None and now >= pause_until:
                lead_ns = last_end_ns - time.time_ns()
                if lead_ns < 400_000_000:  # keep ~0.4 s queued: back to back, no idle gap
                    task = random_task(rng, f"soak-{seed}-{n}", chain)
                    checker.add_task(task)
                    client.put_task(task)
                    outstanding, sent_at = task["id"], now
                    n += 1
                    if rng.random() < 0.08:  # now and then let it go idle: hold -> move boundaries
                        pause_until = now + max(0.0, lead_ns / 1e9) + 0.6
            time.sleep(0.005)
        # Let the last task finish and a few hold samples follow.
        deadline = time.monotonic() + 30.0
        holds = 0
        while time.monotonic() < deadline and (
            time.time_ns() < last_end_ns + 50_000_000 or holds < 10
        ):
            try:
                sp = sps.get(1.0)
            except queue.Empty:
                break
            checker.feed(sp)
            holds = holds + 1 if sp["task_id"] is None else 0
        for sp in sps.drain():
            checker.feed(sp)
        latest = sts.drain()  # the newest Status, after the end
        if latest:
            status = latest[-1]
        else:
            try:
                status = sts.get(3.0)
            except queue.Empty:
                pass
        hwm = _kb(pid, "VmHWM") if pid is not None else None
        rss_last = _kb(pid, "VmRSS") if pid is not None else None
        elapsed = time.monotonic() - t_start
    finally:
        sps.close()
        sols.close()
        sts.close()
    return {
        "seconds": round(elapsed, 2),
        "rate_hz": rate_hz,
        "tasks_sent": n,
        "verdicts": dict(verdicts),
        "tasks_executed": len(checker.tasks_seen),
        "setpoints_checked": checker.samples,
        "moving_setpoints": checker.moving_samples,
        "task_boundaries": checker.boundaries,
        "seq_gaps": checker.seq_gaps,
        "violations": dict(checker.violations),
        "violation_examples": checker.examples,
        "unexpected": unexpected[:MAX_EXAMPLES],
        "peak_ratio_to_limit": {k: round(v, 6) for k, v in checker.peak_ratio.items()},
        "daemon_rss_kb": {
            "first": rss_first or None,
            "last": rss_last,
            "peak_sampled": rss_peak or None,
            "VmHWM": hwm,
            "group_peak_sampled": group_peak or None,
        },
        "daemon_status": None
        if status is None
        else {
            k: status.get(k)
            for k in (
                "tasks_received",
                "tasks_rejected",
                "setpoints_published",
                "deadline_misses",
                "max_lateness_us",
                "recording_dropped",
                "planner_restarts",
            )
        },
        "ok": checker.ok and not unexpected and checker.moving_samples > 0,
    }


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
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    for ex in s["violation_examples"] + s["unexpected"]:
        lines.append(f"  ! {ex}")
    lines.append("RESULT: " + ("PASS" if s["ok"] else "FAIL"))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit code."""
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
    p.add_argument("--json", action="store_true", help="also print the summary as one JSON line")
    p.add_argument("-v", "--verbose", action="store_true", help="progress every second")
    args = p.parse_args(argv)
    seconds = 600.0 if args.long else args.seconds
    from tjd.client import Client

    with tempfile.TemporaryDirectory(prefix="tjd-soak-") as tmp:
        daemon: OwnDaemon | None = None
        try:
            if args.connect:
                endpoint, robot, pid, pgid = args.connect, args.robot or "arm", args.pid, None
            else:
                daemon = OwnDaemon(args.rate, Path(tmp), args.sets)
                daemon.wait_listening()
                endpoint, robot, pid, pgid = (
                    daemon.endpoint,
                    "soak",
                    daemon.proc.pid,
                    daemon.proc.pid,
                )
            client = Client(endpoint, robot=robot, config_file=args.zenoh_config)
            try:
                _wait_ready(client)
                print(
                    f"soak: {seconds:g} s of random tasks on {endpoint} (tjd/{robot}), seed {args.seed}",
                    flush=True,
                )
                summary = soak(
                    client,
                    seconds=seconds,
                    rate_hz=args.rate,
                    joints=args.joints,
                    seed=args.seed,
                    pid=pid,
                    pgid=pgid,
                    verbose=args.verbose or args.long,
                )
            finally:
                client.close()
        except Exception as exc:
            print(f"soak: cannot run: {type(exc).__name__}: {exc}", file=sys.stderr)
            if daemon is not None:
                print(daemon.log_tail(), file=sys.stderr)
            return 2
        finally:
            rc = daemon.close() if daemon is not None else None
        if daemon is not None:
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
