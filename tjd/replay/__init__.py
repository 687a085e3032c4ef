"""Replay of MCAP recordings as regression tests: re-plan every recorded task, compare."""

from .runner import (
    OPTIMAL_BUDGET_SCALE,
    OUTCOMES,
    STATE_CODES,
    CaseResult,
    FileResult,
    ReplayReport,
    check_limits,
    defaults_from_config_text,
    replay_paths,
    replay_recordings,
)

__all__ = [
    "OPTIMAL_BUDGET_SCALE",
    "OUTCOMES",
    "STATE_CODES",
    "CaseResult",
    "FileResult",
    "ReplayReport",
    "check_limits",
    "defaults_from_config_text",
    "replay_paths",
    "replay_recordings",
]
