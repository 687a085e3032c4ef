"""Reading a task at the boundary: wire bytes to a :class:`~tjd.core.task.Task`, or the
Solution that rejects it.

One set of rules for every way a task comes in: :func:`tjd.core.planner.plan_payload`
(``tjd.plan_payload``, the daemon's planner workers, plan queries) and the
daemon's ``<prefix>/task`` intake both call :func:`decode_task`. The rules:

1. the payload is UTF-8 JSON of at most ``defaults.max_payload_bytes``
   (:func:`decode_payload`: ``invalid_json``, ``too_large``);
2. it is a valid task (:meth:`Task.from_dict`: ``invalid_task``,
   ``invalid_value``, ``too_large``, with the JSON pointer of the field);
3. a rejection echoes the payload's ``id`` as ``task_id`` when that id itself
   is valid (:func:`task_id_of`), else ``null``;
4. a validator that fails unexpectedly (a bug) rejects the task ``internal``
   instead of raising: the caller keeps serving.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ErrorCode, InputError
from .solution import Solution
from .task import METHODS, Task, TaskDefaults, read_task_id

__all__ = ["DecodedTask", "decode_payload", "decode_task", "task_id_of"]


def decode_payload(payload: bytes | str | Mapping[str, Any], max_bytes: int | None = None) -> Any:
    """Bytes or text to a decoded JSON value; raises InputError (``invalid_json``, ``too_large``).

    A mapping is returned as it is (already decoded).
    """
    if isinstance(payload, Mapping):
        return payload
    if isinstance(payload, str):
        payload = payload.encode("utf-8", errors="surrogatepass")
    if max_bytes is not None and len(payload) > max_bytes:
        raise InputError(
            ErrorCode.TOO_LARGE,
            f"payload of {len(payload)} bytes exceeds the limit of {max_bytes} bytes",
            "",
        )
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(
            ErrorCode.INVALID_JSON, f"payload is not UTF-8: {exc.reason} at byte {exc.start}", ""
        ) from None
    try:
        return json.loads(text)
    except RecursionError:
        raise InputError(ErrorCode.INVALID_JSON, "payload nests too deeply to decode", "") from None
    except json.JSONDecodeError as exc:
        raise InputError(
            ErrorCode.INVALID_JSON,
            f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
            "",
        ) from None
    except ValueError as exc:  # e.g. an integer literal past Python's digit limit
        raise InputError(ErrorCode.INVALID_JSON, f"not decodable: {exc}", "") from None


def task_id_of(value: Any) -> str | None:
    """The ``id`` of a decoded payload when it is a valid task id (a string of 1 to
    :data:`~tjd.core.task.MAX_ID_LENGTH` characters), else None."""
    if not isinstance(value, Mapping):
        return None
    try:
        return read_task_id(value.get("id"), "/id")
    except InputError:
        return None


@dataclass(frozen=True)
class DecodedTask:
    """A payload read by :func:`decode_task`: exactly one of ``task`` and ``rejection`` is set.

    ``value``: the decoded JSON value (None when the payload was not JSON at
    all, or too large to read); ``method``: the method the payload asks for
    (the default when it says none), None when that is not a known method;
    ``failure``: the unexpected exception behind an ``internal`` rejection
    (a validator bug), for the caller's log.
    """

    value: Any
    task: Task | None
    rejection: Solution | None
    method: str | None = None
    failure: Exception | None = None

    @property
    def task_id(self) -> str | None:
        """The task's id, or the payload's id when valid, else None."""
        return self.task.id if self.task is not None else task_id_of(self.value)


def _method_of(value: Any, defaults: TaskDefaults) -> str | None:
    if not isinstance(value, Mapping):
        return None
    method = value.get("method", defaults.method)
    return method if method in METHODS else None


def decode_task(
    payload: bytes | str | Mapping[str, Any], defaults: TaskDefaults | None = None
) -> DecodedTask:
    """Decode and validate one task payload; never raises for a bad payload (see the module doc)."""
    defaults = defaults or TaskDefaults()
    try:
        value = decode_payload(payload, defaults.max_payload_bytes)
    except InputError as exc:
        return DecodedTask(None, None, Solution.from_error(None, exc))
    method = _method_of(value, defaults)
    try:
        return DecodedTask(value, Task.from_dict(value, defaults), None, method)
    except InputError as exc:
        return DecodedTask(value, None, Solution.from_error(task_id_of(value), exc), method)
    except Exception as exc:  # a validator bug must not stop the caller
        error = {
            "code": ErrorCode.INTERNAL.value,
            "message": f"task validation failed: {type(exc).__name__}: {exc}",
            "path": "",
        }
        rejection = Solution.from_error(task_id_of(value), error)
        return DecodedTask(value, None, rejection, method, failure=exc)
