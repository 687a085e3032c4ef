"""Which of this process's TCP links (Zenoh's) are congested, from the kernel's own counters.

Zenoh's congestion control DROP discards a sample for a link whose queue
is full without telling the publisher. The kernel does tell: a subscriber
that stops reading lets its link's socket send queue grow to the socket
buffer (megabytes on loopback) while a link that keeps up stays near empty.
:func:`tcp_links` reads ``/proc/self/net/tcp{,6}`` (available under
systemd's ``ProcSubset=pid``) for the established sockets this process owns.
Linux only; elsewhere it returns nothing.
"""

from __future__ import annotations

import os
import socket
import struct
from typing import NamedTuple

__all__ = ["CONGESTED_UNSENT_BYTES", "TcpLink", "tcp_links"]

#: A link with at least this many bytes unsent or unacknowledged is congested [bytes]:
#: 256 KiB is ~a quarter second of 1 kHz setpoints of 32 joints, far above what a reading peer
#: leaves.
CONGESTED_UNSENT_BYTES = 256 * 1024
_ESTABLISHED = "01"


class TcpLink(NamedTuple):
    """One established TCP socket of this process: ``peer`` as ``host:port``, ``unsent_bytes`` its
    send queue."""

    local: str
    peer: str
    unsent_bytes: int


def _own_socket_inodes() -> set[str]:
    inodes: set[str] = set()
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return inodes
    for fd in fds:
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _address(hex_addr: str) -> str:
    """``0100007F:8FE2`` (or the IPv6 form) as ``127.0.0.1:36834``."""
    host_hex, port_hex = hex_addr.split(":")
    port = int(port_hex, 16)
    raw = bytes.fromhex(host_hex)
    if len(raw) == 4:
        return f"{socket.inet_ntop(socket.AF_INET, raw[::-1])}:{port}"
    # /proc prints IPv6 as four host-order 32-bit words
    words = struct.unpack("<4I", raw)
    host = socket.inet_ntop(socket.AF_INET6, struct.pack(">4I", *words))
    return f"[{host}]:{port}"


def tcp_links() -> list[TcpLink]:
    """The established TCP sockets of this process with their send queues (empty when
    unreadable)."""
    inodes = _own_socket_inodes()
    links: list[TcpLink] = []
    if not inodes:
        return links
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        try:
            with open(table) as f:
                lines = f.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) < 10 or fields[3] != _ESTABLISHED or fields[9] not in inodes:
                continue
            try:
                unsent = int(fields[4].split(":")[0], 16)
                links.append(TcpLink(_address(fields[1]), _address(fields[2]), unsent))
            except (ValueError, OSError):
                continue
    return links


def congested_links(threshold_bytes: int = CONGESTED_UNSENT_BYTES) -> list[TcpLink]:
    """The links of :func:`tcp_links` with at least ``threshold_bytes`` unsent."""
    return [link for link in tcp_links() if link.unsent_bytes >= threshold_bytes]
