"""What a built solver of the simultaneous formulation depends on: the problem's
structure (sizes, which limits exist, whether the jerk weight is positive) and the
backend chosen by its size. The task's numbers are parameters."""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

from ..knots import KnotLayout, knot_layout
from ..problem import Problem

__all__ = ["SMALL_PROBLEM_VARIABLES", "Backend", "StructureKey", "structure_key"]

#: Problems with at most this many decision variables use SQP + qpOASES;
#: larger ones our interior point (tools/bench_planner.py measures both sides of it).
SMALL_PROBLEM_VARIABLES = 40


class Backend(str, Enum):
    """Which CasADi solver runs the simultaneous formulation."""

    SQP_QPOASES = "sqp+qpoases"  # ours (tjd.core.solvers.sqp)
    IPOPT = "ipopt"
    INTERIOR = "interior"  # our interior point (tjd.core.solvers.interior)


@dataclass(frozen=True)
class StructureKey:
    """Everything a built solver depends on; the rest are parameters."""

    n_waypoints: int
    n_joints: int
    has_jerk_limit: bool
    uses_epigraph: bool
    backend: Backend
    free_knots: int = 0
    #: Position-limit rows in the model (:func:`structure_key`).
    has_position_limits: bool = False

    @property
    def description(self) -> str:
        """The shape in words, for messages: ``7 joints x 50 waypoints, 2 free knots per gap,
        interior``."""
        knots = f", {self.free_knots} free knots per gap" if self.free_knots else ""
        return f"{self.n_joints} joints x {self.n_waypoints} waypoints{knots}, {self.backend.value}"

    @property
    def layout(self) -> KnotLayout:
        return knot_layout(self.n_waypoints, self.free_knots)

    @property
    def n_knots(self) -> int:
        return self.n_waypoints + 2 + self.free_knots * (self.n_waypoints - 1)

    @property
    def n_intervals(self) -> int:
        return self.n_knots - 1

    @property
    def n_free_positions(self) -> int:
        """Knots whose positions are variables: the two virtual ones and the free ones."""
        return self.n_knots - self.n_waypoints

    @property
    def n_rows(self) -> int:
        """Constraint rows: continuity and boundary velocities, velocity peaks, jerk rows.

        Counts the reduced form's two jerk rows per interval and joint; the
        IPOPT model has one row and one more variable there instead, so
        ``n_variables + n_rows`` is the same for both.
        """
        k, n = self.n_knots, self.n_joints
        jerk_rows = 2 * n * (k - 1) if (self.uses_epigraph or self.has_jerk_limit) else 0
        position_rows = 2 * n * (k - 1) if self.has_position_limits else 0
        return n * k + n * (k - 1) + jerk_rows + position_rows

    @property
    def first_iteration_seconds(self) -> float:
        """A pessimistic estimate in [s] of the solver's set-up and first iteration.

        IPOPT: measured 10-31 us per variable and row (tools/bench_planner.py
        sizes, N = 7 to 32, M = 50 to 1000, on a loaded 2-core VM); 45 us
        leaves headroom. Our interior point (the multiplier estimate and one
        Newton step, two sparse LDL solves): about 1.5 us; 4 us leaves
        headroom. It depends on the sizes only, so the choice it drives is
        deterministic.
        """
        per_unit = 4e-6 if self.backend is Backend.INTERIOR else 45e-6
        return per_unit * (self.n_variables + self.n_rows)

    @property
    def build_seconds(self) -> float:
        """A pessimistic estimate in [s] of building this structure's solver, once per
        process and shape (:mod:`.cache`).

        Measured on a quiet 2-core VM (N = 7): 50-80 ms of fixed cost, then
        our interior point 20 us per variable and row (M = 200 0.15 s, M = 1000
        0.76 s) and IPOPT's free-knot models, both stages, 36-40 us (M = 50
        0.22 s, M = 200 0.96 s); twice that leaves headroom. Small problems'
        SQP: 50-165 ms (position limits the most).
        """
        if self.backend is Backend.SQP_QPOASES:
            return 0.2
        per_unit = 40e-6 if self.backend is Backend.INTERIOR else 80e-6
        return 0.1 + per_unit * (self.n_variables + self.n_rows)

    @property
    def n_variables(self) -> int:
        n = self.n_joints
        return (
            self.n_intervals
            + (self.n_knots - 2) * n
            + self.n_free_positions * n
            + (n if self.uses_epigraph else 0)
        )


def structure_key(problem: Problem, free_knots: int = 0) -> StructureKey:
    """The structure of ``problem`` with ``free_knots`` per waypoint gap.

    The backend is chosen by its size: SQP + qpOASES for small problems,
    else our interior point, except with free knots, where IPOPT converged in
    fewer iterations from the same starts (N = 7, M = 30 three seeds and
    M = 50: 63/1000/108/477 IPOPT iterations; ours stopped unconverged at
    its limit of 300 in all four; counting K's inertia at every step, it
    converged in one of them, to an optimum 1.1e-5 worse, at a higher cost
    per iteration than IPOPT's: docs/solver.md).
    Position limits are rows of the model: small problems' (SQP + qpOASES),
    and large ones' on IPOPT, whose model has them (our interior point's has
    not), free knots or not. Large position-limited tasks were planned by the reduced
    formulation on SLSQP before: N = 3, M = 13 with binding limits and a
    moving start took 8.0 s there and 0.17 s on IPOPT, to the same optimum
    (docs/solver.md, "Position limits at scale").
    """
    m, n = problem.waypoints.shape
    key = StructureKey(
        m,
        n,
        problem.limits.jerk is not None,
        problem.weights.jerk > 0.0,
        Backend.IPOPT if free_knots > 0 else Backend.INTERIOR,
        free_knots,
    )
    if key.n_variables > SMALL_PROBLEM_VARIABLES:
        if problem.has_position_limits:
            return replace(key, backend=Backend.IPOPT, has_position_limits=True)
        return key
    return replace(
        key, backend=Backend.SQP_QPOASES, has_position_limits=problem.has_position_limits
    )
