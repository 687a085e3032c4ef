"""Reading decoded JSON values at the boundary: each reader names the field by JSON
pointer, the value and the rule, and raises :class:`~tjd.errors.InputError`
(``invalid_task`` for a wrong type or shape, as the JSON Schema says;
``invalid_value`` for a value its rule refuses)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ErrorCode, InputError

__all__ = [
    "json_type_name",
    "pointer_token",
    "read_non_negative_integer",
    "read_number",
    "read_object",
    "read_positive",
    "read_vector",
    "short_repr",
]

_INVALID_TASK = ErrorCode.INVALID_TASK
_INVALID_VALUE = ErrorCode.INVALID_VALUE


def json_type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, Mapping):
        return "object"
    return type(value).__name__


def short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def pointer_token(key: str) -> str:
    return key.replace("~", "~0").replace("/", "~1")


def read_object(
    value: Any, path: str, allowed: set[str], required: tuple[str, ...] = ()
) -> Mapping:
    if not isinstance(value, Mapping):
        raise InputError(_INVALID_TASK, f"must be an object, got {json_type_name(value)}", path)
    for key in value:
        if not isinstance(key, str):
            raise InputError(_INVALID_TASK, f"keys must be strings, got {short_repr(key)}", path)
        if key not in allowed:
            raise InputError(
                "invalid_task",
                f"unknown field {key!r} (allowed: {', '.join(sorted(allowed))})",
                f"{path}/{pointer_token(key)}",
            )
    for key in required:
        if key not in value:
            raise InputError(_INVALID_TASK, f"missing required field {key!r}", path)
    return value


def read_number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(
            _INVALID_TASK,
            f"must be a number, got {json_type_name(value)} {short_repr(value)}",
            path,
        )
    try:
        number = float(value)
    except OverflowError:  # an integer literal beyond any float
        raise InputError(
            _INVALID_VALUE, f"must be finite, got an integer of {len(str(value))} digits", path
        ) from None
    if not math.isfinite(number):
        raise InputError(_INVALID_VALUE, f"must be finite, got {value!r}", path)
    return number


def read_non_negative_integer(value: Any, path: str) -> int:
    """An integer >= 0 as JSON Schema reads "integer": any number with a zero fractional
    part, so ``0.0`` from a client that writes every number as a float is the integer 0."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(
            _INVALID_TASK, f"must be a non-negative integer, got {short_repr(value)}", path
        )
    return value


def read_positive(value: Any, path: str) -> float:
    number = read_number(value, path)
    if number <= 0.0:
        raise InputError(_INVALID_VALUE, f"must be > 0, got {number!r}", path)
    return number


def read_vector(value: Any, path: str, n: int, positive: bool = False) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise InputError(
            _INVALID_TASK, f"must be an array of {n} numbers, got {json_type_name(value)}", path
        )
    if len(value) != n:
        raise InputError(
            _INVALID_TASK, f"must have {n} entries (one per joint), got {len(value)}", path
        )
    check = read_positive if positive else read_number
    return np.array([check(x, f"{path}/{i}") for i, x in enumerate(value)], dtype=float)
