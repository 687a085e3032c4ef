"""systemd service notifications (sd_notify) without a dependency.

The protocol is one datagram of ``KEY=value`` lines sent to the AF_UNIX socket
named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract namespace).
The watchdog is enabled by ``$WATCHDOG_USEC``; when ``$WATCHDOG_PID`` is set,
only that process may ping it (as ``sd_watchdog_enabled(3)`` does).

Without ``$NOTIFY_SOCKET`` (not started by systemd) every method is a silent
no-op, so the daemon calls them unconditionally. Send errors never propagate:
they are logged once at debug level and the call returns False.

:class:`WatchdogGate` is the daemon's health rule: every component reports a
heartbeat and ``WATCHDOG=1`` is sent only while all of them are fresh, so a
stalled setpoint loop lets systemd's watchdog restart the service.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Mapping

from ..errors import ErrorCode, InputError

__all__ = ["Notifier", "WatchdogGate"]

_log = logging.getLogger(__name__)

_ENV_KEYS = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")
# A send must never stall the daemon if systemd stops reading.
_SEND_TIMEOUT_S = 1.0


def _socket_address(name: str) -> str:
    # "@name" is systemd's spelling of the Linux abstract namespace.
    return "\0" + name[1:] if name.startswith("@") else name


def _positive_int(environ: Mapping[str, str], key: str) -> int | None:
    text = environ.get(key, "").strip()
    if not text:
        return None
    try:
        value = int(text)
    except ValueError:
        _log.debug("ignoring $%s=%r: not an integer", key, text)
        return None
    if value <= 0:
        _log.debug("ignoring $%s=%r: must be > 0", key, text)
        return None
    return value


class Notifier:
    """Sends sd_notify messages to systemd; a no-op when not under systemd.

    Use :meth:`from_env`. A context manager; :meth:`close` may be called twice.
    Thread-safe (the daemon's health thread and main thread both send).
    """

    def __init__(
        self,
        socket_name: str | None,
        watchdog_usec: int | None = None,
        watchdog_pid: int | None = None,
    ) -> None:
        """``socket_name``: path or ``@abstract`` name, None to disable.

        ``watchdog_usec``: the watchdog timeout in [us] (None: no watchdog);
        ``watchdog_pid``: the only PID allowed to ping it (None: any).
        """
        self._address = _socket_address(socket_name) if socket_name else None
        self._watchdog_usec = watchdog_usec
        self._watchdog_pid = watchdog_pid
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._closed = False
        self._error_logged = False

    @classmethod
    def from_env(
        cls, environ: Mapping[str, str] | None = None, *, unset_environment: bool = False
    ) -> Notifier:
        """Build from ``$NOTIFY_SOCKET``, ``$WATCHDOG_USEC`` and ``$WATCHDOG_PID``.

        ``environ`` defaults to ``os.environ``. With ``unset_environment`` the
        three variables are removed from ``os.environ`` afterwards so that
        child processes (planner workers) do not inherit them.
        """
        env = os.environ if environ is None else environ
        socket_name = env.get("NOTIFY_SOCKET") or None
        watchdog_usec = _positive_int(env, "WATCHDOG_USEC")
        watchdog_pid = _positive_int(env, "WATCHDOG_PID")
        if unset_environment:
            for key in _ENV_KEYS:
                os.environ.pop(key, None)
        return cls(socket_name, watchdog_usec, watchdog_pid)

    # ------------------------------------------------------------------ #

    @property
    def enabled(self) -> bool:
        """True when there is a notify socket to talk to (and not closed)."""
        return self._address is not None and not self._closed

    @property
    def watchdog_enabled(self) -> bool:
        """True when systemd expects ``WATCHDOG=1`` pings from this process."""
        if self._address is None or self._watchdog_usec is None:
            return False
        return self._watchdog_pid is None or self._watchdog_pid == os.getpid()

    @property
    def watchdog_interval_s(self) -> float | None:
        """Recommended ping interval in [s]: half of ``$WATCHDOG_USEC``; None without watchdog."""
        if not self.watchdog_enabled:
            return None
        assert self._watchdog_usec is not None
        return self._watchdog_usec / 2e6

    # ------------------------------------------------------------------ #

    def notify(self, **fields: object) -> bool:
        """Send one datagram ``KEY=value`` per field, in the given order.

        Returns True when the datagram was sent, False when disabled, closed
        or the send failed. Newlines in values are replaced by spaces (they
        would end the line in the protocol).
        """
        if not fields:
            return False
        lines = []
        for key, value in fields.items():
            text = str(value).replace("\r", " ").replace("\n", " ")
            lines.append(f"{key}={text}")
        return self._send("\n".join(lines))

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (startup finished), optionally with ``STATUS=``."""
        if status is None:
            return self.notify(READY=1)
        return self.notify(READY=1, STATUS=status)

    def status(self, text: str) -> bool:
        """``STATUS=<text>``: the one-line state shown by ``systemctl status``."""
        return self.notify(STATUS=text)

    def watchdog(self) -> bool:
        """``WATCHDOG=1``; silent when ``$WATCHDOG_PID`` names another process."""
        if self._watchdog_pid is not None and self._watchdog_pid != os.getpid():
            return False
        return self.notify(WATCHDOG=1)

    def reloading(self) -> bool:
        """``RELOADING=1`` with ``MONOTONIC_USEC`` (CLOCK_MONOTONIC in [us]), as systemd wants.

        Send :meth:`ready` again when the reload is done.
        """
        usec = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        return self.notify(RELOADING=1, MONOTONIC_USEC=usec)

    def stopping(self) -> bool:
        """``STOPPING=1``: shutdown has begun."""
        return self.notify(STOPPING=1)

    # ------------------------------------------------------------------ #

    def _send(self, message: str) -> bool:
        if self._address is None:
            return False
        with self._lock:
            if self._closed:
                return False
            try:
                if self._sock is None:
                    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                    sock.settimeout(_SEND_TIMEOUT_S)
                    self._sock = sock
                self._sock.sendto(message.encode("utf-8"), self._address)
                return True
            except OSError as exc:
                if not self._error_logged:
                    # Once only: a missing socket would otherwise flood the log.
                    self._error_logged = True
                    _log.debug("sd_notify to %r failed: %s", self._address, exc)
                return False

    def close(self) -> None:
        """Close the socket; later calls send nothing. Safe to call twice."""
        with self._lock:
            self._closed = True
            if self._sock is not None:
                self._sock.close()
                self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"Notifier(address={self._address!r}, watchdog_usec={self._watchdog_usec}, "
            f"watchdog_pid={self._watchdog_pid}, closed={self._closed})"
        )


class WatchdogGate:
    """Liveness of the daemon's components, for deciding whether to ping the watchdog.

    Each component calls :meth:`beat` from its own loop; the health thread
    sends ``WATCHDOG=1`` only when :meth:`healthy`. Times are monotonic
    seconds (``time.monotonic()`` when not given). Thread-safe.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, float | None] = {}

    def register(self, name: str, now_s: float | None = None) -> None:
        """Declare a component that must beat.

        With ``now_s`` the registration counts as a first beat at that time
        (a start-up grace period); without it the gate stays unhealthy until
        the component's first :meth:`beat`.
        """
        with self._lock:
            self._last[name] = now_s

    def unregister(self, name: str) -> None:
        """Stop requiring beats from ``name`` (a component that shut down on purpose)."""
        with self._lock:
            self._last.pop(name, None)

    def beat(self, name: str, now_s: float | None = None) -> None:
        """Record that ``name`` is alive at ``now_s`` [s]; registers it on first use."""
        t = time.monotonic() if now_s is None else float(now_s)
        with self._lock:
            self._last[name] = t

    @property
    def components(self) -> tuple[str, ...]:
        """Registered component names, sorted."""
        with self._lock:
            return tuple(sorted(self._last))

    def stale(self, now_s: float | None = None, max_age_s: float = 1.0) -> list[str]:
        """Components that have not beaten within ``max_age_s`` [s] of ``now_s``, sorted."""
        if not max_age_s > 0:
            raise InputError(ErrorCode.INVALID_VALUE, f"max_age_s must be > 0, got {max_age_s!r}")
        now = time.monotonic() if now_s is None else float(now_s)
        with self._lock:
            return sorted(
                name for name, last in self._last.items() if last is None or now - last > max_age_s
            )

    def healthy(self, now_s: float | None = None, max_age_s: float = 1.0) -> bool:
        """True when every registered component beat within ``max_age_s`` [s] of ``now_s``.

        Vacuously true when nothing is registered.
        """
        return not self.stale(now_s, max_age_s)
