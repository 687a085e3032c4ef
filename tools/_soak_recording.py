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

__all__ = ["cross_check", "judge_with_recording", "stream_ok"]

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


def stream_ok(summary: dict[str, Any], gaps_explained: bool = False) -> bool:
    """A soak's verdict: no limit or contract violation, nothing unexpected, the stream
    moved, and no seq gap unless ``gaps_explained`` (:func:`judge_with_recording`)."""
    others = [k for k in summary["violations"] if k != "seq_gap"]
    return (
        not others
        and not summary["unexpected"]
        and summary["moving_setpoints"] > 0
        and (summary["seq_gaps"] == 0 or gaps_explained)
    )


def judge_with_recording(summary: dict[str, Any], recdir: Path, max_wire_loss: float) -> None:
    """Judge the subscriber's seq gaps by the daemon's recording (:func:`cross_check`).

    The run stays ok with gaps only when each skipped seq is in the recording
    (lost on the wire by Zenoh's DROP, not by the daemon), they are at most
    ``max_wire_loss`` of the setpoints checked, and the recorded stream
    passes the checker whole.
    """
    rec = cross_check(recdir, round(1e9 / summary["rate_hz"]), summary["missing_seqs"])
    summary["recording_check"] = rec
    only_skips = summary["seq_gaps"] == len(summary["missing_seqs"])  # none backwards
    within = rec["wire_lost"] <= max_wire_loss * summary["setpoints_checked"]
    summary["ok"] = rec["ok"] and stream_ok(summary, gaps_explained=only_skips and within)
