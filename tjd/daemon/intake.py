"""Size and encoding before work: what the Zenoh callbacks check before a payload is used.

A payload over ``planner.max_payload_bytes`` is refused on its length alone
(``len(ZBytes)``: no copy, no decode); for the record it is copied once,
transiently, to take its sha256 and its first :data:`HEAD_BYTES` bytes, and
freed at once (payloads over :data:`DIGEST_MAX_BYTES` are not even copied:
their record has the size only). A payload whose Zenoh encoding is set to
something other than JSON is refused ``invalid_json`` naming the encoding.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

from ..errors import ErrorCode
from ..recording.records import HEAD_BYTES

__all__ = [
    "DIGEST_MAX_BYTES",
    "HEAD_BYTES",
    "JSON_ENCODINGS",
    "Refused",
    "read_payload",
]

#: Largest oversized payload copied to take its digest [bytes]: the copy holds
#: the GIL (about 1 ms per MiB), so a gigabyte payload is measured, not read.
DIGEST_MAX_BYTES = 64 << 20
#: Encodings read as JSON: JSON itself, and Zenoh's default for "not set".
JSON_ENCODINGS = frozenset({"application/json", "text/json", "zenoh/bytes", ""})


@dataclass(frozen=True)
class Refused:
    """A payload refused before it was decoded; what its record keeps of it.

    ``size_bytes`` the payload's full length; ``sha256`` hex digest of all of it
    (None when it was too large to copy); ``head`` its first bytes (all of it
    when short); ``path`` the JSON pointer the error names ("" here);
    ``encoding`` the Zenoh encoding when that was the reason.
    """

    code: ErrorCode  # TOO_LARGE or INVALID_JSON
    message: str
    size_bytes: int
    sha256: str | None
    head: bytes
    path: str = ""
    encoding: str = ""

    def error(self) -> dict[str, str]:
        """The wire error object {code, message, path}."""
        return {"code": self.code.value, "message": self.message, "path": self.path}


def encoding_name(encoding: Any) -> str:
    """The MIME part of a Zenoh encoding ("application/json;schema" -> "application/json")."""
    if encoding is None:
        return ""
    return str(encoding).split(";", 1)[0].strip().lower()


def _summary(zbytes: Any, size: int) -> tuple[str | None, bytes]:
    if size > DIGEST_MAX_BYTES:
        return None, b""
    data = zbytes.to_bytes()
    try:
        return hashlib.sha256(data).hexdigest(), data[:HEAD_BYTES]
    finally:
        del data  # the one transient copy


def read_payload(zbytes: Any, encoding: Any, max_bytes: int, *, key: str) -> bytes | Refused:
    """The payload's bytes, or why it is refused (``key``: where it came, for the message).

    ``zbytes`` is a ``zenoh.ZBytes`` (or None: an empty payload) or bytes.
    """
    if zbytes is None:
        return b""
    size = len(zbytes)
    if size > max_bytes:
        sha, head = (
            _summary(zbytes, size)
            if not isinstance(zbytes, bytes)
            else (hashlib.sha256(zbytes).hexdigest(), zbytes[:HEAD_BYTES])
        )
        return Refused(
            ErrorCode.TOO_LARGE,
            f"payload of {size} bytes on {key} exceeds planner.max_payload_bytes {max_bytes}",
            size,
            sha,
            head,
        )
    data = zbytes if isinstance(zbytes, bytes) else zbytes.to_bytes()
    name = encoding_name(encoding)
    if name not in JSON_ENCODINGS:
        return Refused(
            ErrorCode.INVALID_JSON,
            f"payload encoding {name!r} on {key} is not JSON (send application/json)",
            size,
            hashlib.sha256(data).hexdigest(),
            data[:HEAD_BYTES],
            encoding=str(encoding),
        )
    return data
