"""Signals the way gunicorn's arbiter takes them: the handler only queues.

A Python signal handler runs in the main thread between two bytecodes,
wherever that thread is: inside a lock, half-way through a log call. So the
handler here does nothing but put the signal number on a
:class:`queue.SimpleQueue` (safe to call re-entrantly, from a handler), which
wakes the daemon's main loop; the loop takes the signals off the queue and
dispatches each to a ``handle_<name>`` method of its owner
(``handle_term``, ``handle_hup``, ...), where locks, logging and reloads are
safe.
"""

from __future__ import annotations

import logging
import queue
import signal
import time
from collections.abc import Collection, Iterable
from types import FrameType

__all__ = ["SignalQueue", "dispatch", "signal_name"]

log = logging.getLogger("tjd.daemon")

#: Not a signal: puts this on the queue to wake the loop without one (gunicorn's WAKEUP_REQUEST).
WAKEUP = signal.NSIG


def signal_name(signum: int) -> str:
    """``SIGTERM`` -> ``"term"``: the suffix of the ``handle_<name>`` method."""
    return signal.Signals(signum).name[3:].lower()


class SignalQueue:
    """Signals received and not yet dispatched, in arrival order."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._held: list[int] = []

    def install(self, signums: Iterable[int]) -> None:
        """Make :meth:`handler` the handler of each signal (main thread only)."""
        for signum in signums:
            signal.signal(signum, self.handler)

    def handler(self, signum: int, frame: FrameType | None) -> None:
        """The signal handler: queue the signal, nothing else."""
        self._queue.put_nowait(signum)

    def put(self, signum: int) -> None:
        """Queue ``signum`` as if it had been received (any thread)."""
        self._queue.put_nowait(signum)

    def wakeup(self) -> None:
        """Wake a :meth:`take` waiting now, without a signal (any thread)."""
        self._queue.put_nowait(WAKEUP)

    def wait_for(self, signums: Collection[int], timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` [s] for one of ``signums`` and return it; None after the
        timeout or a :meth:`wakeup`. Other signals received meanwhile are kept, in order,
        for the next :meth:`take` (a caller not ready to dispatch them)."""
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                signum = self._queue.get(timeout=remaining)
            except queue.Empty:
                return None
            if signum == WAKEUP:
                return None
            if signum in signums:
                return signum
            self._held.append(signum)
        return None

    def take(self, timeout_s: float) -> list[int]:
        """The signals received, oldest first: waits up to ``timeout_s`` [s] for the first
        (not at all when some are held), then takes whatever else is queued."""
        got, self._held = self._held, []
        try:
            if not got:
                got.append(self._queue.get(timeout=timeout_s))
            while True:
                got.append(self._queue.get_nowait())
        except queue.Empty:
            pass
        return [s for s in got if s != WAKEUP]


def dispatch(owner: object, signums: Iterable[int]) -> None:
    """Call ``owner.handle_<name>()`` for each signal, in order (gunicorn's ``run()`` loop)."""
    for signum in signums:
        handle = getattr(owner, f"handle_{signal_name(signum)}", None)
        if handle is None:
            log.warning("signal %s received: nothing handles it", signal.Signals(signum).name)
            continue
        handle()
