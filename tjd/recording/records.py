"""What the writer and the reader of tjd's MCAP files agree on (docs/contracts.md).

File names, the topics and their schemas, the message records both sides
pass around (typed, never positional tuples), JSON encoding and the
``/tjd/rejected`` record of a refused payload.
"""

from __future__ import annotations

import base64
import hashlib
import json
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, NamedTuple

from .. import schemas
from ..errors import RecordingError, TjdError

__all__ = [
    "FILE_PREFIX",
    "FILE_SUFFIX",
    "HEAD_BYTES",
    "MAGIC",
    "METADATA_NAME",
    "REJECTED_FULL_BYTES",
    "SCHEMA_TITLES",
    "TOPICS",
    "EncodedMessage",
    "RecordedMessage",
    "RejectedPayload",
    "TimedMessage",
    "encode_message",
    "recording_files",
    "rejected_message",
    "schema_text",
    "utc_stamp",
]

FILE_PREFIX = "tjd-"
FILE_SUFFIX = ".mcap"
#: Name of the metadata record holding version, host, config, file index.
METADATA_NAME = "tjd"
MAGIC = b"\x89MCAP0\r\n"
#: A rejected payload up to this size is recorded whole [bytes]; a longer one
#: as its first HEAD_BYTES, its size and its sha256.
REJECTED_FULL_BYTES = 4096
HEAD_BYTES = 256

#: Recorded topics and the schema (``schemas/<name>.schema.json``) of each.
TOPICS: dict[str, str] = {
    "/tjd/task": "task",
    "/tjd/solution": "solution",
    "/tjd/setpoint": "setpoint",
    "/tjd/status": "status",
    "/tjd/rejected": "rejected",
}
#: MCAP schema names: the ``title`` of each schema file.
SCHEMA_TITLES: dict[str, str] = {
    "task": "tjd.Task",
    "solution": "tjd.Solution",
    "setpoint": "tjd.Setpoint",
    "status": "tjd.Status",
    "rejected": "tjd.Rejected",
}


class RecordedMessage(NamedTuple):
    """One decoded message of a recording, in file order."""

    topic: str
    log_time_ns: int  # when tjd received or published it [ns]
    publish_time_ns: int  # the sender's stamp when known, else log_time_ns [ns]
    message: dict[str, Any]


class TimedMessage(NamedTuple):
    """One message of a single topic (:meth:`Recording.by_topic`)."""

    log_time_ns: int
    publish_time_ns: int
    message: dict[str, Any]


class EncodedMessage(NamedTuple):
    """A message serialised for the MCAP writer."""

    topic: str
    data: bytes  # compact JSON
    log_time_ns: int
    publish_time_ns: int


class RejectedPayload(NamedTuple):
    """A refused payload as handed to the recorder (see :func:`rejected_message`)."""

    payload: bytes  # all of it, or its first bytes when size_bytes is larger
    error: Mapping[str, str]  # {code, message, path}
    key: str  # the Zenoh key it arrived on
    size_bytes: int | None  # its whole size; None: len(payload)
    sha256: str | None  # digest of all of it; None: computed here when payload is whole
    encoding: str | None  # the Zenoh encoding, when it was not JSON


def schema_text(name: str) -> str:
    """JSON Schema text for message kind ``name`` (task, solution, setpoint, status, rejected).

    Raises :class:`~tjd.errors.RecordingError` when the file is missing.
    """
    try:
        return schemas.schema_text(name)
    except TjdError as exc:
        raise RecordingError(f"schema {name!r}: {exc}") from exc


def _json_default(value: Any) -> Any:
    # numpy arrays / scalars (duck-typed so that this module needs no numpy)
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(bytes(value)).decode("ascii")
    return str(value)


def encode_message(message: Any) -> bytes:
    """Compact JSON; NaN/inf are written (non-standard) rather than losing the message."""
    try:
        text = json.dumps(message, separators=(",", ":"), allow_nan=False, default=_json_default)
    except ValueError:
        text = json.dumps(message, separators=(",", ":"), allow_nan=True, default=_json_default)
    return text.encode("utf-8")


def utc_stamp(ns: int) -> str:
    """``20261217T014621Z`` for a wall-clock time [ns]: file names and metadata."""
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def recording_files(directory: str | Path) -> list[Path]:
    """The recorder's files in ``directory``, oldest first (names sort by start time)."""
    d = Path(directory)
    try:
        names = [
            p
            for p in d.iterdir()
            if p.name.startswith(FILE_PREFIX) and p.name.endswith(FILE_SUFFIX) and p.is_file()
        ]
    except OSError:
        return []
    return sorted(names, key=lambda p: p.name)


def rejected_message(stamp_ns: int, rejected: RejectedPayload) -> dict[str, Any]:
    """The ``/tjd/rejected`` record (schemas/rejected.schema.json) of a refused payload."""
    payload, sha256 = rejected.payload, rejected.sha256
    whole = rejected.size_bytes is None or rejected.size_bytes == len(payload)
    size = len(payload) if rejected.size_bytes is None else int(rejected.size_bytes)
    if whole and sha256 is None:
        sha256 = hashlib.sha256(payload).hexdigest()
    truncated = not whole or size > REJECTED_FULL_BYTES
    kept = payload[:HEAD_BYTES] if truncated else payload
    message: dict[str, Any] = {
        "stamp_ns": stamp_ns,
        "key": str(rejected.key),
        "payload_base64": base64.b64encode(kept).decode("ascii"),
        "error": dict(rejected.error),
        "size_bytes": size,
        "sha256": sha256,
        "truncated": truncated,
    }
    if rejected.encoding:
        message["encoding"] = str(rejected.encoding)
    return message
