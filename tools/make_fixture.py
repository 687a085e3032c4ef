#!/usr/bin/env python3
"""Make the committed MCAP fixtures in tests/data/ (replayed in CI by ``tjd replay``).

By default this runs real daemons (``python -m tjd run``) on a free loopback
port and talks to them with :class:`tjd.client.Client`:

- session ``paper-3dof``: the paper's 3-DOF task at several jerk weights,
  executed back and forth, random 3-joint tasks chained onto it, invalid
  tasks (invalid_value, invalid_task, unreadable bytes, a JSON array), a
  start mismatch, a ``replace`` sent while the arm moves, and plan queries
  (random tasks up to N=7, M=50);
- session ``random-7dof``: executed random 7-joint tasks, the largest with
  M=50 waypoints.

Each session's recording is copied to ``tests/data/<session>.mcap`` and
replayed at once (``tjd.replay``); the script fails unless that replay is
clean. ``--direct`` builds the same sessions without a daemon, by calling
the planner and the Recorder directly (no setpoints, no replace hand-over).

    .venv/bin/python tools/make_fixture.py            # daemon sessions
    .venv/bin/python tools/make_fixture.py --direct   # planner + Recorder only
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import OK_STATUSES, ROOT, DaemonHarness

from tjd.core.planner import plan_payload
from tjd.recording import Recorder, read_recording, recording_files
from tjd.replay import defaults_from_config_text, replay_paths

PAPER_WAYPOINTS = [[120, -10, 0], [90, 60, -20], [45, 40, 30], [0, 100, 70]]
PAPER_LIMITS = {
    "velocity": [100, 95, 100],
    "acceleration": [70, 75, 75],
    "jerk": [400, 400, 400],
    "position_min": [-170, -120, -170],
    "position_max": [170, 120, 170],
}
JOINTS3 = ["j1", "j2", "j3"]
BUDGET_MS = 1500  # generous: the fixture's tasks converge (status optimal) ...
BIG_BUDGET_MS = 400  # ... except the M=50 one, cut by its budget on purpose (status feasible)
MAX_FIXTURE_BYTES = 1 << 20
REPLAY_BUDGET_SCALE = 3.0  # as tests/replay/test_replay.py replays the fixtures
REPLAY_FEASIBLE_RTOL = 0.05


def paper_task(tid: str, jerk_weight: float, reverse: bool = False) -> dict[str, Any]:
    wp = PAPER_WAYPOINTS[::-1] if reverse else PAPER_WAYPOINTS
    return {
        "id": tid,
        "joints": JOINTS3,
        "waypoints": [list(map(float, w)) for w in wp],
        "limits": PAPER_LIMITS,
        "weights": {"time": 1.0, "jerk": jerk_weight},
        "min_interval": 0.05,
        "budget_ms": BUDGET_MS,
    }


def random_task(
    rng: np.random.Generator,
    tid: str,
    n: int,
    m: int,
    start: list[float] | None,
    budget_ms: float = BUDGET_MS,
) -> dict[str, Any]:
    """A random but sane task: bounded steps between waypoints, within +-150."""
    first = np.asarray(start, dtype=float) if start is not None else rng.uniform(-60, 60, n)
    steps = rng.uniform(-40, 40, (m - 1, n))
    wp = np.clip(first + np.cumsum(steps, axis=0), -150, 150)
    waypoints = np.vstack([first, wp]).round(3)
    waypoints[0] = first  # exact: the daemon checks the start position
    return {
        "id": tid,
        "joints": [f"j{k + 1}" for k in range(n)],
        "waypoints": waypoints.tolist(),
        "limits": {
            "velocity": rng.uniform(60, 120, n).round(1).tolist(),
            "acceleration": rng.uniform(60, 150, n).round(1).tolist(),
            "jerk": rng.uniform(300, 900, n).round(1).tolist(),
        },
        "weights": {"time": 1.0, "jerk": float(rng.choice([0.0, 0.01, 0.05, 0.2]))},
        "budget_ms": budget_ms,
    }


def invalid_tasks() -> list[Any]:
    bad_limit = paper_task("invalid-negative-velocity", 0.02)
    bad_limit["limits"] = dict(PAPER_LIMITS, velocity=[100, -5, 100])
    unknown_key = dict(paper_task("invalid-unknown-key", 0.02), speed="fast")
    return [bad_limit, unknown_key, b'{"id": "broken", "joints": [', b"[1, 2, 3]"]


# --------------------------------------------------------------------------- daemon sessions


#: The daemon's config in a fixture session (the harness adds zenoh.listen and recording.dir).
DAEMON_CONFIG = {
    "zenoh": {"mode": "peer", "multicast_scouting": False},
    "planner": {"budget_ms": BUDGET_MS, "max_budget_ms": 5000},
    "stream": {"rate_hz": 100, "queue_max": 32, "handover_s": 0.5},
    # every 20th setpoint: a few per second keep the fixture small
    "recording": {"flush_seconds": 0.2, "setpoint_every": 20},
}


def _stop(d: DaemonHarness) -> list[Path]:
    """Stop the daemon (SIGTERM); its recording files. Raises RuntimeError unless it exited 0."""
    rc = d.close()
    if rc != 0:
        raise RuntimeError(f"daemon exit code {rc}; see {d.log_path}")
    return recording_files(d.recdir)


def _expect(sol: dict[str, Any], status: str | tuple[str, ...], what: str) -> None:
    want = (status,) if isinstance(status, str) else status
    if sol.get("status") not in want:
        raise RuntimeError(f"{what}: expected {want}, got {sol.get('status')} {sol.get('error')}")
    err = sol.get("error") or {}
    print(
        f"  {what:<34} {sol['status']:<10} {err.get('code') or ''} "
        f"{'' if sol.get('objective') is None else round(sol['objective'], 4)}"
    )


def session_paper_daemon(workdir: Path, rng: np.random.Generator) -> list[Path]:
    with DaemonHarness(workdir, config=DAEMON_CONFIG) as d:
        c = d.connect(plan_probe=False)  # a probe would be recorded
        position = None
        for i, (w, rev) in enumerate([(0.02, False), (0.1, True), (0.5, False), (0.0, True)]):
            sol = c.execute(paper_task(f"paper-w{w:g}-{i}", w, reverse=rev), timeout_s=30)
            _expect(sol, "optimal", f"paper task, jerk weight {w:g}")
            position = PAPER_WAYPOINTS[0] if rev else PAPER_WAYPOINTS[-1]
        for i, m in enumerate((3, 5, 6)):
            task = random_task(rng, f"random-3dof-{i}", 3, m, position)
            sol = c.execute(task, timeout_s=30)
            _expect(sol, OK_STATUSES, f"random N=3 M={m}")
            position = task["waypoints"][-1]
        for item in invalid_tasks():
            if isinstance(item, bytes):
                c.put_task(item)
                print(f"  unreadable payload {item[:20]!r} sent")
            else:
                sol = c.execute(item, timeout_s=30)
                _expect(sol, "rejected", item["id"])
        far = paper_task("start-mismatch", 0.02)  # the arm is not at its first waypoint
        _expect(c.execute(far, timeout_s=30), "rejected", "start mismatch")
        # a long motion, then a replace while it runs: re-planned from the moving state
        long_task = random_task(rng, "long-before-replace", 3, 6, position)
        _expect(c.execute(long_task, timeout_s=30), OK_STATUSES, "long motion")
        time.sleep(0.8)
        repl = random_task(rng, "replace-while-moving", 3, 3, position)
        repl["mode"] = "replace"
        _expect(c.execute(repl, timeout_s=30), OK_STATUSES, "replace while moving")
        # plan queries: bigger random tasks (recorded when the daemon records queries)
        for n, m in ((7, 12), (5, 20), (7, 50)):
            budget = BIG_BUDGET_MS if m >= 50 else BUDGET_MS
            sol = c.plan(random_task(rng, f"query-{n}x{m}", n, m, None, budget), timeout_s=30)
            _expect(sol, OK_STATUSES, f"plan query N={n} M={m}")
        time.sleep(0.5)  # a few status messages and setpoints of the replaced motion
        return _stop(d)


def session_7dof_daemon(workdir: Path, rng: np.random.Generator) -> list[Path]:
    with DaemonHarness(workdir, config=DAEMON_CONFIG) as d:
        c = d.connect(plan_probe=False)  # a probe would be recorded
        position = None
        for i, m in enumerate((4, 10, 50)):
            budget = BIG_BUDGET_MS if m >= 50 else BUDGET_MS
            task = random_task(rng, f"random-7dof-{i}-m{m}", 7, m, position, budget)
            sol = c.execute(task, timeout_s=60)
            _expect(sol, OK_STATUSES, f"random N=7 M={m}")
            position = task["waypoints"][-1]
        time.sleep(0.3)
        return _stop(d)


# --------------------------------------------------------------------------- direct sessions


def _direct(workdir: Path, items: list[Any]) -> list[Path]:
    """Plan ``items`` (task dicts or raw bytes) and record them as the daemon would."""
    config = json.dumps({"planner": {"budget_ms": BUDGET_MS, "max_budget_ms": 5000}})
    defaults = defaults_from_config_text(config)
    recdir = workdir / "recordings"
    with Recorder(
        recdir, metadata={"config": config, "mode": "direct (make_fixture --direct)"}
    ) as rec:
        for item in items:
            now = time.time_ns()
            if isinstance(item, bytes):
                sol = plan_payload(item, defaults)
                rec.record_rejected(item, sol.error, key="tjd/arm/task", log_time_ns=now)
            else:
                rec.record("/tjd/task", item, log_time_ns=now)
                sol = plan_payload(item, defaults)
            rec.record("/tjd/solution", sol.to_dict(), log_time_ns=time.time_ns())
            print(f"  {item.get('id') if isinstance(item, dict) else item[:20]!s:<34} {sol.status}")
    return recording_files(recdir)


def session_paper_direct(workdir: Path, rng: np.random.Generator) -> list[Path]:
    items: list[Any] = []
    for i, (w, rev) in enumerate([(0.02, False), (0.1, True), (0.5, False), (0.0, True)]):
        items.append(paper_task(f"paper-w{w:g}-{i}", w, reverse=rev))
    position = PAPER_WAYPOINTS[0]
    for i, m in enumerate((3, 5, 6)):
        items.append(random_task(rng, f"random-3dof-{i}", 3, m, position))
        position = items[-1]["waypoints"][-1]
    items += invalid_tasks()
    # a replace as the daemon records it: from a moving state 0.8 s into a motion
    long_task = random_task(rng, "long-before-replace", 3, 6, position)
    items.append(long_task)
    traj = plan_payload(long_task).trajectory()
    p, v, a = traj.evaluate(0.8)
    repl = random_task(rng, "replace-while-moving", 3, 3, p.tolist())
    repl.update(mode="replace", start={"velocity": v.tolist(), "acceleration": a.tolist()})
    items.append(repl)
    for n, m in ((7, 12), (5, 20), (7, 50)):
        items.append(
            random_task(rng, f"query-{n}x{m}", n, m, None, BIG_BUDGET_MS if m >= 50 else BUDGET_MS)
        )
    return _direct(workdir, items)


def session_7dof_direct(workdir: Path, rng: np.random.Generator) -> list[Path]:
    items: list[Any] = []
    position = None
    for i, m in enumerate((4, 10, 50)):
        items.append(
            random_task(
                rng,
                f"random-7dof-{i}-m{m}",
                7,
                m,
                position,
                BIG_BUDGET_MS if m >= 50 else BUDGET_MS,
            )
        )
        position = items[-1]["waypoints"][-1]
    return _direct(workdir, items)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--direct", action="store_true", help="no daemon: call the planner and Recorder directly"
    )
    ap.add_argument(
        "--out", default=str(ROOT / "tests" / "data"), help="output directory (tests/data)"
    )
    ap.add_argument("--seed", type=int, default=20261212)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    sessions = (
        [("paper-3dof", session_paper_direct), ("random-7dof", session_7dof_direct)]
        if args.direct
        else [("paper-3dof", session_paper_daemon), ("random-7dof", session_7dof_daemon)]
    )
    status = 0
    for name, make in sessions:
        print(f"session {name} ({'direct' if args.direct else 'daemon'}):")
        with tempfile.TemporaryDirectory(prefix=f"tjd-fixture-{name}-") as tmp:
            files = make(Path(tmp), rng)
            if not files:
                raise RuntimeError(f"session {name}: no recording written")
            for old in out.glob(f"{name}*.mcap"):
                old.unlink()
            targets = []
            for k, f in enumerate(files):
                target = out / (f"{name}.mcap" if len(files) == 1 else f"{name}-{k:03d}.mcap")
                shutil.copyfile(f, target)
                targets.append(target)
        for t in targets:
            rec = read_recording(t)
            size = t.stat().st_size
            print(
                f"  -> {t.relative_to(ROOT) if t.is_relative_to(ROOT) else t}: {size} bytes, "
                f"{len(rec.messages)} messages {rec.topic_counts()}"
            )
            if size > MAX_FIXTURE_BYTES or rec.recovered:
                print(f"  !! {t} is too large or not finished", file=sys.stderr)
                status = 1
        # the M=50 task is cut by its budget: give the replay the slack CI needs too
        report = replay_paths(
            targets, budget_scale=REPLAY_BUDGET_SCALE, feasible_rtol=REPLAY_FEASIBLE_RTOL
        )
        print("\n".join("     " + line for line in report.format_table().splitlines()))
        if report.exit_code != 0:
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
