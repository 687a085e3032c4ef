#!/usr/bin/env python3
"""What building a shape's solver costs, once per process and shape, against the planner's
estimate (``StructureKey.build_seconds``) that decides whether a plan may wait for it.

Each shape is built in a fresh process (the cache is per process), after the
paper task has loaded CasADi and its plugins: seconds of the build alone.

    python tools/bench_builds.py            # N = 7, M = 16 .. 1000, free knots M = 10 .. 200
    python tools/bench_builds.py --quick    # smoke run: two small shapes
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import table

__all__ = ["main"]

_SCRIPT = """
import sys, time
sys.path.insert(0, sys.argv[1])
from _planner_cases import paper_task, random_task
import tjd
from tjd.core.problem import Problem
from tjd.core.solvers import simultaneous
tjd.plan(paper_task(0.02, 10_000.0))  # CasADi, its plugins and the paper shapes loaded
task = random_task(7, int(sys.argv[2]), 0, 1000.0)
key = simultaneous.structure_key(Problem(task), int(sys.argv[3]))
t0 = time.perf_counter()
simultaneous.solvers.get(key)
print(key.backend.value, key.n_variables + key.n_rows, time.perf_counter() - t0, key.build_seconds)
"""


def build_row(m: int, free_knots: int) -> list[object]:
    """N = 7, M = ``m`` with ``free_knots``: backend, size, measured and estimated build."""
    folder = str(Path(__file__).resolve().parent)
    argv = [sys.executable, "-c", _SCRIPT, folder, str(m), str(free_knots)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=True)
    backend, units, built_s, estimate_s = done.stdout.split()
    return [
        f"N=7 M={m} k={free_knots}",
        backend,
        units,
        f"{float(built_s) * 1e3:.0f}",
        f"{float(estimate_s) * 1e3:.0f}",
        f"{float(estimate_s) / float(built_s):.1f}",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run")
    args = ap.parse_args(argv)
    shapes = [(16, 0), (10, 2)] if args.quick else [(16, 0), (50, 0), (200, 0), (1000, 0)]
    if not args.quick:
        shapes += [(10, 2), (50, 2), (200, 2)]
    headers = ["shape", "backend", "variables + rows", "build ms", "estimate ms"]
    headers.append("estimate / build")
    print(table(headers, [build_row(m, k) for m, k in shapes]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
