"""The trade-off curve: duration against the sum of per-joint peak |jerk| over weight ratios.

Each point is a verified plan of the same task with weights time 1 and jerk
``ratio`` (the paper's K_J/K_T). The knee of the curve, suggested to the
user, is the point farthest from the chord between the curve's ends in
normalised coordinates: where a little more time stops buying much less
jerk. Pure: no plotting here (see :mod:`tjd.plotting`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .planner import plan_built
from .solution import Solution
from .task import Task, Weights

__all__ = ["DEFAULT_RATIOS", "PAPER_RATIOS", "Sweep", "SweepPoint", "sweep"]

#: The weight ratios K_J/K_T of the paper's Table 3.
PAPER_RATIOS = (0.5, 0.4, 0.3, 0.2, 0.15, 0.1, 0.05, 0.02, 0.0)
#: A denser default: the paper's ratios and a few between them.
DEFAULT_RATIOS = (1.0, 0.5, 0.4, 0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.03, 0.02, 0.01, 0.005, 0.0)


@dataclass(frozen=True)
class SweepPoint:
    """One plan: ``ratio`` = w_jerk / w_time, ``duration`` in [s], ``jerk_sum`` in [u/s^3]."""

    ratio: float
    free_knots: int
    solution: Solution

    @property
    def duration(self) -> float:
        return float(self.solution.duration)

    @property
    def jerk_sum(self) -> float:
        return float(np.sum(self.solution.peak["jerk"]))


@dataclass(frozen=True)
class Sweep:
    """All points, by free knots then ratio; ``knee`` indexes ``points``
    (None with fewer than 3 per curve)."""

    points: tuple[SweepPoint, ...]
    knee: int | None


def sweep(
    task: Task, ratios: Sequence[float] = DEFAULT_RATIOS, free_knots: Sequence[int] = (0,)
) -> Sweep:
    """Plan ``task`` at every ratio and free-knot count (each plan verified by the planner)."""
    points = []
    for k in free_knots:
        for ratio in sorted({float(r) for r in ratios}, reverse=True):
            changed = task.with_changes(weights=Weights(1.0, ratio), free_knots=int(k))
            points.append(SweepPoint(ratio, int(k), plan_built(changed)))
    return Sweep(
        tuple(points),
        _knee([p for p in points if p.solution.ok and p.free_knots == free_knots[-1]], points),
    )


def _knee(curve: list[SweepPoint], points: list[SweepPoint]) -> int | None:
    """Index in ``points`` of the curve's point farthest from its end-to-end chord
    (normalised axes)."""
    if len(curve) < 3:
        return None
    xy = np.array([[p.duration, p.jerk_sum] for p in curve])
    span = np.ptp(xy, axis=0)
    span[span == 0.0] = 1.0
    xy = (xy - xy.min(axis=0)) / span
    a, b = xy[0], xy[-1]
    chord = (b - a) / (np.linalg.norm(b - a) or 1.0)
    rel = xy - a
    distance = np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0])
    return points.index(curve[int(np.argmax(distance))])
