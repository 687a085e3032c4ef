"""Helpers of the MCAP recorder (:mod:`tjd.recording`): schema texts, JSON encoding, file names."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import logging
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .. import schemas
from ..errors import RecordingError, TjdError
from .reader import FILE_SUFFIX

__all__ = [
    "FILE_PREFIX",
    "HEAD_BYTES",
    "REJECTED_FULL_BYTES",
    "recording_files",
    "rejected_message",
    "schema_text",
]

log = logging.getLogger("tjd.recording")

FILE_PREFIX = "tjd-"
#: A rejected payload up to this size is recorded whole [bytes]; a longer one
#: as its first HEAD_BYTES, its size and its sha256.
REJECTED_FULL_BYTES = 4096
HEAD_BYTES = 256


# --------------------------------------------------------------------------- schemas


def schema_text(name: str) -> str:
    """JSON Schema text for message kind ``name`` (task, solution, setpoint, status, rejected).

    Raises :class:`~tjd.errors.RecordingError` when the file is missing.
    """
    try:
        return schemas.schema_text(name)
    except TjdError as exc:
        raise RecordingError(f"schema {name!r}: {exc}") from exc


# --------------------------------------------------------------------------- helpers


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


def _encode(message: Any) -> bytes:
    """Compact JSON; NaN/inf are written (non-standard) rather than losing the message."""
    try:
        text = json.dumps(message, separators=(",", ":"), allow_nan=False, default=_json_default)
    except ValueError:
        text = json.dumps(message, separators=(",", ":"), allow_nan=True, default=_json_default)
    return text.encode("utf-8")


def _utc_stamp(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def _tjd_version() -> str:
    from .. import __version__

    return __version__


def _writer_flush(writer: Any, stream: io.BufferedWriter) -> None:
    """Close the chunk in progress and push everything to the OS (not yet fsync'ed).

    mcap >= 1.6 has ``Writer.flush()`` for exactly this; older versions only
    close a chunk when it reaches ``chunk_size``, so fall back to the same two
    private steps that ``flush()`` performs.
    """
    flush = getattr(writer, "flush", None)
    if callable(flush):
        flush()
        return
    writer._Writer__finalize_chunk()
    writer._Writer__flush()
    stream.flush()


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


def rejected_message(
    stamp_ns: int,
    payload: bytes,
    error: Mapping,
    key: str,
    size_bytes: int | None,
    sha256: str | None,
    encoding: str | None,
) -> dict[str, Any]:
    """The ``/tjd/rejected`` record (schemas/rejected.schema.json) of a refused payload.

    ``payload``: all of it, or its first bytes when ``size_bytes`` is larger
    (then ``sha256`` is the digest of all of it, or None if nobody read it all).
    """
    whole = size_bytes is None or size_bytes == len(payload)
    size = len(payload) if size_bytes is None else int(size_bytes)
    if whole and sha256 is None:
        sha256 = hashlib.sha256(payload).hexdigest()
    truncated = not whole or size > REJECTED_FULL_BYTES
    kept = payload[:HEAD_BYTES] if truncated else payload
    message: dict[str, Any] = {
        "stamp_ns": stamp_ns,
        "key": str(key),
        "payload_base64": base64.b64encode(kept).decode("ascii"),
        "error": dict(error),
        "size_bytes": size,
        "sha256": sha256,
        "truncated": truncated,
    }
    if encoding:
        message["encoding"] = str(encoding)
    return message
