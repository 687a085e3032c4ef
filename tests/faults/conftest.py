"""Fault and input tests (issue 6): helpers on top of tests/integration/_support.py.

The daemons (``daemon_factory``, :class:`GroupDaemon` in the support module)
run in their own process group, so that a crash test can ``kill -9`` the
daemon *and* its spawned planner workers at once, and teardown can make
sure nothing is left behind.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tests.integration._support import PERIOD_NS, GroupDaemon, free_port
from tjd.client import Client

__all__ = [
    "GroupDaemon",
    "assert_contiguous",
    "fresh_status",
    "round_trip_task",
    "rss_kb",
]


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
