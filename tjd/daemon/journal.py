"""What the daemon records about the tasks and plan queries it answers (tjd.recording).

Every task and plan query goes into the recording as received: its decoded
JSON on ``/tjd/task``, or, when it was not a JSON object, its bytes on
``/tjd/rejected`` with the error that answered it; then its one Solution on
``/tjd/solution``. A replace task is recorded as planned (from the hand-over
state), so that replay re-plans what was planned. Without a recorder
(``recording.enabled: false``, or it could not start) every call is a no-op.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from ..core.solution import Solution
from ..core.task import Task
from ..errors import ErrorCode
from ..recording.writer import Recorder
from .intake import Refused

__all__ = ["Journal"]

#: The error recorded for a payload that is JSON but no object, answered without one.
_NOT_AN_OBJECT = {"code": ErrorCode.INVALID_TASK.value, "message": "not a JSON object", "path": ""}


class Journal:
    """Records for one daemon on ``prefix`` through ``recorder`` (None: records nothing)."""

    def __init__(self, recorder: Recorder | None, prefix: str) -> None:
        self.recorder = recorder
        self.task_key = f"{prefix}/task"
        self.plan_key = f"{prefix}/plan"

    def task(self, value: Any, payload: bytes, answer: Solution | None, received_ns: int) -> None:
        """A task from ``<prefix>/task`` as received (``answer``: its Solution when already
        known)."""
        if self.recorder is None:
            return
        if isinstance(value, dict):
            self.recorder.record("/tjd/task", value, log_time_ns=received_ns)
            return
        error = (answer.error if answer is not None else None) or _NOT_AN_OBJECT
        self.recorder.record_rejected(payload, error, key=self.task_key, log_time_ns=received_ns)

    def planned(self, task: Task, received_ns: int) -> None:
        """A replace task as planned: from the hand-over state, with the budget left."""
        if self.recorder is not None:
            self.recorder.record("/tjd/task", task.to_dict(), log_time_ns=received_ns)

    def query(self, value: Any, received_ns: int) -> None:
        """A plan query's task as received, when it is a JSON object (before it is planned)."""
        if self.recorder is not None and isinstance(value, dict):
            self.recorder.record("/tjd/task", value, log_time_ns=received_ns)

    def query_answered(
        self,
        value: Any,
        payload: bytes,
        answer: Solution,
        message: Mapping[str, Any],
        received_ns: int,
    ) -> None:
        """A plan query's answer (``message``: ``answer`` on the wire), after its payload when
        that was not a JSON object."""
        if self.recorder is None:
            return
        if not isinstance(value, dict):
            self.recorder.record_rejected(
                payload,
                answer.error or _NOT_AN_OBJECT,
                key=self.plan_key,
                log_time_ns=received_ns,
            )
        self.solution(message)

    def refused(self, ref: Refused, key: str, received_ns: int) -> None:
        """A payload refused before decoding: its size, digest and first bytes only."""
        if self.recorder is not None:
            self.recorder.record_rejected(
                ref.head,
                ref.error(),
                key=key,
                log_time_ns=received_ns,
                size_bytes=ref.size_bytes,
                sha256=ref.sha256,
                encoding=ref.encoding or None,
            )

    def solution(self, message: Mapping[str, Any]) -> None:
        """A Solution as published (its wire form), stamped now."""
        if self.recorder is not None:
            self.recorder.record("/tjd/solution", message, log_time_ns=time.time_ns())

    def status(self, message: Mapping[str, Any]) -> None:
        """A Status as published, stamped with its own ``stamp_ns``."""
        if self.recorder is not None:
            self.recorder.record("/tjd/status", message, log_time_ns=message["stamp_ns"])
