"""tools/soak.py's second witness: the daemon's own recording of every setpoint.

The stream publishes with Zenoh's congestion control DROP (tjd.daemon.stream):
when a loaded machine keeps Zenoh's sending thread from its socket for longer
than the link's queue lasts, Zenoh drops setpoints on the way to a subscriber,
which then sees a seq gap that the daemon did not make. The recording
(``recording.setpoint_every: 1``, the default) holds what the daemon
published, so after the daemon has stopped the soak

- checks every recorded setpoint with a second :class:`SetpointChecker`, with
  the recorded tasks' limits: the whole stream, nothing lost on a wire, so a
  gap or a violation there is the daemon's;
- looks up each seq the subscriber missed: in the recording means lost on the
  wire (``wire_lost``), not in it means never published (``never_published``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from _setpoint_checker import SetpointChecker

__all__ = ["cross_check"]

SETPOINT_TOPIC = "/tjd/setpoint"
TASK_TOPIC = "/tjd/task"


def _messages(path: Path, topic: str) -> Iterator[dict[str, Any]]:
    """The decoded messages of ``topic`` in ``path``, in log-time order (streamed, not loaded)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[topic]):
            yield json.loads(message.data)


def cross_check(recdir: Path, period_ns: int, missing: Sequence[Sequence[int]]) -> dict[str, Any]:
    """Check the recordings in ``recdir`` and account for the subscriber's ``missing`` seq
    ranges (inclusive ``(first, last)`` pairs). Returns the summary's ``recording_check``."""
    files = sorted(recdir.glob("*.mcap"))
    checker = SetpointChecker(period_ns)
    wanted = {seq for first, last in missing for seq in range(first, last + 1)}
    found: set[int] = set()
    errors: list[str] = []
    if not files:
        errors.append(f"no recording in {recdir}")
    for path in files:
        try:
            for task in _messages(path, TASK_TOPIC):
                if "id" in task and "limits" in task and "waypoints" in task:
                    checker.add_task(task)
            for sp in _messages(path, SETPOINT_TOPIC):
                checker.feed(sp)
                if sp["seq"] in wanted:
                    found.add(sp["seq"])
        except Exception as exc:  # a damaged file is a finding, not a crash of the soak
            errors.append(f"{path.name}: {type(exc).__name__}: {exc}")
    return {
        "files": len(files),
        "setpoints": checker.samples,
        "seq_gaps": checker.seq_gaps,
        "violations": dict(checker.violations),
        "violation_examples": checker.examples,
        "wire_lost": len(found),
        "never_published": len(wanted - found),
        "errors": errors,
        "ok": checker.ok and not errors and checker.samples > 0 and wanted <= found,
    }
