#!/usr/bin/env python3
"""Plan a fixed corpus and write each Solution's canonical bytes (solve_ms 0) as JSON lines.

Run it against two checkouts and compare the files: a speed change of the
planner must give the same bytes for every task.

    git worktree add ../tjd-main main
    PYTHONPATH=../tjd-main python tools/same_answers.py --root ../tjd-main > main.jsonl
    PYTHONPATH=$PWD python tools/same_answers.py --root $PWD > branch.jsonl
    cmp main.jsonl branch.jsonl

Corpus: the paper task at every Table 3 ratio with and without its jerk
limit (and from a moving start, and with the paper robot's position
limits; with free knots; with limits on its waypoints' range, without and with
free knots), every recorded task of tests/data/*.mcap as the replay plans it
(plan_payload with the recording's defaults), seeded random tasks N = 1..7,
M = 2..12 with and without position limits (some binding) and from moving
starts.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def corpus(root: Path, random_count: int):
    """(name, callable returning a Solution) per case, in a fixed order."""
    sys.path.insert(0, str(root / "tools"))
    from _planner_cases import TABLE3_RATIOS, paper_task, random_task
    from _planner_extra import FIXTURES, moving_paper_task, moving_random_task, recorded_cases

    import tjd
    from tjd.core.planner import plan_payload

    cases = []
    for ratio in TABLE3_RATIOS:
        task = paper_task(ratio)
        free = tjd.Limits(task.limits.velocity, task.limits.acceleration)
        lower, upper = np.array([-170.0, -120.0, -170.0]), np.array([170.0, 120.0, 170.0])
        pos = tjd.Limits(task.limits.velocity, task.limits.acceleration, task.limits.jerk,
                         lower, upper)  # fmt: skip
        cases.append((f"paper-{ratio}", task))
        cases.append((f"paper-{ratio}-nojerk", task.with_changes(limits=free)))
        cases.append((f"paper-{ratio}-moving", moving_paper_task(ratio)))
        cases.append((f"paper-{ratio}-pos", task.with_changes(limits=pos)))
    # position limits on the waypoints' range (joint 3's 0.5 below its waypoint at -20)
    rates = paper_task(0.02).limits
    tight = tjd.Limits(rates.velocity, rates.acceleration, rates.jerk,
                       np.array([0.0, -10.0, -20.5]), np.array([120.0, 100.0, 70.0]))  # fmt: skip
    for ratio in (0.02, 0.0):  # free knots (IPOPT), without and with those limits
        cases.append((f"paper-{ratio}-free-knots", paper_task(ratio).with_changes(free_knots=1)))
        cases.append((f"paper-{ratio}-tight", paper_task(ratio).with_changes(limits=tight)))
        for k in (1, 2):
            limited = paper_task(ratio).with_changes(limits=tight, free_knots=k)
            cases.append((f"paper-{ratio}-tight-free-knots-{k}", limited))
    out = [(name, lambda t=t: tjd.plan(t)) for name, t in cases]
    for name, msg, _rec, defaults in recorded_cases(sorted(FIXTURES.glob("*.mcap"))):
        out.append((f"fixture-{name}-{msg['id']}", lambda m=msg, d=defaults: plan_payload(m, d)))
    rng = np.random.default_rng(20261217)
    for i in range(random_count):
        n, m, seed = int(rng.integers(1, 8)), int(rng.integers(2, 13)), int(rng.integers(10_000))
        kind = i % 4  # rest, moving, position limits (wide), position limits (tight)
        task = (moving_random_task if kind == 1 else random_task)(n, m, seed, 10_000.0)
        if kind >= 2:
            wp = task.waypoints
            low, high = (0.5, 20.0) if kind == 2 else (0.01, 1.5)
            margin = rng.uniform(low, high, size=(2, n))
            lim = task.limits
            lower, upper = wp.min(axis=0) - margin[0], wp.max(axis=0) + margin[1]
            limits = tjd.Limits(lim.velocity, lim.acceleration, lim.jerk, lower, upper)
            task = task.with_changes(limits=limits)
        ratio = float(rng.choice([0.5, 0.2, 0.05, 0.02, 0.0]))
        task = task.with_changes(weights=tjd.Weights(1.0, ratio))
        out.append((f"random-{i}-{task.id}-k{kind}", lambda t=task: tjd.plan(t)))
    return out


def canonical(sol) -> str:
    return json.dumps({**sol.to_dict(), "solve_ms": 0.0}, sort_keys=True, separators=(",", ":"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="the checkout's tools/ is used")
    parser.add_argument("--random", type=int, default=160, help="seeded random tasks")
    args = parser.parse_args()
    cases = corpus(args.root, args.random)
    print(f"tjd from {sys.modules['tjd'].__file__}", file=sys.stderr)
    for name, run in cases:
        print(json.dumps({"case": name, "solution": canonical(run())}))


if __name__ == "__main__":
    main()
