"""Reading task files (JSON or YAML) and ``--set key=value`` overrides for them."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import yaml

from ..errors import ErrorCode, InputError, TaskFileError

__all__ = ["apply_overrides", "read_task_file", "yaml_error_text"]

# What a task is, for messages about files that hold something else.
_TASK_SHAPE = "a task is a mapping with id, joints, waypoints and limits (docs/contracts.md)"


def _invalid_json(message: str) -> InputError:
    return InputError(ErrorCode.INVALID_JSON, message, "")


def _invalid_task(message: str) -> InputError:
    return InputError(ErrorCode.INVALID_TASK, message, "")


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """A YAML error on one line: ``line L, column C: problem`` (PyYAML's own text spans
    several lines and names the stream ``"<unicode string>"``, not the file)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    context = getattr(exc, "context", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{problem}" + (f" ({context})" if context else "")


def read_task_file(path: str | Path) -> dict[str, Any]:
    """The decoded task mapping of a JSON or YAML file (``-``: standard input).

    ``.json`` files are parsed as JSON; anything else as JSON if it is, else
    YAML (a superset of JSON). Raises TaskFileError when the file cannot be
    read and InputError (``invalid_json``; ``invalid_task`` for an empty file
    or one that holds no mapping) naming the file, with line and column.
    """
    name = str(path)
    try:
        text = sys.stdin.read() if name == "-" else Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise TaskFileError(f"cannot read task file {name!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise _invalid_json(f"task file {name!r} is not UTF-8 (byte {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        if name.lower().endswith(".json"):
            where = f"line {exc.lineno}, column {exc.colno}"
            raise _invalid_json(f"cannot parse task file {name!r}: {where}: {exc.msg}") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as yexc:
            why = yaml_error_text(yexc)
            raise _invalid_json(f"cannot parse task file {name!r}: {why}") from None
    if data is None:
        raise _invalid_task(f"task file {name!r} is empty; {_TASK_SHAPE}")
    if not isinstance(data, dict):
        kind = "a list" if isinstance(data, list) else f"a {type(data).__name__}"
        raise _invalid_task(f"task file {name!r} holds {kind}, not a mapping; {_TASK_SHAPE}")
    return data


def apply_overrides(task: Any, overrides: list[str]) -> Any:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a task mapping.

    Array entries are addressed by index: ``limits.velocity.1=80``.
    """
    if not isinstance(task, dict):
        return task
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise _invalid_task(
                f"override {item!r} must look like key=value (e.g. weights.jerk=0.3)"
            )
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise _invalid_task(f"override {item!r}: value is not valid YAML: {exc}") from None
        node: Any = task
        parts = key.split(".")
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            where = "/" + "/".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    why = f"override {item!r}: {part!r} is not an index of the array"
                    raise InputError(ErrorCode.INVALID_TASK, why, where)
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    node = node.setdefault(part, {})
            else:
                parent = "/".join(parts[:depth])
                why = f"override {item!r}: {parent!r} is not an object or array"
                raise InputError(ErrorCode.INVALID_TASK, why, where)
    return task
