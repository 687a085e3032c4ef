#!/usr/bin/env python3
"""Against peers: tjd next to Ruckig and TOPP-RA on the same waypoints and limits.

Everything is measured side by side in one run on this machine; the peers
are benchmark-only dependencies (``pip install ruckig toppra``, the
``bench`` extra) and tjd itself never imports them.

Comparison 1, Ruckig (community version, offline ``calculate``): Ruckig
cannot pass through intermediate waypoints without its cloud/pro API, so it
plans every waypoint-to-waypoint segment from rest to rest (velocity and
acceleration 0 at both ends), all joints time-synchronised (Ruckig's
default), and the segment durations are summed. tjd plans its minimum-time
trajectory under the same velocity, acceleration and jerk limits (weights
time 1, jerk 0, min_interval 0.001 s), flying through the waypoints. Ratio
``tjd/ruckig`` = tjd duration / Ruckig duration: below 1 tjd is faster.
Jerk limits are swept (20 ... 1000 deg/s^3, equal for every joint) on the
paper's task and on seeded random 6-DOF tasks with M = 4..8 waypoints.

Comparison 2, TOPP-RA (velocity and acceleration limits only): the path is
toppra's ``SplineInterpolator`` (scipy not-a-knot cubic) through the
waypoints, path parameter = cumulative chord length (Euclidean norm of the
joint step) normalised to [0, 1] (``--path-parameter uniform`` for 0..M-1
equally spaced); ``JointVelocityConstraint`` + ``JointAccelerationConstraint``,
algorithm ``TOPPRA`` with its automatic grid and solver, and
``compute_trajectory(0, 0)`` (default output ``ParametrizeSpline``: a C2
cubic spline in time through the grid points). Its jerk is the exact third
derivative of that output spline (piecewise constant) and, as a
cross-check, the finite difference of its acceleration sampled at 1 kHz.
Peak velocity and acceleration of the output are reported against the
limits (the spline fitted through the grid can overshoot them), and so is
the acceleration at t = 0 and t = T (TOPP-RA starts and stops at rest in
velocity only). For the paper task the same problem is also solved with
toppra's other output, ``ParametrizeConstAccel`` (its duration and peak
acceleration are printed; its acceleration is piecewise constant, so its
jerk is unbounded). Beside TOPP-RA: tjd minimum time with jerk limit
400 deg/s^3, tjd with the time-jerk trade-off (weights time 1, jerk 0.02,
jerk limit 400), and tjd minimum time with no jerk limit (the
like-for-like case).

Solve time: wall time (time.perf_counter) of one complete solve, median
over repeats after one untimed warm-up (random tasks: ``--random-repeats``
timed runs, no warm-up): ``tjd.plan`` on a validated Task;
Ruckig: building the inputs and ``calculate`` for every segment; TOPP-RA:
building the path, constraints and algorithm (grid choice included) and
``compute_trajectory``. The machine is shared: medians, not means.

Every tjd trajectory is checked by :func:`tjd.core.verify.verify_trajectory` and
:func:`tjd.core.verify.dense_check`; every Ruckig trajectory is sampled (about
1 kHz) and checked against its limits and targets.

    python tools/bench_peers.py              # full run (a few minutes)
    python tools/bench_peers.py --markdown   # the same as markdown for the README
    python tools/bench_peers.py --quick      # smoke run, seconds
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
import _peers
from _common import median_ms
from _peer_tables import (
    Bench,
    Run,
    ruckig_paper,
    ruckig_random,
    solve_times,
    toppra_paper,
    toppra_random,
)
from _peers import *  # noqa: F403 - the cases and peers, re-exported: this benchmark's API

__all__ = ["JERK_SWEEP", "QUICK_JERKS", "TOPPRA_JERK", "main", "median_ms", *_peers.__all__]

JERK_SWEEP: tuple[float, ...] = (20.0, 50.0, 100.0, 200.0, 400.0, 1000.0)
QUICK_JERKS: tuple[float, ...] = (50.0, 400.0)
TOPPRA_JERK = 400.0  # tjd's jerk limit in the TOPP-RA comparison [deg/s^3]
# ---------------------------------------------------------------- the command line


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: 2 jerk limits, 2 random tasks, 1 repeat"
    )
    parser.add_argument(
        "--markdown", action="store_true", help="print markdown tables (for the README)"
    )
    parser.add_argument(
        "--jerks",
        type=float,
        nargs="+",
        default=None,
        help="jerk limits to sweep in [deg/s^3] (default 20 50 100 200 400 1000)",
    )
    parser.add_argument(
        "--tasks",
        type=int,
        default=None,
        help="number of random 6-DOF tasks (default 20; 2 with --quick)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random tasks (default 0)")
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed runs per paper-task solve (default 5; 1 with --quick)",
    )
    parser.add_argument(
        "--random-repeats", type=int, default=1, help="timed runs per random-task solve (default 1)"
    )
    parser.add_argument(
        "--ruckig-repeats",
        type=int,
        default=None,
        help="timed Ruckig runs per case (default 200; 20 with --quick)",
    )
    parser.add_argument(
        "--path-parameter",
        choices=("chord", "uniform"),
        default="chord",
        help="TOPP-RA path parameter of the waypoints (default chord)",
    )
    parser.add_argument(
        "--toppra-gridpoints",
        type=int,
        default=None,
        help="TOPP-RA grid size (default: toppra's automatic grid)",
    )
    parser.add_argument(
        "--free-knots",
        type=int,
        default=0,
        help="tjd's free knots per waypoint gap (default 0: the paper's model)",
    )
    parser.add_argument(
        "--toppra-jerk",
        type=float,
        default=TOPPRA_JERK,
        help=f"tjd's jerk limit in the TOPP-RA comparison [deg/s^3] (default {TOPPRA_JERK:g})",
    )
    parser.add_argument(
        "--joints",
        type=int,
        default=_peers.RANDOM_JOINTS,
        help=f"joints of the random tasks (default {_peers.RANDOM_JOINTS})",
    )
    return parser.parse_args(argv)


def _header(run: Run, repeats: int, ruckig_repeats: int) -> None:
    args, quick = run.args, run.args.quick
    title = "tjd against peers (Ruckig, TOPP-RA)" + (" (--quick)" if quick else "")
    print(f"### {title}" if run.md else f"# {title}")
    versions = ", ".join(
        f"{p} {importlib.metadata.version(p)}" for p in ("ruckig", "toppra", "numpy", "scipy")
    )
    print(
        f"\npython {platform.python_version()}, {versions}, {platform.machine()}, "
        f"{os.cpu_count()} cpus; tjd sqp with {args.free_knots} free knots per gap, "
        f"min_interval {_peers.MIN_INTERVAL} s, budget {_peers.BUDGET_MS:g} ms; "
        f"paper-task solve times: median of {repeats} (tjd, TOPP-RA) after a warm-up; "
        "Ruckig: median of "
        f"{ruckig_repeats} after a warm-up, every case; random tasks: seed {args.seed}, "
        f"{len(run.randoms)} tasks, {args.joints} joints, M = 4..8, "
        f"{args.random_repeats} timed run(s) each."
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its tables; exit 0, 1 when a tjd or Ruckig trajectory failed
    its check, 2 when a peer is missing."""
    args = parse_args(argv)
    ok, why = _peers.peers_available()
    if not ok:
        print(f"bench_peers: {why}", file=sys.stderr)
        return 2
    quick = args.quick
    jerks = tuple(args.jerks) if args.jerks else (QUICK_JERKS if quick else JERK_SWEEP)
    n_tasks = args.tasks if args.tasks is not None else (2 if quick else 20)
    repeats = args.repeats or (1 if quick else 5)
    ruckig_repeats = args.ruckig_repeats or (20 if quick else 200)
    bench = Bench(
        repeats,
        max(1, args.random_repeats),
        ruckig_repeats,
        args.path_parameter,
        args.toppra_gridpoints,
        args.free_knots,
    )
    randoms = [_peers.random_case(args.seed, i, args.joints) for i in range(n_tasks)]
    run = Run(args, bench, jerks, _peers.paper_case(), randoms)
    _header(run, repeats, ruckig_repeats)
    ruckig_paper(run)
    if randoms:
        ruckig_random(run)
    toppra_paper(run)
    if randoms:
        toppra_random(run)
    solve_times(run)
    if run.failures:
        print("\nFAILED verification:\n" + "\n".join(run.failures), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
