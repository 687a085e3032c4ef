"""tjd: streaming time-jerk optimal trajectory planning for robot arms.

Packages, from the inside out:

- :mod:`tjd.core` — the planning core (task, spline, problem, solvers, verification,
  planner): pure, it imports no Zenoh, no MCAP and configures no logging;
- :mod:`tjd.recording` — the MCAP writer and reader; :mod:`tjd.replay` — recordings
  re-planned as regression tests;
- :mod:`tjd.config` — the daemon's configuration; :mod:`tjd.daemon` — the service:
  Zenoh intake, planner workers, the setpoint stream, systemd;
- :mod:`tjd.client` — a Zenoh client of the daemon; :mod:`tjd.cli` — the ``tjd`` command.

    >>> import tjd
    >>> sol = tjd.plan({"id": "demo", "joints": ["j1"], "waypoints": [[0], [1]],
    ...                 "limits": {"velocity": [1], "acceleration": [2]}})
    >>> sol.status
    'optimal'
"""

from __future__ import annotations

from .core.planner import plan, plan_payload
from .core.solution import Solution
from .core.solvers.simultaneous import build_wanted
from .core.task import BoundaryState, Limits, Task, TaskDefaults, Weights
from .core.trajectory import Trajectory
from .errors import (
    ConfigError,
    InfeasibleError,
    InputError,
    RecordingError,
    TjdError,
    VerificationError,
)

__version__ = "0.2.0"

__all__ = [
    "BoundaryState",
    "ConfigError",
    "InfeasibleError",
    "InputError",
    "Limits",
    "RecordingError",
    "Solution",
    "Task",
    "TaskDefaults",
    "TjdError",
    "Trajectory",
    "VerificationError",
    "Weights",
    "__version__",
    "build_wanted",
    "plan",
    "plan_payload",
]
