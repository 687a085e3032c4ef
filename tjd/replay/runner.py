"""Replay recorded sessions against today's planner (``tjd replay``, docs/contracts.md).

For every recorded ``/tjd/task`` with a recorded ``/tjd/solution`` (matched by
task id, in order), the task message is planned again exactly as recorded,
with the defaults of the recorded config's ``planner`` section, and the new
Solution is compared with the recorded one. (Only the budget may grow: tasks
recorded ``optimal`` or ``feasible`` get at least :data:`OPTIMAL_BUDGET_SCALE`
times their budget. That cannot change a deterministic converged answer, and a
budget-cut one was a prefix of the same search, so more budget keeps a busy
machine from making either look worse.) ``/tjd/rejected`` records (payloads
that were not a readable task) are fed to the planner byte for byte and must
be rejected with the same code.

A case is a *regression* when: a solved task is no longer solved (status
lost), its objective got worse by more than ``rtol``, a rejected task is now
accepted or rejected with another code, or a trajectory (recorded or
replayed) breaks the task's limits. Each case also gets one outcome:
``identical``, ``better``, ``worse``, ``changed`` or ``rejected-ok``
(``skipped`` for answers that depend on daemon state, e.g. ``busy``).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import yaml

from ..core.task import TaskDefaults
from ..errors import ErrorCode, InputError, RecordingError
from ..recording import Recording, read_recordings
from .compare import ReplayOptions, compare_rejected, compare_task
from .report import FileResult, ReplayReport

__all__ = ["defaults_from_config_text", "replay_paths", "replay_recordings"]


def defaults_from_config_text(text: str | None) -> TaskDefaults:
    """TaskDefaults from a recorded config (YAML or JSON text); TaskDefaults() when absent.

    Reads only the ``planner`` section and ignores keys this version does not
    know, so that old recordings stay replayable. Raises
    :class:`~tjd.errors.RecordingError` when the text is not YAML/JSON.
    """
    if not text:
        return TaskDefaults()

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RecordingError(f"recorded config: not YAML/JSON: {exc}") from exc
    planner = data.get("planner") if isinstance(data, Mapping) else None
    if not isinstance(planner, Mapping):
        return TaskDefaults()
    known = {f.name for f in fields(TaskDefaults)}
    kwargs: dict[str, Any] = {k: v for k, v in planner.items() if k in known and k != "mode"}
    weights = planner.get("weights")
    if isinstance(weights, Mapping):
        if "time" in weights:
            kwargs["weight_time"] = weights["time"]
        if "jerk" in weights:
            kwargs["weight_jerk"] = weights["jerk"]
    try:
        return TaskDefaults(**kwargs)
    except TypeError as exc:
        raise RecordingError(f"recorded config planner section: {exc}") from exc


def replay_recordings(
    recordings: Iterable[Recording],
    *,
    rtol: float = 1e-6,
    budget_scale: float = 1.0,
    feasible_rtol: float | None = None,
) -> ReplayReport:
    """Replay already-read recordings (in the order given) and compare.

    ``rtol``: relative tolerance on objectives and intervals. ``budget_scale``:
    factor on every task's ``budget_ms`` (a slow CI machine can give the
    anytime planner the time the recording machine needed; converged runs do
    not depend on it). ``feasible_rtol``: objective tolerance for tasks
    recorded ``feasible`` (cut by their budget, so machine-dependent); None
    means ``rtol``.
    """
    if feasible_rtol is not None and not (math.isfinite(feasible_rtol) and feasible_rtol >= 0):
        raise InputError(
            ErrorCode.INVALID_VALUE,
            f"feasible_rtol must be a finite number >= 0, got {feasible_rtol!r}",
        )
    if not (math.isfinite(rtol) and rtol >= 0):
        raise InputError(
            ErrorCode.INVALID_VALUE, f"rtol must be a finite number >= 0, got {rtol!r}"
        )
    if not (math.isfinite(budget_scale) and budget_scale > 0):
        raise InputError(
            ErrorCode.INVALID_VALUE,
            f"budget_scale must be a finite number > 0, got {budget_scale!r}",
        )
    options = ReplayOptions(rtol, budget_scale, feasible_rtol)
    report = ReplayReport(rtol=rtol)
    pending: dict[str, collections.deque] = collections.defaultdict(collections.deque)
    for rec in recordings:
        report.files.append(
            FileResult(
                path=rec.path,
                readable=True,
                recovered=rec.recovered,
                reader=rec.reader,
                messages=len(rec.messages),
            )
        )
        try:
            defaults = defaults_from_config_text(rec.metadata.get("config"))
        except RecordingError as exc:
            defaults = TaskDefaults()
            report.files[-1].error = f"{exc}; using TaskDefaults()"
        for topic, log_ns, _pub_ns, msg in rec.messages:  # RecordedMessage
            if topic == "/tjd/task":
                tid = msg.get("id")
                if isinstance(tid, str):
                    pending[tid].append((msg, defaults, log_ns))
                else:
                    report.unmatched_tasks += 1
            elif topic == "/tjd/solution":
                tid = msg.get("task_id")
                queue = pending.get(tid) if isinstance(tid, str) else None
                if not queue:
                    report.unmatched_solutions += 1
                    continue
                task_msg, task_defaults, task_ns = queue.popleft()
                report.cases.append(
                    compare_task(task_msg, msg, task_defaults, options, rec.path, task_ns)
                )
            elif topic == "/tjd/rejected":
                report.cases.append(compare_rejected(msg, defaults, rec.path, log_ns))
    report.unmatched_tasks += sum(len(q) for q in pending.values())
    return report


def replay_paths(
    paths: Iterable[str | Path],
    *,
    rtol: float = 1e-6,
    budget_scale: float = 1.0,
    feasible_rtol: float | None = None,
) -> ReplayReport:
    """Read files and directories (their ``*.mcap``, by name) and replay them together.

    Unreadable files are listed in the report; the exit code is 2 only when
    none could be read.
    """
    if not (math.isfinite(rtol) and rtol >= 0):
        raise InputError(
            ErrorCode.INVALID_VALUE, f"rtol must be a finite number >= 0, got {rtol!r}"
        )
    if not (math.isfinite(budget_scale) and budget_scale > 0):
        raise InputError(
            ErrorCode.INVALID_VALUE,
            f"budget_scale must be a finite number > 0, got {budget_scale!r}",
        )
    readable: list[Recording] = []
    unreadable: list[FileResult] = []
    for path, item in read_recordings(paths):
        if isinstance(item, RecordingError):
            unreadable.append(FileResult(path=str(path), readable=False, error=str(item)))
        else:
            readable.append(item)
    report = replay_recordings(
        readable, rtol=rtol, budget_scale=budget_scale, feasible_rtol=feasible_rtol
    )
    report.files = unreadable + report.files
    return report
