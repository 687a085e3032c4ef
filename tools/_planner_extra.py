"""Issue 9's targets 5 and 6 for tools/bench_planner.py: re-plans from a moving state,
replay of the committed fixtures, determinism in one process and across processes, and
the wall time of a one-shot ``tjd plan``.

Each ``*_section`` function prints its tables and returns what the Targets table
needs; :func:`extra_targets` turns those into its rows (name, goal, measured, ok).
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from collections import Counter, defaultdict, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from _common import ROOT, table
from _planner_cases import (
    PAPER,
    TABLE3_RATIOS,
    TARGET_M_MS,
    TARGET_PAPER_MS,
    Timing,
    paper_task,
    random_task,
    time_plan,
)

import tjd
from tjd.core.planner import plan_payload
from tjd.core.solution import Solution
from tjd.core.task import Task, TaskDefaults

__all__ = [
    "Extra",
    "determinism_section",
    "extra_targets",
    "moving_section",
    "oneshot_section",
    "replay_section",
]

#: The moving start of tests/core/test_planner.py::test_replan_from_a_moving_state.
PAPER_MOVING_START = {"velocity": [-20.0, 30.0, -10.0], "acceleration": [5.0, -10.0, 3.0]}
#: Start velocity / acceleration of the random moving tasks: uniform in +- this share of the limits.
MOVING_SHARE = 0.3
MOVING_M = (50, 200)
FIXTURES = ROOT / "tests" / "data"
TARGET_ONESHOT_S = 1.5
_SCALING_DEFAULTS = TaskDefaults(max_budget_ms=300_000.0, max_waypoints=1000)


@dataclass
class Extra:
    """What the new sections measured (None: not run)."""

    moving_paper: Timing | None = None
    moving_m: dict[int, list[Timing]] = field(default_factory=dict)
    replay: dict | None = None
    determinism: dict | None = None
    oneshot_s: list[float] | None = None


# --------------------------------------------------------------------------- moving state


def moving_paper_task(ratio: float = 0.02) -> Task:
    """The paper task from the moving state of the planner test, ending at rest."""
    data = dict(PAPER, weights={"time": 1.0, "jerk": ratio}, start=PAPER_MOVING_START)
    return Task.from_dict({**data, "id": f"paper-moving-{ratio:g}"})


def moving_random_task(n_joints: int, n_waypoints: int, seed: int, budget_ms: float) -> Task:
    """:func:`random_task` from a seeded moving start (+- MOVING_SHARE x the limits), at rest
    at the end."""
    base = random_task(n_joints, n_waypoints, seed, budget_ms)
    rng = np.random.default_rng([seed, n_joints, n_waypoints, 1])
    share = rng.uniform(-MOVING_SHARE, MOVING_SHARE, size=(2, n_joints))
    data = base.to_dict()
    data["id"] += "-moving"
    data["start"] = {
        "velocity": (share[0] * base.limits.velocity).round(4).tolist(),
        "acceleration": (share[1] * base.limits.acceleration).round(4).tolist(),
    }
    defaults = TaskDefaults(
        max_budget_ms=max(budget_ms, 10_000.0), max_waypoints=max(1000, n_waypoints)
    )
    return Task.from_dict(data, defaults)


def _moving_row(case: str, rest: Timing, moving: Timing) -> list[object]:
    ms, sol = moving, moving.solution
    return [
        *(case, ms.repeats, f"{rest.median_ms:.2f}", f"{ms.median_ms:.2f}"),
        *(f"{ms.median_ms / rest.median_ms:.2f}", rest.solution.status, sol.status),
        *(rest.solution.iterations, sol.iterations, f"{sol.objective:.6f}"),
    ]


def moving_section(
    extra: Extra, paper_repeats: int, repeats: int, m_values: Sequence[int], seeds: int
) -> None:
    """The paper task and N = 7 random tasks from a moving start, rest to rest beside them."""
    print("## Re-plans from a moving state (as replace does), rest to rest side by side\n")
    print(
        f"paper task: start velocity {PAPER_MOVING_START['velocity']}, acceleration "
        f"{PAPER_MOVING_START['acceleration']}; random N = 7: start velocity and acceleration "
        f"uniform in +-{MOVING_SHARE:g} x the limits (seeded), end at rest; budget no cut\n"
    )
    rows = []
    rest = time_plan(paper_task(0.02), "sqp", paper_repeats)
    extra.moving_paper = time_plan(moving_paper_task(0.02), "sqp", paper_repeats)
    rows.append(_moving_row("moving paper task", rest, extra.moving_paper))
    for m in m_values:
        extra.moving_m[m] = []
        for seed in range(seeds):
            rest = time_plan(random_task(7, m, seed, 300_000.0), "sqp", repeats)
            moving = time_plan(moving_random_task(7, m, seed, 300_000.0), "sqp", repeats)
            extra.moving_m[m].append(moving)
            rows.append(_moving_row(f"moving N=7 M={m} seed {seed}", rest, moving))
        sys.stdout.flush()
        print(f"  measured moving M={m}", file=sys.stderr, flush=True)
    headers = ["case", "repeats", "rest ms", "moving ms", "moving / rest", "rest status"]
    print(table([*headers, "moving status", "rest its", "moving its", "moving objective"], rows))
    print()


# --------------------------------------------------------------------------- replay


def recorded_cases(paths: Sequence[Path]) -> list[tuple[str, dict, dict, TaskDefaults]]:
    """(file, task message, recorded solution, defaults) per recorded and solved task,
    paired by task id in order as :func:`tjd.replay.replay_recordings` pairs them."""
    from tjd.recording import read_recordings
    from tjd.replay import defaults_from_config_text

    cases = []
    for path, rec in read_recordings(paths):
        if isinstance(rec, Exception):
            raise rec
        defaults = defaults_from_config_text(rec.metadata.get("config"))
        pending: dict[str, deque] = defaultdict(deque)
        for topic, _log_ns, _pub_ns, msg in rec.messages:
            if topic == "/tjd/task" and isinstance(msg.get("id"), str):
                pending[msg["id"]].append(msg)
            elif topic == "/tjd/solution" and pending.get(msg.get("task_id")):
                task_msg = pending[msg["task_id"]].popleft()
                if msg.get("status") in ("optimal", "feasible"):
                    cases.append((Path(path).name, task_msg, msg, defaults))
    return cases


def _replay_outcomes(paths: Sequence[Path]) -> tuple[dict[str, str], object, float]:
    """One pass of the replay itself: outcome per task id, the report, its wall time [s]."""
    from tjd.replay import replay_paths

    t0 = time.perf_counter()
    report = replay_paths(paths)
    wall = time.perf_counter() - t0
    return {c.task_id: str(c.outcome) for c in report.cases if c.task_id}, report, wall


def replay_section(extra: Extra, repeats: int) -> None:
    """Re-plan every recorded solved task of the fixtures as the replay does (plan_payload)."""
    paths = sorted(FIXTURES.glob("*.mcap"))
    print(f"## Replay of the committed fixtures ({', '.join(p.name for p in paths)})\n")
    outcomes, report, wall_s = _replay_outcomes(paths)
    rows, times, paper_times, outs = [], [], [], []
    for name, msg, recorded, defaults in recorded_cases(paths):
        ms, sol = _time_payload(msg, defaults, repeats)
        free = {k: v for k, v in msg["limits"].items() if not k.startswith("position_")}
        free_ms = "-"
        if free != msg["limits"]:  # the same task without its position limits, beside it
            free_ms = f"{_time_payload({**msg, 'limits': free}, defaults, repeats)[0]:.2f}"
        times.append(ms)
        if msg["id"].startswith("paper"):
            paper_times.append(ms)
        outcome = outcomes.get(msg["id"], "-")
        outs.append(outcome)
        rel = (sol.objective - recorded["objective"]) / recorded["objective"] if sol.ok else None
        n, m = len(msg["joints"]), len(msg["waypoints"])
        rows.append(
            [
                *(f"replay {msg['id']}", name, n, m, "yes" if msg.get("start") else "no"),
                *(recorded["status"], f"{recorded['solve_ms']:.1f}", sol.status),
                *(f"{ms:.2f}", free_ms, "-" if rel is None else f"{rel:+.1e}", outcome),
            ]
        )
    headers = ["case", "file", "N", "M", "moving", "recorded", "recorded ms", "re-plan"]
    headers += ["median ms", "without position limits ms", "objective vs recorded"]
    print(table([*headers, "replay outcome"], rows))
    print(
        f"\nre-plan = plan_payload(recorded task message, the recorded config's defaults), "
        f"median of {repeats} after a warm-up (small tasks with position limits are planned "
        f"by the simultaneous model's position rows, large ones by SLSQP); "
        f"replay outcome = tjd.replay.replay_paths "
        f"(one pass, {wall_s:.2f} s wall for {len(report.cases)} cases, "
        f"{'no regressions' if report.exit_code == 0 else 'REGRESSIONS'})\n"
    )
    extra.replay = replay = {
        "median_ms": statistics.median(times),
        "max_ms": max(times),
        "paper_median_ms": statistics.median(paper_times) if paper_times else float("nan"),
        "all_same": all(o in ("identical", "better") for o in outs) and report.exit_code == 0,
        "outcomes": outs,
        "wall_s": wall_s,
    }
    print(
        f"per re-planned task: median {replay['median_ms']:.2f} ms, max {replay['max_ms']:.2f} ms;"
        f" the paper-task ones median {replay['paper_median_ms']:.2f} ms\n"
    )


def _time_payload(msg: dict, defaults: TaskDefaults, repeats: int) -> tuple[float, Solution]:
    sol = plan_payload(msg, defaults)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sol = plan_payload(msg, defaults)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), sol


# --------------------------------------------------------------------------- determinism


def determinism_tasks(count: int = 30, seed: int = 0) -> list[Task]:
    """Seeded small and medium tasks: the paper task at the Table 3 ratios (at rest, from a
    moving start, without its jerk limit, with position limits) and random N = 1..7,
    M = 3..16 tasks (about a third from a moving start)."""
    rng = np.random.default_rng([seed, 9])
    tasks = []
    for i, ratio in enumerate(TABLE3_RATIOS):
        task = moving_paper_task(ratio) if i % 4 == 1 else paper_task(ratio)
        limits = task.limits
        if i % 4 == 2:
            limits = tjd.Limits(limits.velocity, limits.acceleration)
        elif i % 4 == 3:  # the paper's robot's position limits (Table 1), as the fixtures have
            lower, upper = np.array([-170.0, -120.0, -170.0]), np.array([170.0, 120.0, 170.0])
            limits = tjd.Limits(limits.velocity, limits.acceleration, limits.jerk, lower, upper)
        kind = ("rest", "moving", "no-jerk-limit", "position-limits")[i % 4]
        task = task.with_changes(limits=limits)
        tasks.append(task.with_changes(id=f"paper-{ratio:g}-{kind}"))
    while len(tasks) < count:
        n, m, s = int(rng.integers(1, 8)), int(rng.integers(3, 17)), int(rng.integers(1000))
        ratio = float(rng.choice(TABLE3_RATIOS[:-1]))
        make = moving_random_task if rng.random() < 0.35 else random_task
        task = make(n, m, s, 10_000.0)
        tasks.append(task.with_changes(weights=tjd.Weights(1.0, ratio)))
    return tasks[:count]


def canonical(sol: Solution) -> str:
    """The Solution message as canonical JSON, solve_ms set to 0 (floats round-trip exactly)."""
    return json.dumps({**sol.to_dict(), "solve_ms": 0.0}, sort_keys=True, separators=(",", ":"))


def digest(sol: Solution) -> str:
    """sha256 of the canonical Solution JSON."""
    return hashlib.sha256(canonical(sol).encode()).hexdigest()


def digests(tasks: Sequence[Task]) -> list[str]:
    """:func:`digest` of each task's Solution, planned in the order given."""
    return [digest(tjd.plan(t)) for t in tasks]


def _child_digests(count: int, seed: int) -> list[str]:
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); import _planner_extra as e; "
        "print(json.dumps(e.digests(e.determinism_tasks(int(sys.argv[2]), int(sys.argv[3])))))"
    )
    tools = str(Path(__file__).resolve().parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), tools]))}
    out = subprocess.run(
        [sys.executable, "-c", code, tools, str(count), str(seed)],
        capture_output=True, text=True, timeout=600, check=True, env=env,
    ).stdout  # fmt: skip
    return json.loads(out.splitlines()[-1])


def determinism_section(extra: Extra, count: int, seed: int) -> None:
    """Same Solution bytes: in order, in reverse interleaved with other tasks, in two fresh
    processes."""
    tasks = determinism_tasks(count, seed)
    others = [random_task(int(n), int(m), 500 + i, 10_000.0) for i, (n, m) in
              enumerate(zip([7, 2, 5, 3, 7, 1], [50, 9, 20, 4, 12, 30], strict=True))]  # fmt: skip
    solutions = [tjd.plan(t) for t in tasks]
    first = [digest(s) for s in solutions]
    statuses = dict(Counter(s.status.value for s in solutions))
    second: dict[int, str] = {}
    for k, i in enumerate(reversed(range(len(tasks)))):
        tjd.plan(others[k % len(others)])
        second[i] = digest(tjd.plan(tasks[i]))
    in_process = sum(first[i] != second[i] for i in range(len(tasks)))
    child_a, child_b = _child_digests(count, seed), _child_digests(count, seed)
    across = sum(a != b for a, b in zip(child_a, child_b, strict=True))
    vs_parent = sum(a != b for a, b in zip(child_a, first, strict=True))
    n_moving = sum(t.start is not None for t in tasks)
    n_pos = sum(t.limits.position_min is not None for t in tasks)
    print(
        f"## Determinism: {len(tasks)} seeded tasks ({n_moving} from a moving start, "
        f"{n_pos} with position limits)\n"
    )
    rows = [
        ["in order, then reversed and interleaved with 6 other tasks (one process)", in_process],
        ["two fresh processes, the same set in order", across],
        ["fresh process against this one", vs_parent],
    ]
    print(table(["comparison (canonical Solution JSON, solve_ms 0)", "tasks differing"], rows))
    print(f"\nstatuses of the first pass: {statuses}\n")
    extra.determinism = {"in_process": in_process, "across": across, "count": len(tasks)}


# --------------------------------------------------------------------------- one-shot


def oneshot_command(task_file: str = "configs/paper-3dof.yaml") -> list[str]:
    """``tjd plan <file>``: the installed console script beside this Python, else ``-m tjd``."""
    script = Path(sys.executable).with_name("tjd")
    prefix = [str(script)] if script.exists() else [sys.executable, "-m", "tjd"]
    return [*prefix, "plan", task_file]


def oneshot_section(extra: Extra, runs: int) -> None:
    """Wall time of ``tjd plan configs/paper-3dof.yaml`` as a fresh process, ``runs`` times."""
    cmd = oneshot_command()
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path}
    walls, first_line = [], ""
    for _ in range(runs):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60, env=env)
        walls.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise RuntimeError(f"{cmd} exited {proc.returncode}: {proc.stderr}")
        first_line = proc.stdout.strip().splitlines()[0] if proc.stdout.strip() else ""
    print(f"## One-shot: `{' '.join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))}`")
    print(f"\nfresh process each run (PYTHONPATH = this checkout); output: {first_line!r}\n")
    rows = [[f"run {i + 1}", f"{w:.3f}"] for i, w in enumerate(walls)]
    rows.append(["median", f"{statistics.median(walls):.3f}"])
    print(table(["one-shot tjd plan", "wall s"], rows))
    print()
    extra.oneshot_s = walls


# --------------------------------------------------------------------------- targets


def _moving_targets(extra: Extra) -> list[tuple[str, str, str, bool | None]]:
    rows = []
    mp = extra.moving_paper
    ok = None if mp is None else mp.median_ms <= TARGET_PAPER_MS and mp.solution.status == "optimal"
    rows.append(
        ("moving paper task: optimal, median", f"<= {TARGET_PAPER_MS:g} ms",
         "-" if mp is None else f"{mp.median_ms:.3f} ms ({mp.solution.status})", ok)
    )  # fmt: skip
    for m in MOVING_M:
        goal = TARGET_M_MS[m]
        ts = extra.moving_m.get(m)
        worst = None if not ts else max(t.median_ms for t in ts)
        ok = None if not ts else worst <= goal and all(t.solution.status == "optimal" for t in ts)
        statuses = "" if not ts else ", ".join(sorted({t.solution.status for t in ts}))
        rows.append(
            (f"moving N=7, M={m} to optimal (worst of {len(ts or [])} seeds)", f"<= {goal:g} ms",
             "-" if worst is None else f"{worst:.1f} ms ({statuses})", ok)
        )  # fmt: skip
    return rows


def extra_targets(extra: Extra) -> list[tuple[str, str, str, bool | None]]:
    """The Targets table's rows of issue 9's targets 5 and 6."""
    rows = _moving_targets(extra)
    rp = extra.replay
    rows.append(
        ("replay: paper-task re-plans, median", f"<= {TARGET_PAPER_MS:g} ms",
         "-" if rp is None else f"{rp['paper_median_ms']:.2f} ms",
         None if rp is None else rp["paper_median_ms"] <= TARGET_PAPER_MS)
    )  # fmt: skip
    rows.append(
        ("replay: every re-planned task (N <= 7, M <= 50), max", f"<= {TARGET_M_MS[50]:g} ms",
         "-" if rp is None else f"{rp['max_ms']:.1f} ms (median {rp['median_ms']:.2f})",
         None if rp is None else rp["max_ms"] <= TARGET_M_MS[50])
    )  # fmt: skip
    same = None
    if rp is not None:
        same = "all" if rp["all_same"] else "NOT all: " + ",".join(rp["outcomes"])
    rows.append(
        ("replay: answers identical (or better), no regression", "all",
         same or "-", None if rp is None else rp["all_same"])
    )  # fmt: skip
    dt = extra.determinism
    for key, what in (("in_process", "one process, reordered"), ("across", "two processes")):
        rows.append(
            (f"deterministic Solution bytes, {what}", "0 differ",
             "-" if dt is None else f"{dt[key]} of {dt['count']}",
             None if dt is None else dt[key] == 0)
        )  # fmt: skip
    walls = extra.oneshot_s
    median_s = None if not walls else statistics.median(walls)
    rows.append(
        ("`tjd plan configs/paper-3dof.yaml` one-shot wall", f"<= {TARGET_ONESHOT_S:g} s",
         "-" if median_s is None else f"{median_s:.3f} s (median of {len(walls)})",
         None if median_s is None else median_s <= TARGET_ONESHOT_S)
    )  # fmt: skip
    return rows
