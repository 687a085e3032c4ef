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

import base64
import binascii
import collections
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, RecordingError, TjdError
from ..recording import Recording, read_recordings
from .partial import judge_unreplayable

__all__ = [
    "OPTIMAL_BUDGET_SCALE",
    "OUTCOMES",
    "STATE_CODES",
    "CaseResult",
    "FileResult",
    "ReplayReport",
    "check_limits",
    "defaults_from_config_text",
    "replay_paths",
    "replay_recordings",
]

OUTCOMES = ("identical", "better", "worse", "changed", "rejected-ok", "skipped")
#: Rejection codes that depend on the daemon's state, not on the task: not replayable.
STATE_CODES = frozenset({"busy", "start_mismatch"})
_OK = ("optimal", "feasible")
_LIMIT_RTOL = 1e-9  # as tjd.core.verify.LIMIT_RTOL: rounding only
#: Budget factor (at least) for re-planning tasks recorded ``optimal``.
OPTIMAL_BUDGET_SCALE = 10.0


@dataclass
class CaseResult:
    """The comparison of one recorded answer with today's."""

    kind: str  # "task" or "rejected" (a /tjd/rejected payload)
    task_id: str | None
    file: str
    log_time_ns: int
    outcome: str  # one of OUTCOMES
    regression: bool
    reasons: list[str] = field(default_factory=list)
    recorded_status: str | None = None
    replay_status: str | None = None
    recorded_code: str | None = None
    replay_code: str | None = None
    recorded_objective: float | None = None
    replay_objective: float | None = None
    objective_rel_diff: float | None = None  # (replay - recorded) / |recorded|; < 0 is better
    intervals_max_rel_diff: float | None = None


@dataclass
class FileResult:
    """How one input file was read."""

    path: str
    readable: bool
    recovered: bool = False
    reader: str | None = None
    messages: int = 0
    error: str | None = None


@dataclass
class ReplayReport:
    """Everything ``tjd replay`` found; :attr:`exit_code` is the CLI's."""

    files: list[FileResult] = field(default_factory=list)
    cases: list[CaseResult] = field(default_factory=list)
    unmatched_tasks: int = 0
    unmatched_solutions: int = 0
    rtol: float = 1e-6

    @property
    def counts(self) -> dict[str, int]:
        c = collections.Counter(r.outcome for r in self.cases)
        return {name: c.get(name, 0) for name in OUTCOMES}

    @property
    def regressions(self) -> list[CaseResult]:
        return [r for r in self.cases if r.regression]

    @property
    def worst_objective_diff(self) -> float | None:
        """Largest relative objective increase (worst case; negative: all improved)."""
        diffs = [r.objective_rel_diff for r in self.cases if r.objective_rel_diff is not None]
        return max(diffs) if diffs else None

    @property
    def worst_intervals_diff(self) -> float | None:
        diffs = [
            r.intervals_max_rel_diff for r in self.cases if r.intervals_max_rel_diff is not None
        ]
        return max(diffs) if diffs else None

    @property
    def exit_code(self) -> int:
        """0 nothing regressed, 1 something did, 2 no input could be read."""
        if not any(f.readable for f in self.files):
            return 2
        return 1 if self.regressions else 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "exit_code": self.exit_code,
            "rtol": self.rtol,
            "counts": self.counts,
            "regressions": len(self.regressions),
            "worst_objective_rel_diff": self.worst_objective_diff,
            "worst_intervals_rel_diff": self.worst_intervals_diff,
            "unmatched_tasks": self.unmatched_tasks,
            "unmatched_solutions": self.unmatched_solutions,
            "files": [asdict(f) for f in self.files],
            "cases": [asdict(c) for c in self.cases],
        }

    def format_table(self) -> str:
        """The human-readable report: files, counts, worst differences, regressions."""
        lines = []
        for f in self.files:
            if not f.readable:
                lines.append(f"{f.path}: UNREADABLE: {f.error}")
            elif f.recovered:
                lines.append(
                    f"{f.path}: cut short (crash?), streaming reader recovered "
                    f"{f.messages} messages up to the last complete chunk"
                )
            else:
                lines.append(f"{f.path}: {f.messages} messages (indexed)")
        lines.append("")
        counts = self.counts
        width = max(len(k) for k in OUTCOMES)
        lines.append(f"{'outcome':<{width}}  count")
        for name in OUTCOMES:
            lines.append(f"{name:<{width}}  {counts[name]:5d}")
        lines.append(f"{'total':<{width}}  {len(self.cases):5d}")
        if self.unmatched_tasks or self.unmatched_solutions:
            lines.append(
                f"not compared: {self.unmatched_tasks} tasks without a recorded solution, "
                f"{self.unmatched_solutions} solutions without a recorded task"
            )
        wo, wi = self.worst_objective_diff, self.worst_intervals_diff
        lines.append(
            "worst objective difference: "
            + ("n/a" if wo is None else f"{wo:+.3e} (relative, + is worse)")
        )
        lines.append(
            "worst interval difference:  " + ("n/a" if wi is None else f"{wi:.3e} (relative)")
        )
        regs = self.regressions
        changed = [r for r in self.cases if r.outcome == "changed" and not r.regression]
        if changed:
            lines.append("")
            lines.append(f"changed, not regressions: {len(changed)}")
            for r in changed[:20]:
                who = r.task_id if r.task_id is not None else "(no id)"
                lines.append(f"  {r.kind} {who} [{Path(r.file).name}]: {'; '.join(r.reasons)}")
            if len(changed) > 20:
                lines.append(f"  … and {len(changed) - 20} more (see --json)")
        lines.append("")
        if regs:
            lines.append(f"REGRESSIONS: {len(regs)}")
            for r in regs:
                who = r.task_id if r.task_id is not None else "(no id)"
                lines.append(f"  {r.kind} {who} [{Path(r.file).name}]: {'; '.join(r.reasons)}")
        else:
            lines.append("no regressions" if self.cases else "nothing to compare")
        return "\n".join(lines)


# --------------------------------------------------------------------------- defaults


def defaults_from_config_text(text: str | None) -> Any:
    """TaskDefaults from a recorded config (YAML or JSON text); TaskDefaults() when absent.

    Reads only the ``planner`` section and ignores keys this version does not
    know, so that old recordings stay replayable. Raises
    :class:`~tjd.errors.RecordingError` when the text is not YAML/JSON.
    """
    from ..core.task import TaskDefaults

    if not text:
        return TaskDefaults()
    import yaml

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


# --------------------------------------------------------------------------- limits


def check_limits(
    peak: Mapping[str, Sequence[float]],
    limits: Any,
    joints: Sequence[str],
    rtol: float = _LIMIT_RTOL,
) -> list[str]:
    """Limit violations of per-joint ``peak`` values (from Trajectory.peaks()) against ``limits``.

    Returns one message per violated limit, naming the JSON pointer
    (``/limits/velocity/1``), the peak and the limit; empty when all hold.
    """
    out: list[str] = []
    for name in ("velocity", "acceleration", "jerk"):
        lim = getattr(limits, name)
        if lim is None:
            continue
        for j, (p, l) in enumerate(zip(peak[name], lim)):
            if not p <= l * (1.0 + rtol):
                out.append(f"/limits/{name}/{j} ({joints[j]}): peak {p:.9g} > limit {l:.9g}")
    if limits.position_min is not None:
        for j, (p, l) in enumerate(zip(peak["position_min"], limits.position_min)):
            if not p >= l - rtol * max(1.0, abs(l)):
                out.append(f"/limits/position_min/{j} ({joints[j]}): reaches {p:.9g} < {l:.9g}")
    if limits.position_max is not None:
        for j, (p, l) in enumerate(zip(peak["position_max"], limits.position_max)):
            if not p <= l + rtol * max(1.0, abs(l)):
                out.append(f"/limits/position_max/{j} ({joints[j]}): reaches {p:.9g} > {l:.9g}")
    return out


def _flag_limit_problems(
    res: CaseResult, solution: Any, limits: Any, joints: Sequence[str], what: str
) -> None:
    """Mark ``res`` a regression, with the reasons, when ``solution`` breaks a limit (no-op without limits)."""
    if limits is None:
        return
    probs = _solution_limit_problems(solution, limits, joints, what)
    if probs:
        res.regression = True
        res.reasons += probs


def _solution_limit_problems(
    solution: Any, limits: Any, joints: Sequence[str], what: str
) -> list[str]:
    try:
        peaks = solution.trajectory().peaks()
    except (TjdError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return [f"{what} solution has no usable trajectory: {exc}"]
    return [f"{what} solution breaks {p}" for p in check_limits(peaks, limits, joints)]


# --------------------------------------------------------------------------- comparison


def _rel(a: float, b: float) -> float:
    """(a - b) / |b|, robust at b == 0."""
    return (a - b) / max(abs(b), 1e-300)


def _code(sol: Any) -> str | None:
    err = sol.error if not isinstance(sol, Mapping) else sol.get("error")
    return err.get("code") if isinstance(err, Mapping) else None


def _scaled(task_msg: Mapping, defaults: Any, scale: float) -> tuple[dict, Any]:
    """The task with ``scale`` times its budget (the caps scaled alike)."""
    from dataclasses import replace

    msg = dict(task_msg)
    if scale == 1.0:
        return msg, defaults
    budget = msg.get("budget_ms", defaults.budget_ms)
    if isinstance(budget, (int, float)) and not isinstance(budget, bool):
        msg["budget_ms"] = float(budget) * scale
    return msg, replace(
        defaults,
        budget_ms=defaults.budget_ms * scale,
        max_budget_ms=defaults.max_budget_ms * max(scale, 1.0),
    )


def _compare_task(
    task_msg: Mapping,
    recorded: Mapping,
    defaults: Any,
    rtol: float,
    file: str,
    log_ns: int,
    budget_scale: float = 1.0,
    feasible_rtol: float | None = None,
) -> CaseResult:
    from ..core.planner import plan_payload
    from ..core.solution import Solution
    from ..core.task import Task

    task_id = recorded.get("task_id")
    if task_id is None:
        raw = task_msg.get("id")
        task_id = raw if isinstance(raw, str) else None
    res = CaseResult(
        kind="task",
        task_id=task_id,
        file=file,
        log_time_ns=log_ns,
        outcome="changed",
        regression=False,
        recorded_status=recorded.get("status"),
        recorded_code=_code(recorded),
        recorded_objective=recorded.get("objective"),
    )
    if res.recorded_code in STATE_CODES:
        res.outcome = "skipped"
        res.reasons.append(f"recorded answer {res.recorded_code!r} depends on the daemon's state")
        return res
    try:
        rec_sol = Solution.from_dict(recorded)
    except (TjdError, ValueError, TypeError) as exc:
        res.outcome = "skipped"
        res.reasons.append(f"recorded solution unreadable: {exc}")
        return res

    scale = budget_scale
    if rec_sol.status in ("optimal", "feasible"):
        # A converged run does not depend on its deadline (the planner is
        # deterministic), so extra budget cannot change the answer; it only
        # keeps a busy CI machine from cutting the re-plan short. A budget-cut
        # run is a prefix of the same deterministic search, so more budget
        # can only match or beat it: replay then checks "not worse" however
        # fast the machine is. Replay checks results, not speed
        # (tools/bench_planner.py does that).
        scale = max(scale, OPTIMAL_BUDGET_SCALE)
    new = plan_payload(*_scaled(task_msg, defaults, scale))
    res.replay_status = new.status
    res.replay_code = _code(new)
    res.replay_objective = new.objective

    # the task's limits, read with the same defaults (for the limit checks)
    limits = joints = None
    try:
        task = Task.from_dict(dict(task_msg), defaults)
        limits, joints = task.limits, list(task.joints)
    except InputError:
        pass

    if not rec_sol.ok:  # recorded rejected / infeasible: must stay so, same code
        if new.status == rec_sol.status and res.replay_code == res.recorded_code:
            res.outcome = "rejected-ok"
        elif new.ok and (rec_sol.status == "infeasible" or res.recorded_code == "internal"):
            # the planner now solves what it could not (or crashed on): better, if the limits hold
            res.outcome = "better"
            res.reasons.append(f"recorded {rec_sol.status} ({res.recorded_code}), now solved")
        else:
            res.outcome = "changed"
            res.regression = True
            now = f"{new.status}" + (f" ({res.replay_code})" if res.replay_code else "")
            res.reasons.append(f"recorded {rec_sol.status} ({res.recorded_code}), now {now}")
        if new.ok:
            _flag_limit_problems(res, new, limits, joints, "replayed")
        return res

    # recorded solved
    _flag_limit_problems(res, rec_sol, limits, joints, "recorded")
    if not new.ok:
        res.outcome = "changed"
        res.regression = True
        res.reasons.append(
            f"status lost: recorded {rec_sol.status}, now {new.status}"
            + (f" ({res.replay_code}: {new.error.get('message')})" if new.error else "")
        )
        return res
    _flag_limit_problems(res, new, limits, joints, "replayed")

    rec_obj = float(rec_sol.objective) if rec_sol.objective is not None else math.nan
    new_obj = float(new.objective) if new.objective is not None else math.nan
    res.objective_rel_diff = _rel(new_obj, rec_obj)
    same_intervals = None
    if rec_sol.intervals is not None and new.intervals is not None:
        if rec_sol.intervals.shape == new.intervals.shape:
            diff = np.abs(new.intervals - rec_sol.intervals) / np.maximum(
                np.abs(rec_sol.intervals), 1e-300
            )
            res.intervals_max_rel_diff = float(diff.max())
            same_intervals = bool(res.intervals_max_rel_diff <= rtol)
        else:
            same_intervals = False
            res.reasons.append(
                f"interval count changed: {rec_sol.intervals.shape[0]} -> {new.intervals.shape[0]}"
            )

    if not (math.isfinite(rec_obj) and math.isfinite(new_obj)):
        res.outcome = "changed"
        res.regression = True
        res.reasons.append(f"objective not finite: recorded {rec_obj}, now {new_obj}")
    elif res.objective_rel_diff > rtol:
        res.outcome = "worse"
        # a budget-cut answer depends on the machine's speed: its own tolerance
        allowed = (
            rtol
            if rec_sol.status == "optimal" or feasible_rtol is None
            else max(rtol, feasible_rtol)
        )
        res.regression = res.objective_rel_diff > allowed
        res.reasons.append(
            f"objective worse: {rec_obj:.9g} -> {new_obj:.9g} "
            f"({res.objective_rel_diff:+.3e} relative"
            + (
                ""
                if res.regression
                else f", within --feasible-rtol {allowed:g} for a budget-cut run"
            )
            + ")"
        )
    elif res.objective_rel_diff < -rtol:
        res.outcome = "better"
    elif rec_sol.status == "optimal":
        # a converged run is deterministic: the same intervals are expected
        if new.status == "optimal" and same_intervals:
            res.outcome = "identical"
        else:
            res.outcome = "changed"
            if new.status != "optimal":
                res.reasons.append(f"recorded optimal, now {new.status} (budget ran out?)")
            if same_intervals is False:
                res.reasons.append(
                    f"intervals differ by up to {res.intervals_max_rel_diff:.3e} "
                    f"(relative) at the same objective"
                )
    else:
        # recorded "feasible": the budget cut that run, intervals need not agree
        if new.status == rec_sol.status:
            res.outcome = "identical"
        else:
            res.outcome = "changed"
            res.reasons.append(
                f"recorded {rec_sol.status} (budget cut), now {new.status} at the same objective"
            )
    return res


def _compare_rejected(record: Mapping, defaults: Any, file: str, log_ns: int) -> CaseResult:
    from ..core.planner import plan_payload

    err = record.get("error") if isinstance(record.get("error"), Mapping) else {}
    res = CaseResult(
        kind="rejected",
        task_id=None,
        file=file,
        log_time_ns=log_ns,
        outcome="changed",
        regression=False,
        recorded_status="rejected",
        recorded_code=err.get("code"),
    )
    try:
        payload = base64.b64decode(str(record.get("payload_base64", "")), validate=True)
    except (binascii.Error, ValueError) as exc:
        res.outcome = "skipped"
        res.reasons.append(f"payload_base64 unreadable: {exc}")
        return res
    if res.recorded_code in STATE_CODES:
        res.outcome = "skipped"
        res.reasons.append(f"recorded answer {res.recorded_code!r} depends on the daemon's state")
        return res
    if record.get("truncated") or record.get("encoding"):
        return judge_unreplayable(record, defaults, res)
    new = plan_payload(payload, defaults)
    res.task_id = new.task_id
    res.replay_status = new.status
    res.replay_code = _code(new)
    if new.status == "rejected" and res.replay_code == res.recorded_code:
        res.outcome = "rejected-ok"
    else:
        res.regression = True
        shown = payload[:60].decode("utf-8", errors="replace")
        res.reasons.append(
            f"payload {shown!r}{'…' if len(payload) > 60 else ''} was rejected "
            f"({res.recorded_code}), now {new.status}"
            + (f" ({res.replay_code})" if res.replay_code else "")
        )
    return res


# --------------------------------------------------------------------------- driver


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
        raise ValueError(f"feasible_rtol must be a finite number >= 0, got {feasible_rtol!r}")
    if not (math.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol!r}")
    if not (math.isfinite(budget_scale) and budget_scale > 0):
        raise ValueError(f"budget_scale must be a finite number > 0, got {budget_scale!r}")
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
            from ..core.task import TaskDefaults

            defaults = TaskDefaults()
            report.files[-1].error = f"{exc}; using TaskDefaults()"
        for topic, log_ns, _pub_ns, msg in rec.messages:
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
                    _compare_task(
                        task_msg,
                        msg,
                        task_defaults,
                        rtol,
                        rec.path,
                        task_ns,
                        budget_scale,
                        feasible_rtol,
                    )
                )
            elif topic == "/tjd/rejected":
                report.cases.append(_compare_rejected(msg, defaults, rec.path, log_ns))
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
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol!r}")
    if not (math.isfinite(budget_scale) and budget_scale > 0):
        raise ValueError(f"budget_scale must be a finite number > 0, got {budget_scale!r}")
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
