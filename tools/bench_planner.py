#!/usr/bin/env python3
"""Planner benchmark: sqp against ga on the paper task, and how sqp scales.

Everything is measured side by side in one run on this machine and printed
as tables with the targets beside the measured values:

- paper task (weights time 1, jerk 0.02): median solve time of ``sqp`` and
  ``ga``, their ratio and both objectives (sqp must be better or equal);
- scaling: sqp median solve time for N = 7 joints and M = 4 ... 200
  waypoints (seeded random waypoints, jerk limits set, a budget large enough
  not to cut), the fitted growth exponent in M, and N = 1..7 at M = 16;
- issue 9's targets 5-6 (tools/_planner_extra.py): re-plans from a moving
  state beside rest to rest, the replay of the committed fixtures
  (tests/data/*.mcap), the same Solution bytes in one process and across
  processes, and the wall time of a one-shot ``tjd plan``.

A "solve time" is the wall-clock time of :func:`tjd.plan` on an already
validated :class:`tjd.Task` (time.perf_counter), i.e. setting up the
problem, optimising and verifying the result. Each case is warmed up once
before timing (a scaling case whose warm-up alone exceeds ``--case-cap-s``
reports that run as its single measurement). The exit code is 0 unless
``--strict`` is given and a target is not met.

    python tools/bench_planner.py            # full run (a few minutes: large M is slow)
    python tools/bench_planner.py --quick    # smoke run, a few seconds
    python tools/bench_planner.py --only paper   # the paper task's section and targets
    python tools/bench_planner.py --only moving  # targets 5-6: moving, replay, determinism,
                                                 # one-shot (~30 s)
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from _common import table  # also puts this checkout first on sys.path
from _planner_cases import (
    FULL_M,
    FULL_N,
    QUICK_M,
    QUICK_N,
    SCAN_M,
    TARGET_EXPONENT,
    TARGET_HEADROOM,
    TARGET_M_MS,
    TARGET_PAPER_MS,
    TARGET_PEAK_RSS_MB,
    TARGET_RUCKIG_RATIO,
    TARGET_SPEEDUP,
    Timing,
    anytime_row,
    backend_rows,
    cold_anytime_row,
    growth_exponent,
    memory_row,
    paper_task,
    random_task,
    reduced_optimum,
    ruckig_paper_ms,
    start_rows,
    table3_rows,
    time_plan,
    verdict,
)
from _planner_extra import (
    MOVING_M,
    Extra,
    determinism_section,
    extra_targets,
    moving_section,
    oneshot_section,
    replay_section,
)

import tjd
from tjd.core.task import TaskDefaults

#: The parts of the section of issue 9's targets 5-6 (``--only moving`` runs them all).
EXTRA_PARTS = ("moving", "replay", "determinism", "oneshot")

__all__ = ["main"]


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: few repeats, small M and N only"
    )
    for name, full, quick, what in (
        ("sqp-repeats", 30, 3, "timed sqp runs on the paper task"),
        ("ga-repeats", 5, 1, "timed ga runs on the paper task"),
        ("scale-repeats", 5, 1, "timed runs per scaling case"),
    ):
        parser.add_argument(
            f"--{name}",
            type=int,
            default=None,
            help=f"{what} (default {full}; {quick} with --quick)",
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
    parser.add_argument(
        "--only",
        choices=("paper", *EXTRA_PARTS),
        default=None,
        help="run one section: paper = the paper task, Table 3 and the ratios (~10 s); "
        "moving = issue 9's targets 5-6: re-plans from a moving state, replay, determinism "
        "and one-shot `tjd plan` (~30 s); replay, determinism, oneshot = one part of it",
    )
    parser.add_argument(
        "--memory",
        action="store_true",
        help="also plan N = 32, M = 1000 in a fresh process and report its peak RSS (~15 s)",
    )
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target is not met")
    return parser.parse_args(argv)


@dataclass
class _Paper:
    """The paper task's measurements."""

    sqp: Timing
    ga: Timing
    ruckig_ratio: float | None
    t3_ok: bool

    @property
    def ratio(self) -> float:
        return self.ga.median_ms / self.sqp.median_ms

    @property
    def sqp_not_worse(self) -> bool:
        return float(self.sqp.solution.objective) <= float(self.ga.solution.objective) * (
            1.0 + 1e-9
        )


def _paper_section(sqp_repeats: int, ga_repeats: int) -> _Paper:
    task = paper_task(0.02)
    sqp, ga = time_plan(task, "sqp", sqp_repeats), time_plan(task, "ga", ga_repeats)
    print(
        "## Paper task (3 joints, 4 waypoints, weights time 1 / jerk 0.02, jerk limit 400, "
        "min_interval 0.05)\n"
    )
    headers = ["method", "repeats", "median ms", "min ms", "status", "objective"]
    headers += ["duration s", "iterations"]
    rows = [
        [
            *(name, t.repeats, f"{t.median_ms:.3f}", f"{min(t.times_ms):.3f}", t.solution.status),
            *(f"{t.solution.objective:.6f}", f"{t.solution.duration:.4f}", t.solution.iterations),
        ]
        for name, t in (("paper sqp", sqp), ("paper ga", ga))
    ]
    print(table(headers, rows))
    paper = _Paper(sqp, ga, None, False)
    sqp_obj, ga_obj = float(sqp.solution.objective), float(ga.solution.objective)
    print(
        f"\nga/sqp time ratio: {paper.ratio:.1f}x   objective sqp - ga: {sqp_obj - ga_obj:+.6g}"
        f" ({'sqp better or equal' if paper.sqp_not_worse else 'GA BETTER'})\n"
    )
    ruckig_ms = ruckig_paper_ms(max(sqp_repeats, 50))
    paper.ruckig_ratio = None if ruckig_ms is None else sqp.median_ms / ruckig_ms
    print(
        "Ruckig, the paper task's three rest-to-rest segments: "
        + (
            "not installed (pip install -e '.[bench]')"
            if ruckig_ms is None
            else f"{ruckig_ms * 1e3:.1f} us; sqp / ruckig = {paper.ruckig_ratio:.0f}x"
        )
        + "\n"
    )
    print("## Paper task, every Table 3 ratio, with and without the jerk limit\n")
    print(
        "reference: the reduced formulation (SLSQP) from 12 seeded starts, "
        "the optimum before the structured solver\n"
    )
    t3_rows, paper.t3_ok, t3_median = table3_rows(max(3, sqp_repeats // 5))
    headers = ["K_J/K_T", "jerk limit", "status", "objective", "reference", "rel. diff"]
    print(table([*headers, "median ms", "ok"], t3_rows))
    print(f"\nmedian over the 18 cases: {t3_median:.2f} ms\n")
    return paper


def _scaling_in_m(args: argparse.Namespace, m_values: Sequence[int], repeats: int):
    """N = 7, M waypoints: the timings by M and the fitted growth exponent."""
    print(
        f"## Scaling of sqp: N = 7 joints, M waypoints "
        f"(seed {args.seed}, budget {args.budget_ms:g} ms)\n"
    )
    m_rows, fit_m, fit_t = [], [], []
    by_m: dict[int, Timing] = {}
    for m in m_values:
        task = random_task(7, m, args.seed, args.budget_ms)
        t = by_m[m] = time_plan(task, "sqp", repeats, cap_s=args.case_cap_s)
        if t.solution.status == "optimal":
            fit_m.append(m)
            fit_t.append(t.median_ms)
        m_rows.append(
            [
                *(f"scaling N=7 M={m}", m + 1, t.repeats, f"{t.median_ms:.1f}"),
                *(t.solution.status, t.solution.iterations, f"{t.solution.objective:.4f}"),
            ]
        )
        sys.stdout.flush()  # progress on stderr must not interleave with buffered tables
        print(
            f"  measured M={m}: {t.median_ms:.1f} ms ({t.solution.status})",
            file=sys.stderr,
            flush=True,
        )
    headers = ["case", "intervals", "repeats", "median ms", "status", "iterations", "objective"]
    print(table(headers, m_rows))
    exponent = growth_exponent(fit_m, fit_t)
    print("\nstatus feasible: sqp's first start did not report convergence, or the budget cut it")
    print(
        f"\nfitted growth exponent in M (log t = a + b log M, optimal cases M = {fit_m}): "
        f"b = {exponent:.2f}\n"
    )
    return by_m, exponent


def _scaling_in_n(args: argparse.Namespace, n_values: Sequence[int], repeats: int) -> None:
    print(f"## Scaling of sqp in N at M = {SCAN_M}\n")
    n_rows = []
    for n in n_values:
        task = random_task(n, SCAN_M, args.seed, args.budget_ms)
        t = time_plan(task, "sqp", repeats, cap_s=args.case_cap_s)
        n_rows.append(
            [
                *(f"scaling N={n} M={SCAN_M}", t.repeats, f"{t.median_ms:.1f}"),
                *(t.solution.status, t.solution.iterations),
            ]
        )
    print(table(["case", "repeats", "median ms", "status", "iterations"], n_rows))


def _certificate(args: argparse.Namespace, by_m: dict[int, Timing]):
    """The structured optimum at N = 7, M = 50 against the reduced formulation's."""
    reference = reduced_optimum(random_task(7, 50, args.seed, args.budget_ms), starts=3)
    found = float(by_m[50].solution.objective)
    certificate = (found, reference, (found - reference) / reference)
    print(
        f"\ncertificate N=7 M=50: structured {found:.7f}, "
        f"reduced (SLSQP, 3 starts) {reference:.7f}, "
        f"relative difference {certificate[2]:+.1e}"
    )
    return certificate


def _targets(paper: _Paper | None, by_m, exponent, certificate, anytime, anytime_ok,
             extra: Extra | None = None) -> bool:  # fmt: skip
    """Print the targets table; True when one is measured and not met."""
    rows, oks = [], []

    def target(name: str, goal: str, measured: str, ok: bool | None) -> None:
        rows.append([name, goal, measured, verdict(ok)])
        oks.append(ok)

    if paper is not None:
        _core_targets(target, paper, by_m, exponent, certificate, anytime, anytime_ok)
    for row in extra_targets(extra) if extra is not None else ():
        target(*row)
    print("\n## Targets\n")
    print(table(["target", "goal", "measured", "verdict"], rows))
    return any(ok is False for ok in oks)


def _core_targets(target, paper: _Paper, by_m, exponent, certificate, anytime, anytime_ok) -> None:
    """Targets 1-4 and 7 of issue 9, through ``target(name, goal, measured, ok)``."""
    sqp, ga = paper.sqp, paper.ga
    default_budget = TaskDefaults().budget_ms
    headroom = default_budget / sqp.median_ms

    target("paper task sqp median", f"<= {TARGET_PAPER_MS:g} ms", f"{sqp.median_ms:.3f} ms",
           sqp.median_ms <= TARGET_PAPER_MS)  # fmt: skip
    target("Table 3 x jerk limit: optimal, objective within 1e-7", "all 18",
           "all" if paper.t3_ok else "NOT all", paper.t3_ok)  # fmt: skip
    sqp_obj, ga_obj = float(sqp.solution.objective), float(ga.solution.objective)
    target("sqp vs ga on paper task", f">= {TARGET_SPEEDUP:g}x faster, objective <=",
           f"{paper.ratio:.1f}x, {sqp_obj:.6f} vs {ga_obj:.6f}",
           paper.ratio >= TARGET_SPEEDUP and paper.sqp_not_worse)  # fmt: skip
    rr = paper.ruckig_ratio
    target("sqp / Ruckig (3 segments)", f"<= {TARGET_RUCKIG_RATIO:g}x",
           "-" if rr is None else f"{rr:.0f}x",
           None if rr is None else rr <= TARGET_RUCKIG_RATIO)  # fmt: skip
    for m, goal_ms in TARGET_M_MS.items():
        t = by_m.get(m)
        met = None if t is None else t.median_ms <= goal_ms and t.solution.status == "optimal"
        target(f"N=7, M={m} to optimal", f"<= {goal_ms:g} ms",
               "-" if t is None else f"{t.median_ms:.1f} ms ({t.solution.status})",
               met)  # fmt: skip
    target("growth exponent in M", f"<= {TARGET_EXPONENT:g}", f"{exponent:.2f}",
           None if math.isnan(exponent) else exponent <= TARGET_EXPONENT)  # fmt: skip
    target("certificate N=7 M=50: structured <= reduced optimum (1e-7)", "met",
           "-" if certificate is None else f"{certificate[2]:+.1e}",
           None if certificate is None else certificate[2] <= 1e-7)  # fmt: skip
    target("default budget / paper median", f">= {TARGET_HEADROOM:g}x",
           f"{headroom:.0f}x ({default_budget:g} ms)", headroom >= TARGET_HEADROOM)  # fmt: skip
    target("anytime M=200 at 100 ms: within budget + 10 ms and 0.5 % (cold: in budget)", "both",
           "-" if anytime is None else f"{anytime[1]} ms, {anytime[3]}", anytime_ok)  # fmt: skip


def _extra_section(args: argparse.Namespace, parts: Sequence[str]) -> Extra:
    """Issue 9's targets 5-6: the parts asked for, smaller with ``--quick``."""
    quick, extra = args.quick, Extra()
    if "moving" in parts:
        m_values = (8,) if quick else [m for m in MOVING_M if args.max_m is None or m <= args.max_m]
        moving_section(extra, 3 if quick else 30, 1 if quick else 5, m_values, 1 if quick else 3)
    if "replay" in parts:
        replay_section(extra, 1 if quick else 5)
    if "determinism" in parts:
        determinism_section(extra, 10 if quick else 30, args.seed)
    if "oneshot" in parts:
        oneshot_section(extra, 1 if quick else 5)
    return extra


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse_args(argv)
    quick = args.quick
    sqp_repeats = args.sqp_repeats or (3 if quick else 30)
    ga_repeats = args.ga_repeats or (1 if quick else 5)
    scale_repeats = args.scale_repeats or (1 if quick else 5)
    m_values = [m for m in (QUICK_M if quick else FULL_M) if args.max_m is None or m <= args.max_m]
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
    if args.only in EXTRA_PARTS:
        parts = EXTRA_PARTS if args.only == "moving" else (args.only,)
        failed = _targets(None, {}, math.nan, None, None, None, _extra_section(args, parts))
        return 1 if (args.strict and failed) else 0
    paper = _paper_section(sqp_repeats, ga_repeats)
    if args.only == "paper":
        failed = _targets(paper, {}, math.nan, None, None, None)
        if args.memory:
            failed |= not _memory_section()
        return 1 if (args.strict and failed) else 0
    by_m, exponent = _scaling_in_m(args, m_values, scale_repeats)
    _scaling_in_n(args, QUICK_N if quick else FULL_N, scale_repeats)
    if not quick:
        print("\n## Interior-point start, side by side (iterations summed / median solve ms)\n")
        rows = start_rows([m for m in (50, 200) if args.max_m is None or m <= args.max_m], 3, 3)
        print(table(["case", "paper guess, scaled", "local scaling (default)"], rows))
        print(
            "\n## Large-problem backends, side by side from the same start "
            "(iterations summed / median solve ms)\n"
        )
        m_backends = [m for m in (50, 200, 1000) if args.max_m is None or m <= args.max_m]
        rows = backend_rows([m for m in m_backends if m <= 200], 3, 3)
        rows += backend_rows([m for m in m_backends if m > 200], 2, 1)
        headers = ["case", "interior (default)", "IPOPT", "IPOPT / interior", "objective diff"]
        print(table(headers, rows))
    certificate = _certificate(args, by_m) if not quick and 50 in by_m else None
    anytime, anytime_ok = anytime_row(100.0, args.seed) if not quick else (None, None)
    if anytime is not None:
        # and as a fresh process's first plan of the shape: its solver's build not paid
        optimum = tjd.plan(random_task(7, 200, args.seed, 300_000.0)).objective
        cold, cold_ok = cold_anytime_row(100.0, args.seed, optimum)
        anytime_ok = anytime_ok and cold_ok
        print("\n## Anytime\n")
        print(table(["case", "wall ms", "status", "objective above optimum"], [anytime, cold]))
    extra = _extra_section(args, EXTRA_PARTS)
    failed = _targets(paper, by_m, exponent, certificate, anytime, anytime_ok, extra)
    if args.memory:
        failed |= not _memory_section()
    return 1 if (args.strict and failed) else 0


def _memory_section() -> bool:
    row, ok = memory_row()
    print("\n## Memory: one process, N = 32, M = 1000\n")
    print(table(["case", "wall s", "status", "iterations", "peak RSS MB"], [row]))
    print(f"\npeak RSS <= {TARGET_PEAK_RSS_MB:g} MB: {verdict(ok)}")
    return ok


if __name__ == "__main__":
    sys.exit(main())
