"""The tjd exception tree.

Everything tjd raises on purpose derives from :class:`TjdError`. Input problems
carry the wire error ``code`` and a JSON ``path`` (RFC 6901 pointer into the
task) so that the same object becomes the ``error`` of a rejected Solution.
"""

from __future__ import annotations

from enum import Enum

__all__ = [
    "ConfigError",
    "ErrorCode",
    "InfeasibleError",
    "InputError",
    "RecordingError",
    "TaskFileError",
    "TjdError",
    "VerificationError",
]


class ErrorCode(str, Enum):
    """The wire ``error.code`` of a ``rejected`` or ``infeasible`` Solution (docs/contracts.md).

    A ``str`` enum: it compares equal to its wire value and serialises as it.
    """

    INVALID_JSON = "invalid_json"  # not a JSON object (or not UTF-8, or a non-JSON encoding)
    INVALID_TASK = "invalid_task"  # a missing, unknown or mistyped field
    INVALID_VALUE = "invalid_value"  # a field of the right type with a value its rule refuses
    TOO_LARGE = "too_large"  # over a size cap (payload, joints, waypoints, knots, samples)
    BUSY = "busy"  # the daemon cannot take it now (queue full, shutting down, late)
    START_MISMATCH = "start_mismatch"  # the first waypoint is not where the robot will be
    INFEASIBLE = "infeasible"  # the limits cannot be met
    INTERNAL = "internal"  # a bug or a dead worker: never the task's fault

    def __str__(self) -> str:
        return self.value


class TjdError(Exception):
    """Root of every error tjd raises on purpose."""


class InputError(TjdError, ValueError):
    """A task (or payload) that breaks a rule; maps onto a ``rejected`` Solution.

    ``code`` is one of the wire codes of docs/contracts.md (``invalid_json``,
    ``invalid_task``, ``invalid_value``, ``too_large``, ``busy``,
    ``start_mismatch``); ``path`` is a JSON pointer (``/limits/velocity/1``) or
    ``""`` when no single field is to blame.
    """

    def __init__(self, code: ErrorCode | str, message: str, path: str = "") -> None:
        super().__init__(f"{path or '/'}: {message}" if path else message)
        self.code = ErrorCode(code)
        self.message = message
        self.path = path

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code.value, "message": self.message, "path": self.path}


class InfeasibleError(TjdError):
    """The limits cannot be met (e.g. a start state outside them)."""

    code = ErrorCode.INFEASIBLE

    def __init__(self, message: str, path: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.path = path

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code.value, "message": self.message, "path": self.path}


class VerificationError(TjdError):
    """A trajectory left the optimiser violating a limit: a bug, never an output."""


class ConfigError(TjdError, ValueError):
    """A configuration file or override that breaks a rule; names the key."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"config {key}: {message}" if key else f"config: {message}")
        self.key = key
        self.message = message


class RecordingError(TjdError):
    """The MCAP recorder could not write, or a recording could not be read."""


class TaskFileError(TjdError):
    """A task file that cannot be read at all (missing, a directory, no permission).

    Not a wire error: nothing was received, so it has no wire ``code``; the CLI
    reports it on one line and exits 2.
    """
