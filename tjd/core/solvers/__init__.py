"""Optimisers for the time-jerk problem (pure: no I/O).

- :mod:`tjd.core.solvers.simultaneous`: the default ``sqp`` method, the sparse
  simultaneous formulation on CasADi (SQP + qpOASES for small problems,
  our interior point, :mod:`tjd.core.solvers.interior`, for large ones, with
  IPOPT as its fallback);
- :mod:`tjd.core.solvers.reduced`: the reduced formulation (intervals only) on SciPy's
  SLSQP, used for tasks with position limits;
- :mod:`tjd.core.solvers.ga`: the paper's genetic algorithm.
"""

from .simultaneous import Backend, StructureKey, solve_simultaneous, structure_key, warm_up

__all__ = ["Backend", "StructureKey", "solve_simultaneous", "structure_key", "warm_up"]
