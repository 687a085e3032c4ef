"""The planning core: pure (no Zenoh, no MCAP, no logging setup, no plotting).

- :mod:`~tjd.core.task` — the task, its limits and weights, validated once at the boundary;
  :mod:`~tjd.core.taskfile` reads one from a YAML or JSON file;
- :mod:`~tjd.core.knots` — where the spline's knots are (waypoints, virtual, free);
- :mod:`~tjd.core.spline` — the C2 cubic spline through the knots;
- :mod:`~tjd.core.problem` — the optimisation model: objective and constraints;
- :mod:`~tjd.core.solvers` — the optimisers (simultaneous NLP on CasADi, the reduced
  formulation on SLSQP, the paper's genetic algorithm);
- :mod:`~tjd.core.free_knots` — refining a plan with free knots between waypoints;
- :mod:`~tjd.core.verify` — every trajectory checked against every limit;
- :mod:`~tjd.core.trajectory`, :mod:`~tjd.core.solution` — the results;
- :mod:`~tjd.core.planner` — :func:`plan`: validation, optimiser, verification;
- :mod:`~tjd.core.sweep` — the time-jerk Pareto front.
"""
