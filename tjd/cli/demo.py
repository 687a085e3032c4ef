"""``tjd demo``: the whole loop on the embedded default, in well under a minute.

Starts a real daemon process, plans the paper's task over Zenoh at two
weight ratios, executes it (forward at 0.02, back at 0.3), collects the
setpoint stream, stops the daemon, replays its MCAP recording and prints a
summary; with matplotlib it also writes a figure like the paper's Fig. 2.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

from ..config.loader import load_config
from ..core.solution import Solution, SolutionStatus
from ..core.task import Task
from ..core.taskfile import read_task_file
from ..errors import ConfigError
from ..resources import config_path

__all__ = [
    "HELP",
    "LATE_FRACTION_MAX",
    "StreamVerdict",
    "add_arguments",
    "demo_tasks",
    "judge_stream",
    "main",
]

HELP = (
    "run the daemon on the embedded default: "
    "plan, execute, stream, record and replay the paper's task"
)

DEFAULT_ENDPOINT_PORT = 7447


QUICK_SPEEDUP = 4.0
#: More than this fraction of setpoints over half a period late and the demo says the stream
#: was late.
LATE_FRACTION_MAX = 0.001


@dataclass(frozen=True)
class StreamVerdict:
    """The demo's judgement of its own stream, from the daemon's final Status.

    ``late``: setpoints published more than half a period after their
    deadline, of ``published``; ``ok`` when at most ``LATE_FRACTION_MAX`` of
    them; ``message``: what it means, for people.
    """

    ok: bool
    late: int
    published: int
    p99_us: float | None
    max_us: float | None
    policy: str | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def judge_stream(status: Mapping[str, Any], rate_hz: float) -> StreamVerdict:
    """Judge the stream by the daemon's own count of late setpoints (Status
    ``deadline_misses``)."""
    late = int(status.get("deadline_misses") or 0)
    published = int(status.get("setpoints_published") or 0)
    since = (status.get("lateness_us") or {}).get("since_start") or {}
    p99, worst = since.get("p99_us"), status.get("max_lateness_us")
    sched = status.get("scheduling") or {}
    policy = sched.get("policy")
    half_ms = 500.0 / rate_hz
    if published == 0:
        return StreamVerdict(
            False,
            late,
            0,
            p99,
            worst,
            policy,
            "no setpoints were published: the stream did not run",
        )
    fraction = late / published
    if fraction <= LATE_FRACTION_MAX:
        return StreamVerdict(
            True,
            late,
            published,
            p99,
            worst,
            policy,
            f"{late} of {published} setpoints more than half a period ({half_ms:g} ms) late: "
            "on time",
        )
    if policy == "SCHED_FIFO":
        why = (
            "the stream ran SCHED_FIFO, so the machine is overloaded (other processes, stolen "
            "virtual CPUs, or the daemon's own threads holding Python's interpreter lock): a "
            "controller at this rate would miss these cycles here"
        )
        if sched.get("publisher") == "thread":
            # Measured (tools/bench_daemon.py, README): under plan load the thread missed
            # about 1 % at 1 kHz where the publisher process missed none.
            why += (
                "; stream.publisher: process (and stream.cpu_latency_us: 0, as root) keeps the "
                "daemon's other threads off the setpoint path"
            )
    else:
        why = (
            f"the stream ran {policy or 'without real-time scheduling'} "
            f"({sched.get('reason', 'reason unknown')}): real-time scheduling is unavailable, so "
            "other load on the machine delays it; allow SCHED_FIFO (root, CAP_SYS_NICE or "
            "LimitRTPRIO=) or unload the machine"
        )
    return StreamVerdict(
        False,
        late,
        published,
        p99,
        worst,
        policy,
        f"LATE: {late} of {published} setpoints ({100 * fraction:.2f} %, more than "
        f"{100 * LATE_FRACTION_MAX:g} %) were published more than half a period ({half_ms:g} ms) "
        f"late, p99 {p99} us, max {worst} us; {why}",
    )


def demo_tasks(quick: bool) -> list[tuple[float, dict[str, Any]]]:
    """(K_J/K_T, task): the paper's task forward at 0.02 and back at 0.3.

    ``quick`` runs the same motions ``QUICK_SPEEDUP`` times faster: by the
    scaling law, limits times c, c^2, c^3 and the jerk weight divided by c^4
    give exactly the paper's optimal trajectories on a time axis shrunk by c.
    """

    base = read_task_file(config_path("paper-3dof.yaml"))
    base.pop("budget_ms", None)
    c = QUICK_SPEEDUP if quick else 1.0
    lim = base["limits"]
    lim["velocity"] = [c * v for v in lim["velocity"]]
    lim["acceleration"] = [c**2 * a for a in lim["acceleration"]]
    lim["jerk"] = [c**3 * j for j in lim["jerk"]]
    base["min_interval"] = base["min_interval"] / c
    out = []
    for ratio, name, reverse in (
        (0.02, "paper-forward-0.02", False),
        (0.3, "paper-back-0.3", True),
    ):
        task = copy.deepcopy(base)
        task.update(
            id=name + ("-quick" if quick else ""), weights={"time": 1.0, "jerk": ratio / c**4}
        )
        if reverse:
            task["waypoints"] = list(reversed(base["waypoints"]))
        out.append((ratio, task))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="4x faster motions (limits scaled); for tests"
    )
    parser.add_argument(
        "--dir", default="recordings", help="recording directory (default: ./%(default)s)"
    )
    parser.add_argument(
        "--plot",
        default="tjd-demo.png",
        help="figure to write when matplotlib is installed (default: %(default)s); '' for none",
    )
    parser.add_argument(
        "--rate-hz", type=float, default=500.0, help="setpoint rate (default: %(default)s)"
    )
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="give up after this many seconds"
    )


def _endpoint() -> str:
    """The embedded default endpoint, or a free loopback port if 7447 is taken."""
    for port in (DEFAULT_ENDPOINT_PORT, 0):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return f"tcp/127.0.0.1:{s.getsockname()[1]}"
    raise RuntimeError("no free loopback port")


def _wait_listening(endpoint: str, proc: subprocess.Popen, timeout_s: float) -> bool:
    """Poll until the daemon accepts TCP connections on ``endpoint``."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection((host, int(port)), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def _stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def _daemon_sets(endpoint: str, rec_dir: Path, args: argparse.Namespace) -> list[str]:
    """The demo daemon's config overrides; a budget no solve runs out of (results must not
    depend on speed)."""
    return [
        f"zenoh.listen=[{endpoint}]",
        f"recording.dir={rec_dir}",
        f"stream.rate_hz={args.rate_hz:g}",
        "planner.budget_ms=5000",
        "planner.max_budget_ms=5000",
    ]


def _check_args(args: argparse.Namespace) -> str | None:
    """What is wrong with the arguments, before any process starts (None: nothing)."""

    try:
        load_config(None, _daemon_sets("tcp/127.0.0.1:7447", Path(args.dir).resolve(), args))
    except ConfigError as exc:
        return f"--rate-hz: {exc}"
    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        parent = str(Path(args.plot).resolve().parent)
        return f"--plot {args.plot!r}: directory {parent!r} does not exist"
    try:
        Path(args.dir).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"--dir {args.dir!r}: cannot create the recording directory: {exc.strerror or exc}"
    if not os.access(args.dir, os.W_OK):
        return f"--dir {args.dir!r}: the recording directory is not writable"
    return None


def main(args: argparse.Namespace) -> int:
    started = time.monotonic()
    if problem := _check_args(args):
        print(f"tjd demo: {problem}", file=sys.stderr)
        return 2
    endpoint = _endpoint()
    rec_dir = Path(args.dir).resolve()
    before = set(rec_dir.glob("*.mcap"))
    # The daemon's log goes with the demo's output (one file, overwritten by the next run).
    with open(rec_dir / "tjd-demo-daemon.log", "wb") as log:
        print(f"tjd demo: starting the daemon on {endpoint} (log: {log.name})")
        env = dict(os.environ)
        env.pop("NOTIFY_SOCKET", None)
        sets = (x for kv in _daemon_sets(endpoint, rec_dir, args) for x in ("--set", kv))
        proc = subprocess.Popen(
            [sys.executable, "-m", "tjd", "run", *sets],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
        )
        try:
            if not _wait_listening(endpoint, proc, 20.0):
                print(
                    f"tjd demo: the daemon did not start listening on {endpoint}; see {log.name}",
                    file=sys.stderr,
                )
                return 1
            session = _run_session(endpoint, args, started)
            if isinstance(session, int):
                return session
            exit_code = _stop(proc)
            stop_s = time.monotonic()
            summary = _summary(session, endpoint, proc.pid, args.rate_hz, exit_code)
            _finish(summary, session, sorted(set(rec_dir.glob("*.mcap")) - before), args.plot)
            _print_summary(summary)
            ok = exit_code == 0 and summary["seq_gaps"] == 0 and summary["replay_exit"] == 0
            rc = 0 if ok else 1
            print(f"tjd demo: {_verdict_word(rc, summary)} in {stop_s - started:.1f} s")
            return rc
        finally:
            _stop(proc)


@dataclass
class _Session:
    """What the demo's client saw: the plans, the executions, the setpoints and Statuses."""

    ratios: tuple[float, ...]
    tasks: tuple[dict[str, Any], ...]
    planned: list[dict[str, Any]]
    executed: list[dict[str, Any]]
    received: list[dict[str, Any]]
    statuses: list[dict[str, Any]]


def _run_session(endpoint: str, args: argparse.Namespace, started: float) -> _Session | int:
    """Plan and execute the demo's tasks, then wait for the motion to end; the session, or the
    exit code when it failed (said on stderr)."""
    from ..client import Client

    ratios, tasks = zip(*demo_tasks(args.quick), strict=True)
    with Client(endpoint) as client:
        if not client.wait_alive(15.0):
            print("tjd demo: the daemon did not come up; see its log", file=sys.stderr)
            return 1
        status_sub = client.subscribe_status()
        setpoints = client.subscribe_setpoints()
        planned = [client.plan(t, timeout_s=15.0) for t in tasks]
        executed = [client.execute(t, timeout_s=15.0) for t in tasks]
        for sol in executed:
            if sol["status"] not in (SolutionStatus.OPTIMAL, SolutionStatus.FEASIBLE):
                print(
                    f"tjd demo: task {sol['task_id']} was {sol['status']}: {sol['error']}",
                    file=sys.stderr,
                )
                return 1
        end_ns = executed[-1]["start_stamp_ns"] + int(executed[-1]["duration"] * 1e9)
        # Wait for the motion to finish plus a few held samples.
        while time.time_ns() < end_ns + 200_000_000:
            if time.monotonic() - started > args.timeout:
                print("tjd demo: timed out waiting for the motion", file=sys.stderr)
                return 1
            time.sleep(0.05)
        time.sleep(0.2)
        received = setpoints.drain()
        statuses = status_sub.drain()
        setpoints.close()
        status_sub.close()
    return _Session(ratios, tasks, planned, executed, received, statuses)


def _summary(
    s: _Session, endpoint: str, pid: int, rate_hz: float, exit_code: int | None
) -> dict[str, Any]:
    """The demo's summary of a session, before its replay and figure."""

    rows = []
    for plan_msg, exec_msg, task, ratio in zip(
        s.planned, s.executed, s.tasks, s.ratios, strict=True
    ):
        rows.append(
            {
                "task_id": exec_msg["task_id"],
                "ratio": ratio,
                "status": exec_msg["status"],
                "duration_s": exec_msg["duration"],
                "objective": exec_msg["objective"],
                "solve_ms": plan_msg["solve_ms"],
                "peak": exec_msg["peak"],
                "limits": Task.from_dict(task).limits.to_dict(),
            }
        )
    last_status = s.statuses[-1] if s.statuses else {}
    return {
        "endpoint": endpoint,
        "daemon_pid": pid,
        "tasks": rows,
        "motion_s": sum(e["duration"] for e in s.executed),
        "stream": judge_stream(last_status, rate_hz).to_dict(),
        "setpoints_received": len(s.received),
        "setpoints_moving": sum(1 for sp in s.received if sp["task_id"] is not None),
        "seq_gaps": sum(1 for a, b in pairwise(sp["seq"] for sp in s.received) if b != a + 1),
        "deadline_misses": last_status.get("deadline_misses"),
        "max_lateness_us": last_status.get("max_lateness_us"),
        "daemon_exit": exit_code,
    }


def _finish(summary: dict[str, Any], s: _Session, new_files: list[Path], plot: str) -> None:
    """Replay the session's recordings and draw its figure: ``summary``'s last entries."""

    summary["recordings"] = [str(p) for p in new_files]
    replay = (
        subprocess.run(
            [sys.executable, "-m", "tjd", "replay", "--json", *map(str, new_files)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        if new_files
        else None
    )
    summary["replay_exit"] = None if replay is None else replay.returncode
    if replay is not None and replay.returncode != 0:
        print(replay.stdout + replay.stderr, file=sys.stderr)
    figure = None
    if plot:
        try:
            from ..plotting import PlotUnavailable, plot_solution

            pairs = [
                (Solution.from_dict(e), Task.from_dict(t))
                for e, t in zip(s.executed, s.tasks, strict=True)
            ]
            figure = str(plot_solution(pairs, plot, unit="deg"))  # the paper's task is in degrees
        except PlotUnavailable as exc:
            figure = f"(skipped: {exc})"
    summary["figure"] = figure


def _verdict_word(rc: int, summary: Mapping[str, Any]) -> str:
    # A late stream is said, not failed: the loop worked, the machine could not keep the rate.
    if rc:
        return "FAILED"
    return "OK" if summary["stream"]["ok"] else "LATE STREAM (everything else OK)"


def _print_summary(s: dict[str, Any]) -> None:
    print()
    print(
        f"{'task':<24} {'K_J/K_T':>8} {'status':>8} {'T [s]':>8} {'objective':>10} "
        f"{'solve ms':>9}   peak/limit (v, a, j) per joint"
    )
    for t in s["tasks"]:
        lim, peak = t["limits"], t["peak"]
        ratios = []
        for j in range(len(lim["velocity"])):
            parts = [
                peak["velocity"][j] / lim["velocity"][j],
                peak["acceleration"][j] / lim["acceleration"][j],
            ]
            if "jerk" in lim:
                parts.append(peak["jerk"][j] / lim["jerk"][j])
            ratios.append("/".join(f"{100 * r:.0f}%" for r in parts))
        print(
            f"{t['task_id']:<24} {t['ratio']:>8g} {t['status']:>8} {t['duration_s']:>8.3f} "
            f"{t['objective']:>10.4f} {t['solve_ms']:>9.2f}   {'  '.join(ratios)}"
        )
    print()
    print(
        f"setpoints received: {s['setpoints_received']} ({s['setpoints_moving']} while moving, "
        f"{s['motion_s']:.3f} s of motion), seq gaps: {s['seq_gaps']}"
    )
    print(f"deadline misses: {s['deadline_misses']}, max lateness: {s['max_lateness_us']} us")
    print(f"stream: {s['stream']['message']}")
    print(f"daemon exit code: {s['daemon_exit']}")
    for path in s["recordings"]:
        print(f"recording: {path}")
    verdict = {0: "clean (no regression)", 1: "REGRESSION", 2: "unreadable", None: "no recording"}[
        s["replay_exit"]
    ]
    print(f"replay: {verdict}")
    if s["figure"]:
        print(f"figure: {s['figure']}")
    print("summary json: " + json.dumps({k: v for k, v in s.items() if k != "tasks"}))
