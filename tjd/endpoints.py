"""Zenoh endpoints as users write them, and Zenoh's errors as users should read them.

An endpoint is ``<protocol>/<address>`` (``tcp/127.0.0.1:7447``). We check the
shape and the port before Zenoh sees it, so that a typo is a one-line error
naming the endpoint, not a failure half-way through starting (docs/contracts.md).
"""

from __future__ import annotations

import re

__all__ = ["DEFAULT_ENDPOINT", "endpoint_problem", "open_failure_text", "zenoh_error_text"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

# Protocols whose address is host:port (Zenoh's IP links).
_IP_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
# Zenoh (Rust) appends the source location of every error: " at /root/.cargo/.../x.rs:447."
_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def endpoint_problem(endpoint: object) -> str | None:
    """What is wrong with ``endpoint`` (a rule a user can act on), or None when it looks right."""
    if not isinstance(endpoint, str) or "/" not in endpoint:
        return f"must look like 'tcp/127.0.0.1:7447' (<protocol>/<address>), got {endpoint!r}"
    protocol, _, address = endpoint.partition("/")
    address = address.split("?", 1)[0].split("#", 1)[0]
    if protocol.lower() not in _IP_PROTOCOLS:
        return None  # unix sockets, serial, ...: Zenoh's own checks apply
    host, sep, port = address.rpartition(":")
    if not sep or not host:
        return f"{endpoint!r} needs host:port after '{protocol}/', e.g. '{protocol}/127.0.0.1:7447'"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"{endpoint!r}: port must be an integer from 0 to 65535, got {port!r}"
    return None


def zenoh_error_text(exc: BaseException) -> str:
    """Zenoh's error message without the Rust source locations it carries."""
    text = _RUST_LOCATION.sub("", str(exc)).strip()
    return text.replace(".]", "]").rstrip(".")


def open_failure_text(exc: BaseException) -> str:
    """Why a daemon's Zenoh session did not open, with what to do about a busy port."""
    text = zenoh_error_text(exc)
    if "in use" in text:
        text += (
            "; another tjd run (or another program) listens there: stop it, or choose"
            " another port with --set zenoh.listen=[tcp/127.0.0.1:PORT]"
        )
    return text
