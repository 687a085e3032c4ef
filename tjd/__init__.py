"""tjd: streaming time-jerk optimal trajectory planning for robot arms.

The planning core (:mod:`tjd.task`, :mod:`tjd.spline`, :mod:`tjd.problem`,
:mod:`tjd.sqp`, :mod:`tjd.ga`, :mod:`tjd.verify`, :mod:`tjd.trajectory`)
is pure: it imports no Zenoh, no MCAP and configures no logging. The daemon,
recorder and CLI sit around it.

    >>> import tjd
    >>> sol = tjd.plan({"id": "demo", "joints": ["j1"], "waypoints": [[0], [1]],
    ...                 "limits": {"velocity": [1], "acceleration": [2]}})
    >>> sol.status
    'optimal'
"""

from __future__ import annotations

from .errors import (
    ConfigError,
    InfeasibleError,
    InputError,
    RecordingError,
    TjdError,
    VerificationError,
)
from .planner import plan, plan_payload
from .solution import Solution
from .task import BoundaryState, Limits, Task, TaskDefaults, Weights
from .trajectory import Trajectory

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
    "plan",
    "plan_payload",
]
