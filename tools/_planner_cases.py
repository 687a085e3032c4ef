"""The planner benchmark's cases and measurements (tools/bench_planner.py prints them):
the paper task, seeded random tasks, timing, the reference optimum, Table 3, Ruckig,
the IPOPT start comparison and the anytime answer."""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _common import ROOT  # noqa: F401 (puts this checkout first on sys.path)

import tjd
from tjd.core.solution import Solution
from tjd.core.task import Task, TaskDefaults
from tjd.core.taskfile import read_task_file
from tjd.resources import config_path

# The paper's task (§5, Tables 1-2) as shipped in configs/paper-3dof.yaml.
PAPER = {**read_task_file(config_path("paper-3dof.yaml")), "budget_ms": 10_000}

TARGET_PAPER_MS = 2.0
TARGET_M_MS = {50: 50.0, 200: 200.0, 1000: 2000.0}  # N = 7, to optimal
TARGET_SPEEDUP = 100.0  # ga / sqp on the paper task
TARGET_RUCKIG_RATIO = 150.0  # sqp / Ruckig's three rest-to-rest segments
TARGET_EXPONENT = 1.2
TARGET_HEADROOM = 20.0  # default budget / paper task median
TABLE3_RATIOS = (0.5, 0.4, 0.3, 0.2, 0.15, 0.1, 0.05, 0.02, 0.0)
FULL_M = (4, 8, 16, 32, 50, 100, 200, 1000)
QUICK_M = (4, 8)
FULL_N = tuple(range(1, 8))
QUICK_N = (1, 2)
SCAN_M = 16


def paper_task(ratio: float = 0.02, budget_ms: float = 10_000.0) -> Task:
    """The paper task with weights time 1, jerk ``ratio``."""
    return Task.from_dict(dict(PAPER, weights={"time": 1.0, "jerk": ratio}, budget_ms=budget_ms))


def random_task(n_joints: int, n_waypoints: int, seed: int, budget_ms: float) -> Task:
    """A seeded random rest-to-rest task, shape (M, N) waypoints in [deg].

    Steps between waypoints are uniform in +-40 deg per joint; limits
    100 deg/s, 150 deg/s^2, 600 deg/s^3 for every joint. Rest-to-rest tasks
    without position limits are always feasible (scaling law).
    """
    rng = np.random.default_rng([seed, n_joints, n_waypoints])
    start = rng.uniform(-30.0, 30.0, size=(1, n_joints))
    steps = rng.uniform(-40.0, 40.0, size=(n_waypoints - 1, n_joints))
    waypoints = np.vstack([start, start + np.cumsum(steps, axis=0)])
    return Task.from_dict(
        {
            "id": f"random-n{n_joints}-m{n_waypoints}-s{seed}",
            "joints": [f"j{i + 1}" for i in range(n_joints)],
            "waypoints": waypoints.round(4).tolist(),
            "limits": {
                "velocity": [100.0] * n_joints,
                "acceleration": [150.0] * n_joints,
                "jerk": [600.0] * n_joints,
            },
            "weights": {"time": 1.0, "jerk": 0.02},
            "min_interval": 0.01,
            "budget_ms": budget_ms,
        },
        TaskDefaults(max_budget_ms=max(budget_ms, 10_000.0), max_waypoints=max(1000, n_waypoints)),
    )


@dataclass(frozen=True)
class Timing:
    """Median wall time in [ms] over ``repeats`` runs and the last Solution."""

    median_ms: float
    repeats: int
    times_ms: tuple[float, ...]
    solution: Solution


def time_plan(
    task: Task,
    method: str,
    repeats: int,
    *,
    cap_s: float = math.inf,
    clock: Callable[[], float] = time.perf_counter,
) -> Timing:
    """Time ``tjd.plan(task, method=method)``: one warm-up run, then up to ``repeats`` timed runs.

    Stops early (after at least one timed run) once the timed runs total
    more than ``cap_s`` seconds. A warm-up that itself takes longer than
    ``cap_s`` is taken as the only measurement (``repeats`` 1): at seconds
    per solve, warm-up effects are far below the noise, and the large cases
    stay affordable.
    """
    t0 = clock()
    sol = tjd.plan(task, method=method)
    warm = clock() - t0
    if warm > cap_s:
        return Timing(warm * 1e3, 1, (warm * 1e3,), sol)
    times: list[float] = []
    total = 0.0
    for _ in range(max(1, repeats)):
        t0 = clock()
        sol = tjd.plan(task, method=method)
        dt = clock() - t0
        times.append(dt * 1e3)
        total += dt
        if total > cap_s:
            break
    return Timing(statistics.median(times), len(times), tuple(times), sol)


def growth_exponent(sizes: Sequence[float], times_ms: Sequence[float]) -> float:
    """Least-squares slope of log(time) against log(size)."""
    if len(sizes) < 2:
        return float("nan")
    slope, _ = np.polyfit(np.log(np.asarray(sizes, float)), np.log(np.asarray(times_ms, float)), 1)
    return float(slope)


def verdict(ok: bool | None) -> str:
    return "not measured" if ok is None else ("met" if ok else "NOT met")


def reduced_optimum(task: Task, starts: int = 12, seed: int = 1) -> float:
    """The reduced formulation's optimum (SLSQP from many seeded starts): the reference."""
    from tjd.core.problem import Problem
    from tjd.core.solvers.reduced import reduced_optimum as best_of_starts

    return best_of_starts(Problem(task), starts, seed)


def table3_rows(repeats: int) -> tuple[list[list[object]], bool, float]:
    """Every Table 3 ratio with and without the jerk limit.

    Rows: status, objective against the reference, median ms.
    """
    rows, all_ok, medians = [], True, []
    for jerk_limit in (True, False):
        for ratio in TABLE3_RATIOS:
            task = paper_task(ratio)
            if not jerk_limit:
                task = task.with_changes(
                    limits=tjd.Limits(task.limits.velocity, task.limits.acceleration)
                )
            t = time_plan(task, "sqp", repeats)
            ref = reduced_optimum(task)
            rel = (t.solution.objective - ref) / ref
            ok = t.solution.status == "optimal" and rel <= 1e-7
            all_ok &= ok
            medians.append(t.median_ms)
            rows.append(
                [
                    ratio,
                    "400" if jerk_limit else "none",
                    t.solution.status,
                    f"{t.solution.objective:.7f}",
                    f"{ref:.7f}",
                    f"{rel:+.1e}",
                    f"{t.median_ms:.2f}",
                    "yes" if ok else "NO",
                ]
            )
    return rows, all_ok, statistics.median(medians)


def ruckig_paper_ms(repeats: int) -> float | None:
    """Median ms of Ruckig for the paper task's three rest-to-rest segments (None: no ruckig)."""
    try:
        import bench_peers
    except ImportError:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import bench_peers
    try:
        case = bench_peers.paper_case()
        ms, _ = bench_peers.median_ms(lambda: bench_peers.ruckig_rest_to_rest(case, 400.0), repeats)
    except bench_peers.PeerUnavailable:
        return None
    return ms


def start_rows(m_values: Sequence[int], seeds: int, repeats: int) -> list[list[object]]:
    """IPOPT from the paper's scaled guess against the local-scaling start, side by side.

    Per M: IPOPT iterations summed over ``seeds`` tasks and the median wall
    time of the solve (``repeats`` runs each), both starts in the same run.
    """
    from tjd.core.problem import Problem
    from tjd.core.solvers.simultaneous import solve_simultaneous
    from tjd.core.solvers.start import local_start

    rows = []
    for m in m_values:
        its, times = {"paper": 0, "local": 0}, {"paper": [], "local": []}
        for seed in range(seeds):
            problem = Problem(random_task(7, m, seed, 300_000.0))
            paper = problem.first_start().intervals
            starts = {"paper": paper, "local": local_start(problem, paper)[0]}
            for name, h0 in starts.items():
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    result = solve_simultaneous(problem, h0)
                    times[name].append((time.perf_counter() - t0) * 1e3)
                its[name] += result.iterations
        rows.append(
            [f"N=7 M={m}, {seeds} seeds"]
            + [f"{its[k]} / {statistics.median(times[k]):.0f} ms" for k in ("paper", "local")]
        )
    return rows


def backend_rows(m_values: Sequence[int], seeds: int, repeats: int) -> list[list[object]]:
    """The default large-problem backend (our interior point) against IPOPT, side by side.

    Per M: both from the planner's start (the local rescaling) on the same
    ``seeds`` tasks; iterations summed, the median wall time of a solve
    (``repeats`` runs each, the two backends alternating) and the largest
    relative objective difference (interior minus IPOPT).
    """
    from tjd.core.problem import Problem
    from tjd.core.solvers.simultaneous import Backend, solve_simultaneous
    from tjd.core.solvers.start import local_start

    rows, names = [], (Backend.INTERIOR, Backend.IPOPT)
    for m in m_values:
        its = dict.fromkeys(names, 0)
        times: dict[Backend, list[float]] = {b: [] for b in names}
        worst = -math.inf
        for seed in range(seeds):
            problem = Problem(random_task(7, m, seed, 300_000.0))
            h0 = local_start(problem, problem.first_start().intervals)[0]
            objective, iterations = {}, {}
            for b in names:
                solve_simultaneous(problem, h0, backend=b)  # builds: the timed runs pay no build
            for _ in range(repeats):
                for b in names:
                    t0 = time.perf_counter()
                    result = solve_simultaneous(problem, h0, backend=b)
                    times[b].append((time.perf_counter() - t0) * 1e3)
                    objective[b] = problem.evaluate(problem.polished(result.intervals)).objective
                    iterations[b] = result.iterations
            for b in names:
                its[b] += iterations[b]
            worst = max(worst, (objective[names[0]] - objective[names[1]]) / objective[names[1]])
        rows.append(
            [f"N=7 M={m}, {seeds} seeds"]
            + [f"{its[b]} / {statistics.median(times[b]):.0f} ms" for b in names]
            + [f"{statistics.median(times[names[1]]) / statistics.median(times[names[0]]):.1f}x"]
            + [f"{worst:+.1e}"]
        )
    return rows


def anytime_row(budget_ms: float, seed: int) -> tuple[list[object], bool]:
    """N = 7, M = 200 under ``budget_ms``: wall time and objective against the optimum."""
    task = random_task(7, 200, seed, budget_ms)
    tjd.plan(task.with_changes(budget_ms=300_000.0))  # builds the solver: the cut run pays no build
    optimum = tjd.plan(task.with_changes(budget_ms=300_000.0)).objective
    t0 = time.perf_counter()
    sol = tjd.plan(task)
    wall_ms = (time.perf_counter() - t0) * 1e3
    gap = (sol.objective - optimum) / optimum
    ok = wall_ms <= budget_ms + 10.0 and gap <= 0.005
    return [
        f"N=7 M=200 budget {budget_ms:g} ms",
        f"{wall_ms:.1f}",
        sol.status,
        f"{gap * 100:.2f} %",
    ], ok


def _in_fresh_process(script: str, *args: object) -> list[str]:
    """The words ``script`` prints, run by a new Python (argv[1]: this folder, then ``args``)."""
    import subprocess

    argv = [sys.executable, "-c", script, str(Path(__file__).resolve().parent), *map(str, args)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=True)
    return done.stdout.split()


_COLD_SCRIPT = """
import sys, time
sys.path.insert(0, sys.argv[1])
from _planner_cases import random_task
import tjd
tjd.plan(random_task(3, 4, 0, 10_000))  # the imports and a small shape, not the large one
task = random_task(7, 200, int(sys.argv[2]), float(sys.argv[3]))
t0 = time.perf_counter()
sol = tjd.plan(task)
print(sol.status, (time.perf_counter() - t0) * 1e3, sol.objective)
"""


def cold_anytime_row(budget_ms: float, seed: int, optimum: float) -> tuple[list[object], bool]:
    """N = 7, M = 200 under ``budget_ms`` as a fresh process's first plan of that shape
    (its solver not built: the plan must not wait for the build): (row, within budget + 10 ms)."""
    out = _in_fresh_process(_COLD_SCRIPT, seed, budget_ms)
    status, wall_ms, objective = out[0], float(out[1]), float(out[2])
    gap = (objective - optimum) / optimum
    name = f"N=7 M=200 budget {budget_ms:g} ms, cold"
    row = [name, f"{wall_ms:.1f}", status, f"{gap * 100:.2f} %"]
    return row, wall_ms <= budget_ms + 10.0


#: Issue 9's memory target: a worker's peak RSS planning N = 32, M = 1000 [MB].
TARGET_PEAK_RSS_MB = 500.0

_MEMORY_SCRIPT = """
import resource, sys, time
sys.path.insert(0, sys.argv[1])
from _planner_cases import random_task
import tjd
t0 = time.perf_counter()
sol = tjd.plan(random_task(32, 1000, 0, 60_000))  # a budget that pays for the build
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(sol.status, sol.iterations, time.perf_counter() - t0, peak_mb)
"""


def memory_row() -> tuple[list[object], bool]:
    """N = 32, M = 1000 planned in a fresh process (as a worker would, build included):
    (row, peak RSS within the target). The process's own peak, so nothing else counts."""
    out = _in_fresh_process(_MEMORY_SCRIPT)
    status, iterations, wall_s, peak_mb = out[0], int(out[1]), float(out[2]), float(out[3])
    row = ["N=32 M=1000, budget 60 s", f"{wall_s:.1f}", status, iterations, f"{peak_mb:.0f}"]
    return row, peak_mb <= TARGET_PEAK_RSS_MB
