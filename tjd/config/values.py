"""Value validators of the daemon configuration (split from :mod:`tjd.config`).

Each takes (value, dotted key) and returns the typed value, or raises
:class:`~tjd.errors.ConfigError` naming the key, the value and the rule.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

from ..endpoints import endpoint_problem
from ..errors import ConfigError

_FLOAT_RE = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "list",
        dict: "mapping",
    }.get(type(value), type(value).__name__)


def _str(
    choices: Sequence[str] | None = None, pattern: re.Pattern[str] | None = None
) -> Callable[[Any, str], str]:
    def check(value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {_type_name(value)} {value!r}")
        if choices is not None and value not in choices:
            raise ConfigError(key, f"must be one of {', '.join(choices)}, got {value!r}")
        if pattern is not None and not pattern.match(value):
            raise ConfigError(key, f"{value!r} does not match {pattern.pattern}")
        return value

    return check


def _opt_str(value: Any, key: str) -> str | None:
    if value is None:
        return None
    return _str()(value, key)


def _bool(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {_type_name(value)} {value!r}")
    return value


def _realtime(value: Any, key: str) -> str:
    # YAML 1.1 reads a bare on/off as a boolean: take it for the word it was.
    if isinstance(value, bool):
        value = "on" if value else "off"
    return _str(("auto", "on", "off"))(value, key)


def _int(lo: int | None = None, hi: int | None = None) -> Callable[[Any, str], int]:
    def check(value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {_type_name(value)} {value!r}")
        if lo is not None and value < lo:
            raise ConfigError(key, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise ConfigError(key, f"must be <= {hi}, got {value}")
        return value

    return check


def _opt_int(lo: int | None = None, hi: int | None = None) -> Callable[[Any, str], int | None]:
    def check(value: Any, key: str) -> int | None:
        return None if value is None else _int(lo, hi)(value, key)

    return check


def _as_float(value: Any, key: str) -> float:
    # YAML 1.1 reads "1e-6" as a string; accept numeric-looking strings.
    if isinstance(value, str) and _FLOAT_RE.match(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"must be a number, got {_type_name(value)} {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(key, f"must be finite, got {value!r}")
    return number


def _float(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False
) -> Callable[[Any, str], float]:
    def check(value: Any, key: str) -> float:
        number = _as_float(value, key)
        if lo is not None and (number <= lo if lo_open else number < lo):
            raise ConfigError(key, f"must be {'>' if lo_open else '>='} {lo}, got {number!r}")
        if hi is not None and number > hi:
            raise ConfigError(key, f"must be <= {hi}, got {number!r}")
        return number

    return check


def _endpoints(value: Any, key: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise ConfigError(
            key, f"must be a list of endpoint strings, got {_type_name(value)} {value!r}"
        )
    for i, item in enumerate(value):
        if problem := endpoint_problem(item):
            raise ConfigError(f"{key}[{i}]", problem)
    return tuple(value)


def _position(value: Any, key: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not value:
        raise ConfigError(
            key, f"must be null or a non-empty list of numbers, got {_type_name(value)} {value!r}"
        )
    return tuple(_as_float(v, f"{key}[{i}]") for i, v in enumerate(value))
