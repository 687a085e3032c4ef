"""Reading task files (JSON or YAML) and ``--set key=value`` overrides for them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError

__all__ = ["read_task_file", "apply_overrides"]


def read_task_file(path: str | Path) -> Any:
    """The decoded task mapping of a ``.json`` or ``.yaml``/``.yml`` file.

    Raises InputError (``invalid_json``) naming the file when it cannot be
    read or parsed. YAML is a superset of JSON, so other suffixes are parsed
    as YAML.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError("invalid_json", f"cannot read task file {str(path)!r}: {exc.strerror}", "") from None
    except UnicodeDecodeError:
        raise InputError("invalid_json", f"task file {str(path)!r} is not UTF-8", "") from None
    try:
        if path.suffix.lower() == ".json":
            return json.loads(text)
        return yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise InputError("invalid_json", f"cannot parse task file {str(path)!r}: {exc}", "") from None


def apply_overrides(task: Any, overrides: list[str]) -> Any:
    """Apply ``dotted.key=value`` overrides (values parsed as YAML) to a task mapping.

    Array entries are addressed by index: ``limits.velocity.1=80``.
    """
    if not isinstance(task, dict):
        return task
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise InputError("invalid_task", f"override {item!r} must look like key=value (e.g. weights.jerk=0.3)", "")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise InputError("invalid_task", f"override {item!r}: value is not valid YAML: {exc}", "") from None
        node: Any = task
        parts = key.split(".")
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            where = "/" + "/".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise InputError("invalid_task", f"override {item!r}: {part!r} is not an index of the array", where)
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
                raise InputError("invalid_task", f"override {item!r}: {'/'.join(parts[:depth])!r} is not an object or array", where)
    return task
