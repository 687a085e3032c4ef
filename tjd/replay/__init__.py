"""Replay of MCAP recordings as regression tests: re-plan every recorded task, compare.

:mod:`~tjd.replay.runner` reads the files and pairs tasks with their
solutions, :mod:`~tjd.replay.compare` judges one case,
:mod:`~tjd.replay.report` holds the results.
"""

from .compare import OPTIMAL_BUDGET_SCALE, STATE_CODES, ReplayOptions
from .report import OUTCOMES, CaseKind, CaseResult, FileResult, Outcome, ReplayReport
from .runner import defaults_from_config_text, replay_paths, replay_recordings

__all__ = [
    "OPTIMAL_BUDGET_SCALE",
    "OUTCOMES",
    "STATE_CODES",
    "CaseKind",
    "CaseResult",
    "FileResult",
    "Outcome",
    "ReplayOptions",
    "ReplayReport",
    "defaults_from_config_text",
    "replay_paths",
    "replay_recordings",
]
