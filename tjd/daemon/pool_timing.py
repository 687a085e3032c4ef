"""The planner pool's time arithmetic: when a job or a solver build has run too long,
and how long a new job can expect to wait (admission). Pure: no processes, no locks
(:mod:`tjd.daemon.workers` calls it under its lock).

Jobs are guarded by CPU time (:class:`Guards.job_overran`): a starved worker keeps
its wall-clock budget by answering early and must not be shot for the machine's
slowness. A solver build (:class:`Build`, between jobs: ``tjd.core.solvers.cache``)
has no budget and no client waiting on it, so its watchdog only has to catch a
build that will never end, whether it spins or sleeps (a deadlock in a native
library): one generous wall-clock limit, :meth:`Guards.build_limit_s`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from ..config.loader import PlannerConfig

__all__ = [
    "BUILD_TIMEOUT_FACTOR",
    "BUILD_TIMEOUT_S",
    "HANG_FACTOR",
    "Build",
    "Guards",
    "expected_wait_ms",
]

#: A job that used no CPU for this many times its CPU allowance (wall time) is hung.
HANG_FACTOR = 10.0
#: A build may take this many times its estimate (wall time) before it is killed. The
#: estimates (``StructureKey.build_seconds``) are already 1.6-3.2 times the builds
#: measured on a quiet VM (tools/bench_builds.py); 10 times more is a machine 16-32
#: times slower than that one (a loaded 2-core VM, the worker niced) before it misfires.
BUILD_TIMEOUT_FACTOR = 10.0
#: ... and never before this long [s]: the default of ``planner.build_timeout_s`` (the
#: config owns it; the daemon depends on the config, not the other way round).
BUILD_TIMEOUT_S = PlannerConfig.build_timeout_s


@dataclass(frozen=True)
class Build:
    """A worker's solver build: when it began (monotonic [s]), its estimate [s] (the sum
    of the wanted structures' ``build_seconds``) and the shapes, in words."""

    started_s: float
    estimate_s: float
    shapes: str

    def left_s(self, now_s: float) -> float:
        """The estimated build time left [s] (0 once past the estimate)."""
        return max(0.0, self.started_s + self.estimate_s - now_s)


class _Job(Protocol):
    budget_ms: float
    started: float  # monotonic [s], when handed to its worker
    started_cpu_s: float | None  # the worker's CPU time [s] then, None where unknown


@dataclass(frozen=True)
class Guards:
    """How long jobs and builds may run: a job ``guard_factor * budget + guard_s`` of CPU
    time [s]; a build ``max(build_timeout_s, BUILD_TIMEOUT_FACTOR * estimate)`` wall [s]."""

    guard_factor: float = 2.0
    guard_s: float = 1.0
    build_timeout_s: float = BUILD_TIMEOUT_S

    def job_cpu_s(self, job: _Job) -> float:
        """How much CPU time [s] a job may use before it counts as a runaway."""
        return self.guard_factor * job.budget_ms / 1000.0 + self.guard_s

    def job_hung_at(self, job: _Job) -> float:
        """The monotonic time [s] at which a job that used no CPU counts as hung."""
        return job.started + HANG_FACTOR * self.job_cpu_s(job)

    def job_overran(self, job: _Job, cpu_s: float | None, now_s: float) -> bool:
        """Whether ``job`` has run too long (``cpu_s``: its worker's CPU time now)."""
        if now_s > self.job_hung_at(job):
            return True
        if cpu_s is None or job.started_cpu_s is None:
            return now_s - job.started > self.job_cpu_s(job)  # no CPU clock here: wall time
        return cpu_s - job.started_cpu_s > self.job_cpu_s(job)

    def build_limit_s(self, build: Build) -> float:
        """How long [s] ``build`` may take, wall time."""
        return max(self.build_timeout_s, BUILD_TIMEOUT_FACTOR * build.estimate_s)

    def build_ends_at(self, build: Build) -> float:
        """The monotonic time [s] past which ``build`` counts as hung."""
        return build.started_s + self.build_limit_s(build)


def expected_wait_ms(
    workers: int,
    running_jobs: Iterable[_Job],
    builds: Iterable[Build],
    waiting_budgets_ms: Sequence[float],
    idle: int,
    now_s: float,
) -> float:
    """Queue wait [ms] a job submitted now can expect.

    ``workers`` processes in all, ``idle`` of them neither planning nor building;
    ``waiting_budgets_ms``: the budgets of the jobs queued ahead of it. Every
    job ahead is assumed to use its budget (running: what is left of it), the
    upper bound the planner keeps, and every build its estimate (what is left
    of it: a building worker takes no job), shared out over the workers.
    """
    left = [max(0.0, j.budget_ms - 1000.0 * (now_s - j.started)) for j in running_jobs]
    left += [1000.0 * b.left_s(now_s) for b in builds]
    ahead = sum(waiting_budgets_ms)
    if idle > 0 and ahead == 0:
        return 0.0
    return (sum(left) + ahead) / workers
