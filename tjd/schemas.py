"""The JSON Schemas (draft 2020-12) of tjd's wire and recording messages.

The files live in ``schemas/`` at the repository root; a wheel carries them as
``tjd/_schemas/`` (pyproject ``force-include``). The recorder embeds
:func:`schema_text` in MCAP files (schema encoding ``jsonschema``) and tests
use :func:`validate`. ``jsonschema`` is a test extra: it is imported only when
:func:`validate` is called, so the daemon never needs it.
"""

from __future__ import annotations

import copy
import functools
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import TjdError
from .resources import ShippedFileError, schema_file

if TYPE_CHECKING:  # pragma: no cover
    from jsonschema.protocols import Validator

__all__ = [
    "SCHEMA_NAMES",
    "SchemaNotFoundError",
    "load_schema",
    "schema_dir",
    "schema_path",
    "schema_text",
    "schema_title",
    "validate",
]

SCHEMA_NAMES: tuple[str, ...] = ("task", "solution", "setpoint", "status", "rejected")


class SchemaNotFoundError(TjdError, LookupError):
    """An unknown schema name, or an installation without the schema files."""


def _check_name(name: str) -> None:
    if name not in SCHEMA_NAMES:
        raise SchemaNotFoundError(
            f"unknown schema {name!r}: must be one of {', '.join(SCHEMA_NAMES)}"
        )


def schema_dir() -> Path:
    """The directory holding ``<name>.schema.json`` for every name in :data:`SCHEMA_NAMES`."""
    return schema_path("task").parent


def schema_path(name: str) -> Path:
    """Path of the schema file for ``name`` (one of :data:`SCHEMA_NAMES`)."""
    _check_name(name)
    try:
        return schema_file(name)
    except ShippedFileError as exc:
        raise SchemaNotFoundError(str(exc)) from exc


@functools.cache
def schema_text(name: str) -> str:
    """The schema file's text, exactly as shipped (what MCAP records embed)."""
    return schema_path(name).read_text(encoding="utf-8")


@functools.cache
def _parsed(name: str) -> dict[str, Any]:
    return json.loads(schema_text(name))


def load_schema(name: str) -> dict[str, Any]:
    """The parsed schema for ``name``.

    The file is read and parsed once; each call returns a fresh deep copy so
    that a caller mutating it cannot corrupt the cache.
    """
    return copy.deepcopy(_parsed(name))


def schema_title(name: str) -> str:
    """The schema's ``title`` (``tjd.Task``...), used as the MCAP schema name."""
    return str(_parsed(name)["title"])


@functools.cache
def _validator(name: str) -> Validator:
    import jsonschema  # lazy: a test extra, not a daemon dependency

    schema = _parsed(name)
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    return cls(schema)


def validate(name: str, message: Any) -> None:
    """Validate a decoded message against schema ``name``.

    Raises ``jsonschema.ValidationError`` (the most relevant error) when the
    message breaks the schema; returns None otherwise. Needs ``jsonschema``
    (the ``test`` extra).
    """
    _check_name(name)
    _validator(name).validate(message)
