"""Small helpers the daemon's modules share: wire JSON, the daemon's own Solutions,
payload peeks, quiet shutdown steps."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from typing import Any

from ..config.loader import Config
from ..core.solution import Solution
from ..core.task import TaskDefaults
from ..errors import ErrorCode

__all__ = [
    "SHUTTING_DOWN",
    "LiveConfig",
    "dumps",
    "env_seconds",
    "error_solution",
    "peek_json",
    "quiet",
]

log = logging.getLogger("tjd.daemon")

#: The message of every task or job answered ``busy`` because the daemon stops.
SHUTTING_DOWN = "the daemon is shutting down; the task was not executed"


def dumps(message: Any) -> str:
    """Compact JSON for the wire."""
    return json.dumps(message, separators=(",", ":"))


def error_solution(task_id: str | None, code: ErrorCode, message: str, path: str = "") -> Solution:
    """A Solution the daemon answers itself (``busy``, ``internal``, ...): ``rejected``,
    or ``infeasible`` for the code ``infeasible``."""
    return Solution.from_error(task_id, {"code": code.value, "message": message, "path": path})


def peek_json(payload: bytes) -> Any:
    """The decoded JSON value, or None when the bytes are not JSON.

    A peek, not validation: for what is recorded and echoed of a payload that
    is answered without being planned (busy, shutting down) and for a plan
    query's budget; the planner worker validates (:func:`tjd.core.decode.decode_task`).
    """
    try:
        return json.loads(payload)
    except (ValueError, RecursionError):
        return None


def env_seconds(name: str) -> float:
    """A non-negative number of seconds from the environment; 0 when unset or unreadable."""
    try:
        return max(0.0, float(os.environ.get(name, "0") or 0))
    except ValueError:
        return 0.0


def quiet(fn: Callable[[], Any]) -> None:
    """Run one shutdown step; what it raises is logged at debug level, never propagated."""
    try:
        fn()
    except Exception as exc:
        log.debug("ignored during shutdown: %r", exc)


class LiveConfig:
    """The configuration the daemon works with now, and its task defaults: replaced whole
    on SIGHUP (:meth:`set`), read by the intake and the pipeline for every task."""

    def __init__(self, config: Config) -> None:
        self._now = (config, config.task_defaults())

    def set(self, config: Config) -> None:
        self._now = (config, config.task_defaults())

    @property
    def config(self) -> Config:
        return self._now[0]

    @property
    def defaults(self) -> TaskDefaults:
        return self._now[1]
