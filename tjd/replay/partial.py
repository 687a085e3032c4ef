"""Replay of /tjd/rejected records that cannot be re-planned: recorded in part, or
refused for their encoding."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..core.solution import SolutionStatus
from ..core.task import TaskDefaults
from ..errors import ErrorCode
from .report import CaseResult, Outcome

__all__ = ["judge_unreplayable"]


def judge_unreplayable(
    record: Mapping[str, Any], defaults: TaskDefaults, res: CaseResult
) -> CaseResult:
    """A payload recorded only in part (size, digest, first bytes) or refused for its
    encoding: re-judge what can be (the size cap, the encoding), skip the rest."""
    size = record.get("size_bytes")
    max_bytes = defaults.max_payload_bytes
    if res.recorded_code == ErrorCode.TOO_LARGE and isinstance(size, int):
        too_large = size > max_bytes
        res.replay_status = SolutionStatus.REJECTED.value
        res.replay_code = ErrorCode.TOO_LARGE.value if too_large else None
        res.outcome = Outcome.REJECTED_OK if too_large else Outcome.CHANGED
        res.regression = not too_large
        if res.regression:
            res.reasons.append(
                f"payload of {size} bytes was too_large, now fits "
                f"planner.max_payload_bytes {max_bytes}"
            )
        return res
    if record.get("encoding") and res.recorded_code == ErrorCode.INVALID_JSON:
        res.replay_status = SolutionStatus.REJECTED.value
        res.replay_code = ErrorCode.INVALID_JSON.value
        res.outcome = Outcome.REJECTED_OK
        return res
    res.outcome = Outcome.SKIPPED
    res.reasons.append(f"payload recorded in part only ({size} bytes, first bytes and sha256 kept)")
    return res
