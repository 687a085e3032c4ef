"""Fault and input tests (issue 6): shared fixtures on top of tests/integration/_support.py.

The daemons here run in their own process group (session), so that a crash
test can ``kill -9`` the daemon *and* its spawned planner workers at once,
and teardown can make sure nothing is left behind.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any
from unittest import mock

import pytest

from tests.integration._support import PERIOD_NS, DaemonProcess, free_port
from tjd.client import Client

__all__ = [
    "GroupDaemon",
    "assert_contiguous",
    "fresh_status",
    "round_trip_task",
    "rss_kb",
]


class GroupDaemon(DaemonProcess):
    """A :class:`DaemonProcess` started as the leader of a new session (own process group).

    The planner workers are spawned children of the daemon: only a signal to
    the whole group reaches them when the daemon is killed with SIGKILL.
    """

    def __init__(self, tmp: Path, **kwargs: Any) -> None:
        # DaemonProcess builds the command and calls subprocess.Popen itself;
        # wrapping Popen for the duration of its __init__ reuses all of that.
        real_popen = subprocess.Popen

        def popen(*args: Any, **kw: Any) -> subprocess.Popen:
            kw["start_new_session"] = True
            return real_popen(*args, **kw)

        with mock.patch.object(subprocess, "Popen", popen):
            super().__init__(tmp, **kwargs)
        self.pgid = self.proc.pid  # session leader: pgid == pid

    def kill_group(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the daemon and all its workers; reap the daemon."""
        try:
            os.killpg(self.pgid, sig)
        except ProcessLookupError:
            pass
        if sig == signal.SIGKILL:
            self.proc.wait(10)

    def group_alive(self) -> bool:
        """True while any process of the daemon's group exists (zombies excluded)."""
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                with open(f"/proc/{pid}/stat", "rb") as f:
                    fields = f.read().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            # fields[0] is the state, fields[2] the process group
            if int(fields[2]) == self.pgid and fields[0] != b"Z":
                return True
        return False

    def close(self) -> None:
        self.terminate()
        # Whatever survived a clean stop (a wedged worker): kill it. Only while the group
        # has members: Linux does not reuse a pid as long as a group of that id exists.
        if self.group_alive():
            self.kill_group(signal.SIGKILL)
        deadline = time.monotonic() + 5.0
        while self.group_alive() and time.monotonic() < deadline:
            time.sleep(0.05)


@pytest.fixture
def daemon_factory(tmp_path: Path) -> Iterator[Callable[..., tuple[GroupDaemon, Client]]]:
    """Factory: ``daemon_factory(**DaemonProcess kwargs) -> (GroupDaemon, Client)``.

    Pass ``ready=False`` to get the daemon before any client connects (the
    client is then None). Everything is closed and killed afterwards.
    """
    daemons: list[GroupDaemon] = []
    clients: list[Client] = []

    def start(*, ready: bool = True, **kwargs: Any) -> tuple[GroupDaemon, Client | None]:
        d = GroupDaemon(tmp_path, **kwargs)
        daemons.append(d)
        if not ready:
            return d, None
        c = d.client()
        clients.append(c)
        d.wait_ready(c)
        return d, c

    yield start  # type: ignore[misc]
    for c in clients:
        c.close()
    for d in daemons:
        d.close()


def fresh_status(
    client: Client,
    after_ns: int,
    timeout_s: float = 5.0,
    until: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]:
    """The first Status stamped after ``after_ns`` (CLOCK_REALTIME [ns]) for which ``until`` holds.

    ``until`` lets a caller wait for counters that are updated a moment after
    the Solution it saw; the caller still asserts exact values on the result.
    """
    deadline = time.monotonic() + timeout_s
    last: dict[str, Any] | None = None
    with client.subscribe_status() as sub:
        while time.monotonic() < deadline:
            try:
                st = sub.get(max(0.01, deadline - time.monotonic()))
            except Exception:
                break
            if st["stamp_ns"] > after_ns:
                last = st
                if until is None or until(st):
                    return st
    if last is None:
        raise AssertionError(f"no Status after {after_ns} within {timeout_s} s")
    return last


def rss_kb(pid: int, field: str = "VmRSS") -> int:
    """``field`` (VmRSS, VmHWM...) of ``/proc/<pid>/status`` in [kB]."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/{pid}/status")


def assert_contiguous(setpoints: Sequence[dict[str, Any]], period_ns: int = PERIOD_NS) -> None:
    """seq counts up by one and stamps advance by exactly one period."""
    assert setpoints, "no setpoints received"
    seqs = [sp["seq"] for sp in setpoints]
    gaps = [(a, b) for a, b in itertools.pairwise(seqs) if b != a + 1]
    assert not gaps, f"seq gaps (first 5 of {len(gaps)}): {gaps[:5]}"
    stamps = [sp["stamp_ns"] for sp in setpoints]
    bad = [(i, b - a) for i, (a, b) in enumerate(itertools.pairwise(stamps)) if b - a != period_ns]
    assert not bad, f"stamps not periodic (first 5 of {len(bad)}): {bad[:5]}"


def round_trip_task(
    task_id: str, via: Sequence[float], home: Sequence[float] = (0.0, 0.0), **extra: Any
) -> dict[str, Any]:
    """A quick 2-joint task home -> via -> home (ends where it starts, so tasks chain)."""
    from tests.integration._support import quick_task

    return quick_task(task_id, [list(home), list(via), list(home)], **extra)


def write_json(path: Path, obj: Any) -> Path:
    """Write ``obj`` as JSON (valid JSON5) to ``path``."""
    path.write_text(json.dumps(obj, indent=2))
    return path


__all__ += ["free_port", "write_json"]
