"""tools/bench_peers.py's tables: tjd, Ruckig and TOPP-RA solved (once each, memoised) and
printed side by side."""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from _common import median_ms, table
from _peers import (
    Case,
    RuckigResult,
    ToppraResult,
    analyse_toppra,
    check_ruckig,
    check_tjd,
    dense_jerk_fd,
    plan_tjd,
    ruckig_rest_to_rest,
    tjd_task,
    toppra_const_accel,
    toppra_solve,
)

from tjd.core.solution import Solution

__all__ = [
    "TRADE_OFF",
    "Bench",
    "Run",
    "ruckig_paper",
    "ruckig_random",
    "solve_times",
    "toppra_paper",
    "toppra_random",
]

TRADE_OFF = 0.02  # jerk weight of the time-jerk trade-off row


def _per_joint(values: Sequence[float] | np.ndarray, digits: int = 1) -> str:
    return " / ".join(f"{float(v):.{digits}f}" for v in values)


def _ms(value: float) -> str:
    return f"{value:.3f}" if value < 1.0 else f"{value:.1f}"


def _jerk_label(jerk: float) -> str:
    return f"{jerk:g}"


def _fmt_ratio(r: float) -> str:
    return f"{r:.3f}"


def _section(title: str, markdown: bool) -> str:
    return f"\n### {title}\n" if markdown else f"\n== {title} =="


class Bench:
    """Runs and memoises every solve, so a case asked for by two tables is solved (and timed)
    once."""

    def __init__(
        self,
        repeats: int,
        random_repeats: int,
        ruckig_repeats: int,
        kind: str,
        gridpoints: int | None,
        free_knots: int = 0,
    ) -> None:
        self.repeats, self.random_repeats = repeats, random_repeats
        self.ruckig_repeats = ruckig_repeats
        self.free_knots = free_knots
        self.kind, self.gridpoints = kind, gridpoints
        self._memo: dict[tuple[Any, ...], Any] = {}

    def tjd(
        self, case: Case, jerk: float | None, weight_jerk: float
    ) -> tuple[float, Solution, str]:
        """(median solve ms, solution, verified) for tjd on ``case``."""
        key = ("tjd", case.name, jerk, weight_jerk)
        if key not in self._memo:
            task = tjd_task(case, jerk=jerk, weight_jerk=weight_jerk, free_knots=self.free_knots)
            reps = self.repeats if case.name == "paper" else self.random_repeats
            ms, sol = median_ms(lambda: plan_tjd(task), reps, warm_up=case.name == "paper")
            self._memo[key] = (ms, sol, check_tjd(sol, task))
        return self._memo[key]

    def ruckig(self, case: Case, jerk: float) -> tuple[float, RuckigResult, str]:
        """(median solve ms, result, checked) for Ruckig on ``case``."""
        key = ("ruckig", case.name, jerk)
        if key not in self._memo:
            ms, res = median_ms(lambda: ruckig_rest_to_rest(case, jerk), self.ruckig_repeats)
            self._memo[key] = (ms, res, check_ruckig(case, jerk, res))
        return self._memo[key]

    def toppra(self, case: Case) -> tuple[float, ToppraResult]:
        """(median solve ms, result) for TOPP-RA on ``case``."""
        key = ("toppra", case.name)
        if key not in self._memo:
            reps = self.repeats if case.name == "paper" else self.random_repeats
            ms, (traj, n_grid) = median_ms(
                lambda: toppra_solve(case, self.kind, self.gridpoints),
                reps,
                warm_up=case.name == "paper",
            )
            self._memo[key] = (ms, analyse_toppra(traj, n_grid))
        return self._memo[key]


@dataclass
class Run:
    """One run's settings, cases and the failures its tables found."""

    args: argparse.Namespace
    bench: Bench
    jerks: tuple[float, ...]
    paper: Case
    randoms: list[Case]
    failures: list[str] = field(default_factory=list)

    @property
    def md(self) -> bool:
        return self.args.markdown

    @property
    def toppra_jerk(self) -> float:
        return self.args.toppra_jerk

    def variants(self) -> list[tuple[str, float | None, float]]:
        """The tjd rows beside TOPP-RA: (label, jerk limit, jerk weight)."""
        tj = self.toppra_jerk
        return [
            (f"tjd min-time jerk {tj:g}", tj, 0.0),
            (f"tjd trade-off {TRADE_OFF:g} jerk {tj:g}", tj, TRADE_OFF),
            ("tjd min-time no jerk limit", None, 0.0),
        ]

    def print_table(self, headers: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
        print(table(headers, rows, self.md))

    def note(self, text: str) -> None:
        """A line under a table (after a blank line in markdown)."""
        print(("\n" if self.md else "") + text)


# ---------------------------------------------------------------- the tables


def ruckig_paper(run: Run) -> None:
    """1a: Ruckig rest to rest against tjd minimum time, paper task, every jerk limit."""
    title = "Ruckig rest-to-rest at every waypoint vs tjd minimum time (weights 1/0), paper task"
    print(_section(title, run.md))
    rows = []
    for jerk in run.jerks:
        t_ms, sol, verified = run.bench.tjd(run.paper, jerk, 0.0)
        r_ms, rk, checked = run.bench.ruckig(run.paper, jerk)
        if verified != "yes":
            run.failures.append(f"paper jerk {jerk:g}: {verified}")
        if checked != "yes":
            run.failures.append(f"paper jerk {jerk:g} ruckig: {checked}")
        rows.append(
            [
                f"paper jerk {_jerk_label(jerk)}",
                f"{sol.duration:.4f}",
                f"{rk.duration:.4f}",
                _fmt_ratio(sol.duration / rk.duration),
                "tjd" if sol.duration < rk.duration else "ruckig",
                sol.status,
                verified,
                checked,
                _ms(t_ms),
                _ms(r_ms),
                f"{t_ms / r_ms:.0f}",
            ]
        )
    run.print_table(
        [
            "case",
            "tjd [s]",
            "ruckig [s]",
            "tjd/ruckig",
            "faster",
            "tjd status",
            "tjd verified",
            "ruckig checked",
            "tjd ms",
            "ruckig ms",
            "tjd/ruckig ms",
        ],
        rows,
    )


def _ruckig_random_row(run: Run, jerk: float) -> list[object]:
    ratios, t_list, r_list, n_verified, n_checked = [], [], [], 0, 0
    for case in run.randoms:
        t_ms, sol, verified = run.bench.tjd(case, jerk, 0.0)
        r_ms, rk, checked = run.bench.ruckig(case, jerk)
        if verified == "yes":
            n_verified += 1
        else:
            run.failures.append(f"{case.name} jerk {jerk:g}: {verified}")
        if checked == "yes":
            n_checked += 1
        else:
            run.failures.append(f"{case.name} jerk {jerk:g} ruckig: {checked}")
        ratios.append(sol.duration / rk.duration)
        t_list.append(t_ms)
        r_list.append(r_ms)
    n = len(run.randoms)
    return [
        f"random jerk {_jerk_label(jerk)}",
        n,
        _fmt_ratio(statistics.median(ratios)),
        _fmt_ratio(min(ratios)),
        _fmt_ratio(max(ratios)),
        f"{sum(r < 1.0 for r in ratios)}/{len(ratios)}",
        f"{n_verified}/{n}",
        f"{n_checked}/{n}",
        _ms(statistics.median(t_list)),
        _ms(statistics.median(r_list)),
    ]


def ruckig_random(run: Run) -> None:
    """1b: the same on the random tasks, and the ratio by number of waypoints."""
    n, joints = len(run.randoms), run.args.joints
    title = f"Ruckig vs tjd minimum time on {n} random {joints}-DOF tasks (M = 4..8)"
    print(_section(title, run.md))
    run.print_table(
        [
            "case",
            "tasks",
            "tjd/ruckig median",
            "min",
            "max",
            "tjd faster",
            "tjd verified",
            "ruckig checked",
            "tjd ms median",
            "ruckig ms median",
        ],
        [_ruckig_random_row(run, jerk) for jerk in run.jerks],
    )
    by_m: dict[int, list[float]] = {}
    jerk_ref = run.toppra_jerk if run.toppra_jerk in run.jerks else run.jerks[-1]
    for case in run.randoms:
        sol = run.bench.tjd(case, jerk_ref, 0.0)[1]
        by_m.setdefault(case.n_waypoints, []).append(
            sol.duration / run.bench.ruckig(case, jerk_ref)[1].duration
        )
    run.note(
        f"tjd/ruckig median by M at jerk {jerk_ref:g}: "
        + ", ".join(
            f"M={m}: {statistics.median(v):.3f} (n={len(v)})" for m, v in sorted(by_m.items())
        )
    )


def _toppra_paper_rows(run: Run) -> tuple[ToppraResult, list[list[object]]]:
    paper = run.paper
    p_ms, tp = run.bench.toppra(paper)
    rows: list[list[object]] = [
        [
            "TOPP-RA",
            f"{tp.duration:.4f}",
            "1.000",
            _per_joint(tp.peak_jerk, 0),
            _per_joint(tp.peak_jerk_fd, 0),
            _per_joint(tp.peak_velocity / paper.velocity, 3),
            _per_joint(tp.peak_acceleration / paper.acceleration, 3),
            f"{tp.end_acceleration:.1f}",
            "-",
            _ms(p_ms),
        ]
    ]
    for label, jerk, wj in run.variants():
        t_ms, sol, verified = run.bench.tjd(paper, jerk, wj)
        if verified != "yes":
            run.failures.append(f"{label}: {verified}")
        traj = sol.trajectory()
        rows.append(
            [
                label,
                f"{sol.duration:.4f}",
                _fmt_ratio(sol.duration / tp.duration),
                _per_joint(sol.peak["jerk"], 0),
                _per_joint(dense_jerk_fd(traj), 0),
                _per_joint(np.asarray(sol.peak["velocity"]) / paper.velocity, 3),
                _per_joint(np.asarray(sol.peak["acceleration"]) / paper.acceleration, 3),
                f"{float(np.max(np.abs(traj.accelerations[[0, -1]]))):.1f}",
                verified,
                _ms(t_ms),
            ]
        )
    return tp, rows


def toppra_paper(run: Run) -> None:
    """2: TOPP-RA (velocity and acceleration only) against tjd, paper task."""
    print(_section("TOPP-RA (velocity + acceleration only) vs tjd, paper task", run.md))
    tp, rows = _toppra_paper_rows(run)
    run.print_table(
        [
            "planner",
            "duration [s]",
            "/ TOPP-RA",
            "peak jerk (exact)",
            "peak jerk (1 kHz FD)",
            "peak v / limit",
            "peak a / limit",
            "max abs a(0), a(T)",
            "verified",
            "solve ms",
        ],
        rows,
    )
    run.note(
        f"TOPP-RA: path parameter {run.args.path_parameter}, {tp.gridpoints} grid points, "
        "output ParametrizeSpline; peaks per joint j1 / j2 / j3 (jerk in deg/s^3)."
    )
    ca_duration, ca_acc = toppra_const_accel(
        run.paper, kind=run.args.path_parameter, gridpoints=run.args.toppra_gridpoints
    )
    run.note(
        "TOPP-RA with output ParametrizeConstAccel instead (same run): "
        f"duration {ca_duration:.4f} s, peak a / limit {_per_joint(ca_acc, 3)}, "
        "but its acceleration is piecewise constant (jerk unbounded)."
    )


def _toppra_random_stats(run: Run) -> dict[str, dict[str, list[float]]]:
    """Per planner: duration / TOPP-RA, peak jerk / jerk limit, peak a / limit, solve ms."""
    per: dict[str, dict[str, list[float]]] = {}

    def add(label: str, ratio: float, jerk: float, acc: float, ms: float) -> None:
        entry = per.setdefault(label, {"ratio": [], "jerk": [], "acc": [], "ms": []})
        for key, value in (("ratio", ratio), ("jerk", jerk), ("acc", acc), ("ms", ms)):
            entry[key].append(value)

    tj = run.toppra_jerk
    for case in run.randoms:
        p_ms, tpc = run.bench.toppra(case)
        add(
            "TOPP-RA",
            1.0,
            float(np.max(tpc.peak_jerk / tj)),
            float(np.max(tpc.peak_acceleration / case.acceleration)),
            p_ms,
        )
        for label, jerk, wj in run.variants():
            t_ms, sol, verified = run.bench.tjd(case, jerk, wj)
            if verified != "yes":
                run.failures.append(f"{case.name} {label}: {verified}")
            add(
                label,
                sol.duration / tpc.duration,
                float(np.max(np.asarray(sol.peak["jerk"]) / tj)),
                float(np.max(np.asarray(sol.peak["acceleration"]) / case.acceleration)),
                t_ms,
            )
    return per


def toppra_random(run: Run) -> None:
    """2b: TOPP-RA against tjd on the random tasks."""
    title = f"TOPP-RA vs tjd on the {len(run.randoms)} random {run.args.joints}-DOF tasks"
    print(_section(title, run.md))
    rows = [
        [
            label,
            _fmt_ratio(statistics.median(v["ratio"])),
            _fmt_ratio(min(v["ratio"])),
            _fmt_ratio(max(v["ratio"])),
            f"{statistics.median(v['jerk']):.2f}",
            f"{max(v['acc']):.3f}",
            _ms(statistics.median(v["ms"])),
        ]
        for label, v in _toppra_random_stats(run).items()
    ]
    run.print_table(
        [
            "planner",
            "duration / TOPP-RA median",
            "min",
            "max",
            f"peak jerk / {run.toppra_jerk:g} median",
            "worst peak a / limit",
            "solve ms median",
        ],
        rows,
    )


def solve_times(run: Run) -> None:
    """3: every solver's solve times side by side."""
    tj, bench = run.toppra_jerk, run.bench
    print(_section(f"Solve times, same run (jerk limit {tj:g} where it applies)", run.md))
    t_ref = bench.tjd(run.paper, tj, 0.0)[0]
    entries: list[tuple[str, Callable[[Case], float]]] = [
        (f"tjd sqp, min-time jerk {tj:g}", lambda c: bench.tjd(c, tj, 0.0)[0]),
        (
            f"tjd sqp, trade-off {TRADE_OFF:g} jerk {tj:g}",
            lambda c: bench.tjd(c, tj, TRADE_OFF)[0],
        ),
        ("tjd sqp, min-time no jerk limit", lambda c: bench.tjd(c, None, 0.0)[0]),
        (f"ruckig, rest-to-rest jerk {tj:g}", lambda c: bench.ruckig(c, tj)[0]),
        ("toppra, TOPPRA", lambda c: bench.toppra(c)[0]),
    ]
    rows = []
    for label, get in entries:
        p = get(run.paper)
        rnd = statistics.median(get(c) for c in run.randoms) if run.randoms else float("nan")
        rows.append([label, _ms(p), f"{p / t_ref:.3g}", _ms(rnd) if run.randoms else "-"])
    run.print_table(
        ["solver", "paper median ms", "x tjd min-time", "random median ms (over tasks)"], rows
    )
