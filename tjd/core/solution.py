"""The Solution: what the planner answers for every task (docs/contracts.md)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

import numpy as np

from ..errors import ErrorCode, InfeasibleError, InputError, TjdError
from .trajectory import Trajectory

__all__ = ["STATUSES", "Solution", "SolutionStatus"]


class SolutionStatus(str, Enum):
    """A Solution's ``status`` (ruckig's ``Result`` in spirit: one enum, every layer).

    A ``str`` enum: it compares equal to its wire value and serialises as it.
    """

    OPTIMAL = "optimal"  # the optimiser converged; the trajectory meets every limit
    FEASIBLE = "feasible"  # not converged (budget, or rarely the optimisers); best verified
    INFEASIBLE = "infeasible"  # the limits cannot be met
    REJECTED = "rejected"  # not planned: see ``error.code``

    @property
    def ok(self) -> bool:
        """True when there is a trajectory to execute (``optimal``, ``feasible``)."""
        return self in (SolutionStatus.OPTIMAL, SolutionStatus.FEASIBLE)

    def __str__(self) -> str:
        return self.value


STATUSES = tuple(s.value for s in SolutionStatus)


def _round_list(arr: np.ndarray | None) -> list | None:
    return None if arr is None else np.asarray(arr, dtype=float).tolist()


@dataclass(frozen=True)
class Solution:
    """A planning result.

    For ``optimal``/``feasible``: K = M + 2 + free_knots (M - 1) knots;
    ``intervals`` shape (K-1,) in [s], ``knot_times`` shape (K,),
    ``knots`` and ``knot_accelerations`` shape (K, N), ``knot_kinds`` (K,)
    one of ``waypoint``/``virtual``/``free`` (:mod:`tjd.core.knots`); ``peak``
    holds per-joint peaks (``velocity``, ``acceleration``, ``jerk``,
    ``position_min``, ``position_max``). For ``infeasible``/
    ``rejected``: ``error`` is ``{"code", "message", "path"}`` and the
    trajectory fields are None.
    """

    task_id: str | None
    status: SolutionStatus
    error: dict[str, str] | None = None
    joints: tuple[str, ...] | None = None
    intervals: np.ndarray | None = None
    knot_times: np.ndarray | None = None
    knots: np.ndarray | None = None
    knot_accelerations: np.ndarray | None = None
    knot_kinds: tuple[str, ...] | None = None
    duration: float | None = None
    objective: float | None = None
    peak: dict[str, list[float]] | None = None
    method: str | None = None
    iterations: int | None = None
    solve_ms: float | None = None
    start_stamp_ns: int | None = None

    def __post_init__(self) -> None:
        # one vocabulary: whoever builds a Solution may pass the wire string
        object.__setattr__(self, "status", SolutionStatus(self.status))

    @property
    def ok(self) -> bool:
        """True for ``optimal`` and ``feasible``: there is a trajectory to execute."""
        return self.status.ok

    def trajectory(self) -> Trajectory:
        """The exact piecewise-cubic motion; raises TjdError when there is none."""
        if (
            not self.ok
            or self.knot_times is None
            or self.knots is None
            or self.knot_accelerations is None
        ):
            raise TjdError(
                f"solution for task {self.task_id!r} has status {self.status!r}: no trajectory"
            )
        return Trajectory(self.knot_times, self.knots, self.knot_accelerations)

    def with_start_stamp(self, stamp_ns: int | None) -> Solution:
        return replace(self, start_stamp_ns=stamp_ns)

    def with_error(self, status: SolutionStatus | str, error: Mapping[str, str]) -> Solution:
        """The same task answered with ``status`` and ``error``, trajectory dropped."""
        return Solution(
            self.task_id,
            status,
            dict(error),
            method=self.method,
            iterations=self.iterations,
            solve_ms=self.solve_ms,
        )

    @classmethod
    def from_error(
        cls,
        task_id: str | None,
        error: InputError | InfeasibleError | Mapping[str, str],
        *,
        method: str | None = None,
        solve_ms: float | None = None,
    ) -> Solution:
        """The answer to a task that was not planned: ``infeasible`` for the code
        ``infeasible``, else ``rejected``."""
        err = error.to_dict() if isinstance(error, (InputError, InfeasibleError)) else dict(error)
        infeasible = err.get("code") == ErrorCode.INFEASIBLE
        status = SolutionStatus.INFEASIBLE if infeasible else SolutionStatus.REJECTED
        return cls(task_id, status, err, method=method, solve_ms=solve_ms)

    def to_dict(self) -> dict[str, Any]:
        """The wire Solution message (JSON-ready)."""
        return {
            "task_id": self.task_id,
            "status": self.status.value,
            "error": self.error,
            "joints": None if self.joints is None else list(self.joints),
            "intervals": _round_list(self.intervals),
            "knot_times": _round_list(self.knot_times),
            "knots": _round_list(self.knots),
            "knot_accelerations": _round_list(self.knot_accelerations),
            "knot_kinds": None if self.knot_kinds is None else list(self.knot_kinds),
            "duration": self.duration,
            "objective": self.objective,
            "peak": self.peak,
            "method": self.method,
            "iterations": self.iterations,
            "solve_ms": self.solve_ms,
            "start_stamp_ns": self.start_stamp_ns,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Solution:
        """Rebuild a Solution from its wire form (as recorded or received)."""

        def arr(key: str) -> np.ndarray | None:
            value = data.get(key)
            return None if value is None else np.asarray(value, dtype=float)

        status = data.get("status")
        if status not in STATUSES:
            raise TjdError(f"solution status must be one of {', '.join(STATUSES)}, got {status!r}")
        joints = data.get("joints")
        return cls(
            task_id=data.get("task_id"),
            status=status,
            error=data.get("error"),
            joints=None if joints is None else tuple(joints),
            intervals=arr("intervals"),
            knot_times=arr("knot_times"),
            knots=arr("knots"),
            knot_accelerations=arr("knot_accelerations"),
            knot_kinds=None if data.get("knot_kinds") is None else tuple(data["knot_kinds"]),
            duration=data.get("duration"),
            objective=data.get("objective"),
            peak=data.get("peak"),
            method=data.get("method"),
            iterations=data.get("iterations"),
            solve_ms=data.get("solve_ms"),
            start_stamp_ns=data.get("start_stamp_ns"),
        )
