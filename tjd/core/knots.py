"""Which knot is what: the task's waypoints, the two virtual knots, free knots.

A task of M waypoints with ``free_knots`` = k has K = M + 2 + k (M - 1)
knots in this order:

    waypoint 0, virtual, k free, waypoint 1, k free, waypoint 2, ...,
    waypoint M-2, k free, virtual, waypoint M-1

The virtual knots (paper eqs. 4-5) make zero start and end velocity and
acceleration possible; free knots (positions chosen by the optimiser too)
let the cubic family approach the time-optimal motion. With k = 0 this is
the paper's model exactly: knots 1 and K-2 are the virtual ones.

Free knots split each of the paper model's intervals between its first and
last into k + 1 pieces, and ``min_interval`` bounds the paper model's
intervals: each piece is at least ``min_interval / (k + 1)``
(:meth:`KnotLayout.min_intervals`), so every gap between waypoints still
lasts at least ``min_interval`` and the k = 0 optimum, split evenly, is
always a point of the family with k (the planner starts there).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import lru_cache

import numpy as np

__all__ = ["KnotKind", "KnotLayout", "knot_layout"]


class KnotKind(str, Enum):
    """The kind of one knot, as the Solution's ``knot_kinds`` spells it."""

    WAYPOINT = "waypoint"
    VIRTUAL = "virtual"
    FREE = "free"


@dataclass(frozen=True)
class KnotLayout:
    """The knots of one task: ``kinds`` shape (K,); ``waypoint_knots`` shape (M,),
    the knot of each waypoint."""

    kinds: tuple[KnotKind, ...]
    waypoint_knots: np.ndarray
    free_knots: int = 0

    @property
    def n_knots(self) -> int:
        return len(self.kinds)

    @property
    def free_position_knots(self) -> np.ndarray:
        """Shape (F,): knots whose positions the optimiser chooses (virtual and free)."""
        return np.array(
            [i for i, kind in enumerate(self.kinds) if kind is not KnotKind.WAYPOINT], dtype=int
        )

    @property
    def virtual_knots(self) -> tuple[int, int]:
        """The two virtual knots: 1 and K-2."""
        return 1, self.n_knots - 2

    def min_intervals(self, min_interval: float) -> np.ndarray:
        """Shape (K-1,): each interval's lower bound in [s] for the task's ``min_interval``.

        The first and last intervals (to and from the virtual knots) are whole
        paper intervals: ``min_interval``; every other one is one of the
        ``free_knots`` + 1 pieces of one: ``min_interval / (free_knots + 1)``.
        With no free knots every entry is ``min_interval`` itself.
        """
        bounds = np.full(self.n_knots - 1, min_interval / (self.free_knots + 1))
        bounds[[0, -1]] = min_interval
        return bounds

    def names(self) -> list[str]:
        return [kind.value for kind in self.kinds]


@lru_cache(maxsize=256)
def knot_layout(n_waypoints: int, free_knots: int = 0) -> KnotLayout:
    """The layout for ``n_waypoints`` >= 2 waypoints and ``free_knots`` >= 0 per waypoint gap.

    Cached (a plan asks for it several times); ``waypoint_knots`` is read-only.
    """
    if n_waypoints < 2 or free_knots < 0:
        raise ValueError(
            f"need n_waypoints >= 2 and free_knots >= 0, got {n_waypoints} and {free_knots}"
        )
    kinds: list[KnotKind] = []
    waypoint_knots: list[int] = []
    for i in range(n_waypoints):
        waypoint_knots.append(len(kinds))
        kinds.append(KnotKind.WAYPOINT)
        if i == n_waypoints - 1:
            break
        if i == 0:
            kinds.append(KnotKind.VIRTUAL)
        kinds.extend([KnotKind.FREE] * free_knots)
        if i == n_waypoints - 2:
            kinds.append(KnotKind.VIRTUAL)
    index = np.array(waypoint_knots, dtype=int)
    index.flags.writeable = False
    return KnotLayout(tuple(kinds), index, free_knots)
