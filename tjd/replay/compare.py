"""One recorded answer planned again and compared (:func:`compare_task`,
:func:`compare_rejected`); the rules are those of the :mod:`tjd.replay` docstring."""

from __future__ import annotations

import base64
import binascii
import dataclasses
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ..core.planner import plan_payload
from ..core.solution import Solution, SolutionStatus
from ..core.task import Task, TaskDefaults
from ..core.verify import limit_violations
from ..errors import ErrorCode, InputError, TjdError
from .partial import judge_unreplayable
from .report import CaseKind, CaseResult, Outcome

__all__ = [
    "OPTIMAL_BUDGET_SCALE",
    "STATE_CODES",
    "ReplayOptions",
    "compare_rejected",
    "compare_task",
]

#: Rejection codes that depend on the daemon's state, not on the task: not replayable.
STATE_CODES = frozenset({ErrorCode.BUSY.value, ErrorCode.START_MISMATCH.value})
#: Budget factor (at least) for re-planning tasks recorded ``optimal``.
OPTIMAL_BUDGET_SCALE = 10.0


class ReplayOptions(NamedTuple):
    """How strictly to compare (see :func:`tjd.replay.replay_recordings`)."""

    rtol: float = 1e-6  # on objectives and intervals
    budget_scale: float = 1.0  # factor on every task's budget_ms
    feasible_rtol: float | None = None  # objective tolerance for budget-cut recordings


def _rel(a: float, b: float) -> float:
    """(a - b) / |b|, robust at b == 0."""
    return (a - b) / max(abs(b), 1e-300)


def _code(sol: Solution | Mapping[str, Any]) -> str | None:
    err = sol.get("error") if isinstance(sol, Mapping) else sol.error
    code = err.get("code") if isinstance(err, Mapping) else None
    return None if code is None else str(code)


def _scaled(task_msg: Mapping, defaults: TaskDefaults, scale: float) -> tuple[dict, TaskDefaults]:
    """The task with ``scale`` times its budget (the caps scaled alike)."""
    msg = dict(task_msg)
    if scale == 1.0:
        return msg, defaults
    budget = msg.get("budget_ms", defaults.budget_ms)
    if isinstance(budget, (int, float)) and not isinstance(budget, bool):
        msg["budget_ms"] = float(budget) * scale
    return msg, dataclasses.replace(
        defaults,
        budget_ms=defaults.budget_ms * scale,
        max_budget_ms=defaults.max_budget_ms * max(scale, 1.0),
    )


def _flag_limit_problems(res: CaseResult, solution: Solution, task: Task | None, what: str) -> None:
    """Mark ``res`` a regression, with the reasons, when ``solution`` breaks a limit of ``task``."""
    if task is None:
        return
    try:
        peaks = solution.trajectory().peaks()
    except (TjdError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        res.regression = True
        res.reasons.append(f"{what} solution has no usable trajectory: {exc}")
        return
    scale = float(np.max(np.abs(task.waypoints)))
    broken = limit_violations(peaks, task.limits, task.joints, position_scale=scale)
    if broken:
        res.regression = True
        res.reasons += [f"{what} solution breaks {v}" for v in broken]


def compare_task(
    task_msg: Mapping,
    recorded: Mapping,
    defaults: TaskDefaults,
    options: ReplayOptions,
    file: str,
    log_ns: int,
) -> CaseResult:
    """Plan a recorded ``/tjd/task`` again and compare with its recorded ``/tjd/solution``."""
    task_id = recorded.get("task_id")
    if task_id is None:
        raw = task_msg.get("id")
        task_id = raw if isinstance(raw, str) else None
    res = CaseResult.opened(CaseKind.TASK, task_id, file, log_ns, recorded.get("status"))
    res.recorded_code, res.recorded_objective = _code(recorded), recorded.get("objective")
    if res.recorded_code in STATE_CODES:
        res.outcome = Outcome.SKIPPED
        res.reasons.append(f"recorded answer {res.recorded_code!r} depends on the daemon's state")
        return res
    try:
        rec_sol = Solution.from_dict(recorded)
    except (TjdError, ValueError, TypeError) as exc:
        res.outcome = Outcome.SKIPPED
        res.reasons.append(f"recorded solution unreadable: {exc}")
        return res
    scale = options.budget_scale
    if rec_sol.ok:
        # A converged run does not depend on its deadline (the planner is
        # deterministic), so extra budget cannot change the answer; it only
        # keeps a busy CI machine from cutting the re-plan short. A budget-cut
        # run is a prefix of the same deterministic search, so more budget
        # can only match or beat it: replay then checks "not worse" however
        # fast the machine is. Replay checks results, not speed
        # (tools/bench_planner.py does that).
        scale = max(scale, OPTIMAL_BUDGET_SCALE)
    new = plan_payload(*_scaled(task_msg, defaults, scale))
    res.replay_status = new.status.value
    res.replay_code = _code(new)
    res.replay_objective = new.objective
    try:  # the task's limits, read with the same defaults (for the limit checks)
        task: Task | None = Task.from_dict(dict(task_msg), defaults)
    except InputError:
        task = None
    if not rec_sol.ok:
        _judge_unsolved(res, rec_sol, new, task)
    else:
        _flag_limit_problems(res, rec_sol, task, "recorded")
        _judge_solved(res, rec_sol, new, task, options)
    return res


def _judge_unsolved(res: CaseResult, rec_sol: Solution, new: Solution, task: Task | None) -> None:
    """Recorded rejected / infeasible: it must stay so, with the same code."""
    if new.status == rec_sol.status and res.replay_code == res.recorded_code:
        res.outcome = Outcome.REJECTED_OK
    elif new.ok and (
        rec_sol.status is SolutionStatus.INFEASIBLE or res.recorded_code == ErrorCode.INTERNAL
    ):
        # the planner now solves what it could not (or crashed on): better, if the limits hold
        res.outcome = Outcome.BETTER
        res.reasons.append(f"recorded {rec_sol.status} ({res.recorded_code}), now solved")
    else:
        res.outcome = Outcome.CHANGED
        res.regression = True
        now = f"{new.status}" + (f" ({res.replay_code})" if res.replay_code else "")
        res.reasons.append(f"recorded {rec_sol.status} ({res.recorded_code}), now {now}")
    if new.ok:
        _flag_limit_problems(res, new, task, "replayed")


def _interval_agreement(
    res: CaseResult, rec_sol: Solution, new: Solution, rtol: float
) -> bool | None:
    """True when the intervals agree within ``rtol`` (None: nothing to compare)."""
    if rec_sol.intervals is None or new.intervals is None:
        return None
    if rec_sol.intervals.shape != new.intervals.shape:
        res.reasons.append(
            f"interval count changed: {rec_sol.intervals.shape[0]} -> {new.intervals.shape[0]}"
        )
        return False
    diff = np.abs(new.intervals - rec_sol.intervals) / np.maximum(np.abs(rec_sol.intervals), 1e-300)
    res.intervals_max_rel_diff = float(diff.max())
    return bool(res.intervals_max_rel_diff <= rtol)


def _judge_solved(
    res: CaseResult, rec_sol: Solution, new: Solution, task: Task | None, options: ReplayOptions
) -> None:
    """Recorded solved: still solved, not worse, and (converged) the same intervals."""
    if not new.ok:
        res.outcome = Outcome.CHANGED
        res.regression = True
        why = f" ({res.replay_code}: {new.error.get('message')})" if new.error else ""
        res.reasons.append(f"status lost: recorded {rec_sol.status}, now {new.status}{why}")
        return
    _flag_limit_problems(res, new, task, "replayed")
    rtol = options.rtol
    rec_obj = float(rec_sol.objective) if rec_sol.objective is not None else math.nan
    new_obj = float(new.objective) if new.objective is not None else math.nan
    res.objective_rel_diff = _rel(new_obj, rec_obj)
    same_intervals = _interval_agreement(res, rec_sol, new, rtol)
    if not (math.isfinite(rec_obj) and math.isfinite(new_obj)):
        res.outcome = Outcome.CHANGED
        res.regression = True
        res.reasons.append(f"objective not finite: recorded {rec_obj}, now {new_obj}")
    elif res.objective_rel_diff > rtol:
        res.outcome = Outcome.WORSE
        # a budget-cut answer depends on the machine's speed: its own tolerance
        budget_cut = rec_sol.status is SolutionStatus.FEASIBLE and options.feasible_rtol is not None
        allowed = max(rtol, options.feasible_rtol) if budget_cut else rtol
        res.regression = res.objective_rel_diff > allowed
        within = (
            "" if res.regression else f", within --feasible-rtol {allowed:g} for a budget-cut run"
        )
        res.reasons.append(
            f"objective worse: {rec_obj:.9g} -> {new_obj:.9g} "
            f"({res.objective_rel_diff:+.3e} relative{within})"
        )
    elif res.objective_rel_diff < -rtol:
        res.outcome = Outcome.BETTER
    elif rec_sol.status is SolutionStatus.OPTIMAL:
        _judge_same_objective_converged(res, new, same_intervals)
    elif (
        new.status == rec_sol.status
    ):  # recorded "feasible": the budget cut it, intervals may differ
        res.outcome = Outcome.IDENTICAL
    else:
        res.outcome = Outcome.CHANGED
        res.reasons.append(
            f"recorded {rec_sol.status} (budget cut), now {new.status} at the same objective"
        )


def _judge_same_objective_converged(
    res: CaseResult, new: Solution, same_intervals: bool | None
) -> None:
    """A converged run is deterministic: the same intervals are expected."""
    if new.status is SolutionStatus.OPTIMAL and same_intervals:
        res.outcome = Outcome.IDENTICAL
        return
    res.outcome = Outcome.CHANGED
    if new.status is not SolutionStatus.OPTIMAL:
        res.reasons.append(f"recorded optimal, now {new.status} (budget ran out?)")
    if same_intervals is False:
        res.reasons.append(
            f"intervals differ by up to {res.intervals_max_rel_diff:.3e} "
            f"(relative) at the same objective"
        )


def compare_rejected(record: Mapping, defaults: TaskDefaults, file: str, log_ns: int) -> CaseResult:
    """Feed a recorded ``/tjd/rejected`` payload to the planner byte for byte: rejected alike?"""
    err = record.get("error") if isinstance(record.get("error"), Mapping) else {}
    res = CaseResult.opened(CaseKind.REJECTED, None, file, log_ns, SolutionStatus.REJECTED.value)
    res.recorded_code = err.get("code")
    try:
        payload = base64.b64decode(str(record.get("payload_base64", "")), validate=True)
    except (binascii.Error, ValueError) as exc:
        res.outcome = Outcome.SKIPPED
        res.reasons.append(f"payload_base64 unreadable: {exc}")
        return res
    if res.recorded_code in STATE_CODES:
        res.outcome = Outcome.SKIPPED
        res.reasons.append(f"recorded answer {res.recorded_code!r} depends on the daemon's state")
        return res
    if record.get("truncated") or record.get("encoding"):
        return judge_unreplayable(record, defaults, res)
    new = plan_payload(payload, defaults)
    res.task_id = new.task_id
    res.replay_status = new.status.value
    res.replay_code = _code(new)
    if new.status is SolutionStatus.REJECTED and res.replay_code == res.recorded_code:
        res.outcome = Outcome.REJECTED_OK
    else:
        res.regression = True
        shown = payload[:60].decode("utf-8", errors="replace")
        res.reasons.append(
            f"payload {shown!r}{'…' if len(payload) > 60 else ''} was rejected "
            f"({res.recorded_code}), now {new.status}"
            + (f" ({res.replay_code})" if res.replay_code else "")
        )
    return res
