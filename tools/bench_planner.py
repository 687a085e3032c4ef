#!/usr/bin/env python3
"""Planner benchmark: sqp against ga on the paper task, and how sqp scales.

Everything is measured side by side in one run on this machine and printed
as tables with the targets beside the measured values:

- paper task (weights time 1, jerk 0.02): median solve time of ``sqp`` and
  ``ga``, their ratio and both objectives (sqp must be better or equal);
- scaling: sqp median solve time for N = 7 joints and M = 4 ... 200
  waypoints (seeded random waypoints, jerk limits set, a budget large enough
  not to cut), the fitted growth exponent in M, and N = 1..7 at M = 16.

A "solve time" is the wall-clock time of :func:`tjd.plan` on an already
validated :class:`tjd.Task` (time.perf_counter), i.e. setting up the
problem, optimising and verifying the result. Each case is warmed up once
before timing (a scaling case whose warm-up alone exceeds ``--case-cap-s``
reports that run as its single measurement). The exit code is 0 unless
``--strict`` is given and a target is not met.

    python tools/bench_planner.py            # full run (a few minutes: large M is slow)
    python tools/bench_planner.py --quick    # smoke run, a few seconds
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _common import table  # also puts this checkout first on sys.path

try:
    import tjd
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import tjd

from tjd.core.solution import Solution
from tjd.core.task import Task, TaskDefaults
from tjd.core.taskfile import read_task_file
from tjd.resources import config_path

__all__ = ["Timing", "main", "paper_task", "random_task", "time_plan"]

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
            guess = problem.initial_guess()
            paper = problem.scale_to_best(guess, tight=problem.scale_to_feasible(guess))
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: few repeats, small M and N only"
    )
    parser.add_argument(
        "--sqp-repeats",
        type=int,
        default=None,
        help="timed sqp runs on the paper task (default 30; 3 with --quick)",
    )
    parser.add_argument(
        "--ga-repeats",
        type=int,
        default=None,
        help="timed ga runs on the paper task (default 5; 1 with --quick)",
    )
    parser.add_argument(
        "--scale-repeats",
        type=int,
        default=None,
        help="timed runs per scaling case (default 5; 1 with --quick)",
    )
    parser.add_argument(
        "--case-cap-s",
        type=float,
        default=10.0,
        help="stop repeating a scaling case after this many seconds (default 10)",
    )
    parser.add_argument(
        "--budget-ms",
        type=float,
        default=300_000.0,
        help="planner budget for scaling cases in ms (default 300000: no cut)",
    )
    parser.add_argument(
        "--max-m", type=int, default=None, help="skip scaling cases with more waypoints than this"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the random scaling tasks (default 0)"
    )
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target is not met")
    args = parser.parse_args(argv)

    quick = args.quick
    sqp_repeats = args.sqp_repeats or (3 if quick else 30)
    ga_repeats = args.ga_repeats or (1 if quick else 5)
    scale_repeats = args.scale_repeats or (1 if quick else 5)
    m_values = [m for m in (QUICK_M if quick else FULL_M) if args.max_m is None or m <= args.max_m]
    n_values = QUICK_N if quick else FULL_N

    print("# tjd planner benchmark" + (" (--quick)" if quick else ""))
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
        f"{os.cpu_count()} cpus, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}"
    )
    print(
        "solve time = wall time of tjd.plan on a validated Task "
        "(problem setup, optimisation, verification)\n"
    )

    # ---------------------------------------------------------------- paper
    task = paper_task(0.02)
    sqp = time_plan(task, "sqp", sqp_repeats)
    ga = time_plan(task, "ga", ga_repeats)
    ratio = ga.median_ms / sqp.median_ms
    sqp_obj, ga_obj = float(sqp.solution.objective), float(ga.solution.objective)
    sqp_not_worse = sqp_obj <= ga_obj * (1.0 + 1e-9)
    print(
        "## Paper task (3 joints, 4 waypoints, weights time 1 / jerk 0.02, jerk limit 400, "
        "min_interval 0.05)\n"
    )
    print(
        table(
            [
                "method",
                "repeats",
                "median ms",
                "min ms",
                "status",
                "objective",
                "duration s",
                "iterations",
            ],
            [
                [
                    name,
                    t.repeats,
                    f"{t.median_ms:.3f}",
                    f"{min(t.times_ms):.3f}",
                    t.solution.status,
                    f"{t.solution.objective:.6f}",
                    f"{t.solution.duration:.4f}",
                    t.solution.iterations,
                ]
                for name, t in (("paper sqp", sqp), ("paper ga", ga))
            ],
        )
    )
    print(
        f"\nga/sqp time ratio: {ratio:.1f}x   objective sqp - ga: {sqp_obj - ga_obj:+.6g}"
        f" ({'sqp better or equal' if sqp_not_worse else 'GA BETTER'})\n"
    )
    ruckig_ms = ruckig_paper_ms(max(sqp_repeats, 50))
    ruckig_ratio = None if ruckig_ms is None else sqp.median_ms / ruckig_ms
    print(
        "Ruckig, the paper task's three rest-to-rest segments: "
        + (
            "not installed (pip install -e '.[bench]')"
            if ruckig_ms is None
            else f"{ruckig_ms * 1e3:.1f} us; sqp / ruckig = {ruckig_ratio:.0f}x"
        )
        + "\n"
    )

    print("## Paper task, every Table 3 ratio, with and without the jerk limit\n")
    print(
        "reference: the reduced formulation (SLSQP) from 12 seeded starts, "
        "the optimum before the structured solver\n"
    )
    t3_rows, t3_ok, t3_median = table3_rows(max(3, sqp_repeats // 5))
    print(
        table(
            [
                "K_J/K_T",
                "jerk limit",
                "status",
                "objective",
                "reference",
                "rel. diff",
                "median ms",
                "ok",
            ],
            t3_rows,
        )
    )
    print(f"\nmedian over the 18 cases: {t3_median:.2f} ms\n")

    # -------------------------------------------------------------- scaling
    print(
        f"## Scaling of sqp: N = 7 joints, M waypoints "
        f"(seed {args.seed}, budget {args.budget_ms:g} ms)\n"
    )
    m_rows, fit_m, fit_t = [], [], []
    by_m: dict[int, Timing] = {}
    for m in m_values:
        t = time_plan(
            random_task(7, m, args.seed, args.budget_ms),
            "sqp",
            scale_repeats,
            cap_s=args.case_cap_s,
        )
        by_m[m] = t
        cut = t.solution.status != "optimal"
        if not cut:
            fit_m.append(m)
            fit_t.append(t.median_ms)
        m_rows.append(
            [
                f"scaling N=7 M={m}",
                m + 1,
                t.repeats,
                f"{t.median_ms:.1f}",
                t.solution.status,
                t.solution.iterations,
                f"{t.solution.objective:.4f}",
            ]
        )
        sys.stdout.flush()  # progress on stderr must not interleave with buffered tables
        print(
            f"  measured M={m}: {t.median_ms:.1f} ms ({t.solution.status})",
            file=sys.stderr,
            flush=True,
        )
    print(
        table(
            ["case", "intervals", "repeats", "median ms", "status", "iterations", "objective"],
            m_rows,
        )
    )
    exponent = growth_exponent(fit_m, fit_t)
    print("\nstatus feasible: sqp's first start did not report convergence, or the budget cut it")
    print(
        f"\nfitted growth exponent in M (log t = a + b log M, optimal cases M = {fit_m}): "
        f"b = {exponent:.2f}\n"
    )

    print(f"## Scaling of sqp in N at M = {SCAN_M}\n")
    n_rows = []
    for n in n_values:
        t = time_plan(
            random_task(n, SCAN_M, args.seed, args.budget_ms),
            "sqp",
            scale_repeats,
            cap_s=args.case_cap_s,
        )
        n_rows.append(
            [
                f"scaling N={n} M={SCAN_M}",
                t.repeats,
                f"{t.median_ms:.1f}",
                t.solution.status,
                t.solution.iterations,
            ]
        )
    print(table(["case", "repeats", "median ms", "status", "iterations"], n_rows))

    if not quick:
        print("\n## IPOPT start, side by side (iterations summed / median solve ms)\n")
        rows = start_rows([m for m in (50, 200) if args.max_m is None or m <= args.max_m], 3, 3)
        print(table(["case", "paper guess, scaled", "local scaling (default)"], rows))

    # -------------------------------------------------------------- targets
    certificate = None
    if not quick and 50 in by_m:
        # The certificate at M = 50: the structured optimum against the reduced formulation's.
        reference = reduced_optimum(random_task(7, 50, args.seed, args.budget_ms), starts=3)
        found = float(by_m[50].solution.objective)
        certificate = (found, reference, (found - reference) / reference)
        print(
            f"\ncertificate N=7 M=50: structured {found:.7f}, "
            f"reduced (SLSQP, 3 starts) {reference:.7f}, "
            f"relative difference {certificate[2]:+.1e}"
        )
    anytime, anytime_ok = anytime_row(100.0, args.seed) if not quick else (None, None)
    if anytime is not None:
        print("\n## Anytime\n")
        print(table(["case", "wall ms", "status", "objective above optimum"], [anytime]))
    default_budget = TaskDefaults().budget_ms
    headroom = default_budget / sqp.median_ms
    rows, oks = [], []

    def target(name: str, goal: str, measured: str, ok: bool | None) -> None:
        rows.append([name, goal, measured, verdict(ok)])
        oks.append(ok)

    target(
        "paper task sqp median",
        f"<= {TARGET_PAPER_MS:g} ms",
        f"{sqp.median_ms:.3f} ms",
        sqp.median_ms <= TARGET_PAPER_MS,
    )
    target(
        "Table 3 x jerk limit: optimal, objective within 1e-7",
        "all 18",
        "all" if t3_ok else "NOT all",
        t3_ok,
    )
    target(
        "sqp vs ga on paper task",
        f">= {TARGET_SPEEDUP:g}x faster, objective <=",
        f"{ratio:.1f}x, {sqp_obj:.6f} vs {ga_obj:.6f}",
        ratio >= TARGET_SPEEDUP and sqp_not_worse,
    )
    target(
        "sqp / Ruckig (3 segments)",
        f"<= {TARGET_RUCKIG_RATIO:g}x",
        "-" if ruckig_ratio is None else f"{ruckig_ratio:.0f}x",
        None if ruckig_ratio is None else ruckig_ratio <= TARGET_RUCKIG_RATIO,
    )
    for m, goal_ms in TARGET_M_MS.items():
        t = by_m.get(m)
        target(
            f"N=7, M={m} to optimal",
            f"<= {goal_ms:g} ms",
            "-" if t is None else f"{t.median_ms:.1f} ms ({t.solution.status})",
            None if t is None else (t.median_ms <= goal_ms and t.solution.status == "optimal"),
        )
    target(
        "growth exponent in M",
        f"<= {TARGET_EXPONENT:g}",
        f"{exponent:.2f}",
        None if math.isnan(exponent) else exponent <= TARGET_EXPONENT,
    )
    target(
        "certificate N=7 M=50: structured <= reduced optimum (1e-7)",
        "met",
        "-" if certificate is None else f"{certificate[2]:+.1e}",
        None if certificate is None else certificate[2] <= 1e-7,
    )
    target(
        "default budget / paper median",
        f">= {TARGET_HEADROOM:g}x",
        f"{headroom:.0f}x ({default_budget:g} ms)",
        headroom >= TARGET_HEADROOM,
    )
    target(
        "anytime M=200 at 100 ms: within budget + 10 ms and 0.5 %",
        "both",
        "-" if anytime is None else f"{anytime[1]} ms, {anytime[3]}",
        anytime_ok,
    )
    print("\n## Targets\n")
    print(table(["target", "goal", "measured", "verdict"], rows))
    failed = any(ok is False for ok in oks)
    return 1 if (args.strict and failed) else 0


if __name__ == "__main__":
    sys.exit(main())
