"""Replay of /tjd/rejected records that cannot be re-planned: recorded in part, or refused for their encoding."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["judge_unreplayable"]


def judge_unreplayable(record: Mapping[str, Any], defaults: Any, res: Any) -> Any:
    """A payload recorded only in part (size, digest, first bytes) or refused for its
    encoding: re-judge what can be (the size cap, the encoding), skip the rest."""
    size = record.get("size_bytes")
    max_bytes = getattr(defaults, "max_payload_bytes", None)
    if res.recorded_code == "too_large" and isinstance(size, int) and isinstance(max_bytes, int):
        res.replay_status, res.replay_code = "rejected", ("too_large" if size > max_bytes else None)
        res.outcome = "rejected-ok" if size > max_bytes else "changed"
        res.regression = size <= max_bytes
        if res.regression:
            res.reasons.append(
                f"payload of {size} bytes was too_large, now fits planner.max_payload_bytes {max_bytes}"
            )
        return res
    if record.get("encoding") and res.recorded_code == "invalid_json":
        res.replay_status, res.replay_code, res.outcome = "rejected", "invalid_json", "rejected-ok"
        return res
    res.outcome = "skipped"
    res.reasons.append(f"payload recorded in part only ({size} bytes, first bytes and sha256 kept)")
    return res
