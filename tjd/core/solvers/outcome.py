"""What our iterative solvers (:mod:`.sqp`, :mod:`.interior`) share: the outcome of a
run and the sizes of a built structure."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import RowCounts, row_bounds
from .structure import StructureKey

__all__ = ["BuiltSizes", "LoopOutcome"]


@dataclass
class LoopOutcome:
    """The last iterate, whether it converged, and the latest iterates."""

    x: np.ndarray
    converged: bool
    deadline_hit: bool
    iterations: int
    message: str
    recent: list[np.ndarray] = field(default_factory=list)


@dataclass
class BuiltSizes:
    """A built structure's key, sizes and row blocks, and its rows' bounds (``lbg``, ``ubg``)."""

    key: StructureKey
    n_x: int  # variables
    n_g: int  # rows
    rows: RowCounts

    def __post_init__(self) -> None:
        # Shared, read-only, by every solve of the structure.
        self.lbg, self.ubg = row_bounds(*self.rows)
