"""What ``tjd replay`` found: one :class:`CaseResult` per recorded answer, per file a
:class:`FileResult`, all in a :class:`ReplayReport` (its table, its JSON, its exit code)."""

from __future__ import annotations

import collections
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

__all__ = ["OUTCOMES", "CaseKind", "CaseResult", "FileResult", "Outcome", "ReplayReport"]


class Outcome(str, Enum):
    """How a replayed answer compares with the recorded one (a ``str`` enum: its wire value)."""

    IDENTICAL = "identical"
    BETTER = "better"
    WORSE = "worse"
    CHANGED = "changed"
    REJECTED_OK = "rejected-ok"  # rejected again, with the same code
    SKIPPED = "skipped"  # depends on the daemon's state (busy), or not replayable

    def __str__(self) -> str:
        return self.value


class CaseKind(str, Enum):
    """What was replayed."""

    TASK = "task"  # a /tjd/task with its /tjd/solution
    REJECTED = "rejected"  # a /tjd/rejected payload

    def __str__(self) -> str:
        return self.value


OUTCOMES = tuple(o.value for o in Outcome)


@dataclass
class CaseResult:
    """The comparison of one recorded answer with today's."""

    kind: CaseKind
    task_id: str | None
    file: str
    log_time_ns: int
    outcome: Outcome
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

    @classmethod
    def opened(
        cls, kind: CaseKind, task_id: str | None, file: str, log_ns: int, status: str | None
    ) -> CaseResult:
        """A case not judged yet: ``changed`` until the comparison says otherwise."""
        return cls(kind, task_id, file, log_ns, Outcome.CHANGED, False, recorded_status=status)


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
        return {o.value: c.get(o, 0) for o in Outcome}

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
            "cases": [_case_dict(c) for c in self.cases],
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
        changed = [r for r in self.cases if r.outcome is Outcome.CHANGED and not r.regression]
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


def _case_dict(case: CaseResult) -> dict[str, Any]:
    out = asdict(case)
    out["kind"], out["outcome"] = case.kind.value, case.outcome.value
    return out
