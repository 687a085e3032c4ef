"""tools/soak.py's independent setpoint checker: it uses none of tjd's trajectory code.

For every setpoint, in publication order, it checks:

- ``seq`` contiguous, ``stamp_ns`` exactly one period apart, ``t`` advancing
  by one period within a task and 0 at its first sample;
- reported velocity / acceleration within the task's limits, position within
  its position limits; hold samples (``task_id`` null) at rest;
- finite differences of the positions: first / second / third differences
  divided by dt, dt^2, dt^3 within the velocity / acceleration / jerk limits
  of the tasks in the window (a k-th difference of a piecewise-cubic is a
  weighted average of the k-th derivative, so the bound is exact up to
  rounding);
- reported values consistent with the positions: |dq/dt - mean(v)| <= J dt^2/12
  (trapezoid rule, J the jerk bound) and |dv/dt - mean(a)| <= J dt/2;
- at each task boundary position, velocity and acceleration continuous
  (|dq| <= V dt, |dv| <= A dt, |da| <= J dt), the first sample at the task's
  first waypoint and its last sample at its last waypoint.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["LIMIT_RTOL", "MAX_EXAMPLES", "SetpointChecker", "TaskLimits"]

#: Relative slack on limits: rounding only (as tjd.core.verify).
LIMIT_RTOL = 1e-9
EPS = np.finfo(float).eps
MAX_EXAMPLES = 20  # violation examples kept for the summary
MAX_MISSING_RANGES = 10_000  # missing seq ranges kept


@dataclass(frozen=True)
class TaskLimits:
    """Limits and end points of one task, each shape (N,), in the task's units."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray | None
    position_min: np.ndarray | None
    position_max: np.ndarray | None
    first: np.ndarray
    last: np.ndarray

    @staticmethod
    def of(task: dict[str, Any]) -> TaskLimits:
        lim = task["limits"]

        def arr(key: str) -> np.ndarray | None:
            return None if lim.get(key) is None else np.asarray(lim[key], dtype=float)

        wp = np.asarray(task["waypoints"], dtype=float)
        return TaskLimits(
            arr("velocity"),
            arr("acceleration"),
            arr("jerk"),
            arr("position_min"),  # type: ignore[arg-type]
            arr("position_max"),
            wp[0],
            wp[-1],
        )


@dataclass
class _Sample:
    seq: int
    stamp_ns: int
    task_id: str | None
    t: float | None
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


@dataclass
class SetpointChecker:
    """Feed setpoints in order (:meth:`feed`); violations are counted by kind.

    ``period_ns``: the setpoint period [ns]. Tasks must be registered with
    :meth:`add_task` before their first setpoint arrives.
    """

    period_ns: int
    #: False for streams with replace-mode tasks: their first waypoint is replaced by
    #: the hand-over state and the task they cut short never reaches its last one.
    check_endpoints: bool = True
    tasks: dict[str, TaskLimits] = field(default_factory=dict)
    violations: Counter = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)
    samples: int = 0
    moving_samples: int = 0
    boundaries: int = 0
    seq_gaps: int = 0
    #: The seqs a gap skipped, as inclusive ranges (first, last); at most MAX_MISSING_RANGES.
    missing: list[tuple[int, int]] = field(default_factory=list)
    tasks_seen: set = field(default_factory=set)
    peak_ratio: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(
            ("velocity", "acceleration", "fd_velocity", "fd_acceleration", "fd_jerk"), 0.0
        )
    )
    _win: list[_Sample] = field(default_factory=list)

    @property
    def dt(self) -> float:
        return self.period_ns / 1e9

    def add_task(self, task: dict[str, Any]) -> None:
        """Register a task (its id, limits, waypoints) before it executes."""
        self.tasks[task["id"]] = TaskLimits.of(task)

    def _fail(self, kind: str, sp: _Sample, detail: str) -> None:
        self.violations[kind] += 1
        if len(self.examples) < MAX_EXAMPLES:
            self.examples.append(f"{kind} at seq {sp.seq} (task {sp.task_id!r}): {detail}")

    def _bound(self, window: Sequence[_Sample], name: str) -> np.ndarray | None:
        """Largest limit ``name`` of the tasks in ``window`` (holds contribute 0); None if a task
        has none."""
        out: np.ndarray | None = None
        for s in window:
            if s.task_id is None:
                lim = np.zeros_like(s.q)
            else:
                tl = self.tasks.get(s.task_id)
                if tl is None:
                    return None
                lim = getattr(tl, name)
                if lim is None:
                    return None
            out = lim if out is None else np.maximum(out, lim)
        return out

    def _ratio(self, key: str, value: np.ndarray, bound: np.ndarray) -> None:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(bound > 0, np.abs(value) / bound, 0.0)
        self.peak_ratio[key] = max(self.peak_ratio[key], float(np.max(r)))

    def feed(self, msg: dict[str, Any]) -> None:
        """Check one setpoint message (in publication order)."""
        sp = _Sample(
            int(msg["seq"]),
            int(msg["stamp_ns"]),
            msg["task_id"],
            msg["t"],
            np.asarray(msg["position"], dtype=float),
            np.asarray(msg["velocity"], dtype=float),
            np.asarray(msg["acceleration"], dtype=float),
        )
        self.samples += 1
        dt = self.dt
        prev = self._win[-1] if self._win else None
        if prev is not None:
            if sp.seq != prev.seq + 1:
                self.seq_gaps += 1
                self._fail("seq_gap", sp, f"previous seq {prev.seq}")
                if sp.seq > prev.seq + 1 and len(self.missing) < MAX_MISSING_RANGES:
                    self.missing.append((prev.seq + 1, sp.seq - 1))
                self._win = []  # differences across a gap mean nothing
                prev = None
            elif sp.stamp_ns - prev.stamp_ns != self.period_ns:
                self._fail("stamp_period", sp, f"stamp step {sp.stamp_ns - prev.stamp_ns} ns")
        self._check_sample(sp)
        if prev is not None and prev.task_id != sp.task_id:
            self._check_boundary(prev, sp)
        if (
            prev is not None
            and sp.task_id is not None
            and prev.task_id == sp.task_id
            and prev.t is not None
            and sp.t is not None
            and abs(sp.t - prev.t - dt) > 1e-9
        ):
            self._fail("t_step", sp, f"t {prev.t} -> {sp.t}")
        self._win.append(sp)
        if len(self._win) > 4:
            self._win.pop(0)
        self._check_differences()

    def _check_sample(self, sp: _Sample) -> None:
        if sp.task_id is None:
            if np.any(sp.v != 0.0) or np.any(sp.a != 0.0):
                self._fail("hold_not_at_rest", sp, f"v {sp.v.tolist()} a {sp.a.tolist()}")
            return
        tl = self.tasks.get(sp.task_id)
        if tl is None:
            self._fail("unknown_task", sp, "setpoint of a task never sent")
            return
        self.moving_samples += 1
        self.tasks_seen.add(sp.task_id)
        for name, value in (("velocity", sp.v), ("acceleration", sp.a)):
            lim = getattr(tl, name)
            self._ratio(name, value, lim)
            if np.any(np.abs(value) > lim * (1 + LIMIT_RTOL)):
                self._fail(f"reported_{name}", sp, f"{value.tolist()} vs limit {lim.tolist()}")
        tol = 1e-9 * (1 + np.abs(sp.q))
        if tl.position_min is not None and np.any(sp.q < tl.position_min - tol):
            self._fail("position_min", sp, f"{sp.q.tolist()} vs {tl.position_min.tolist()}")
        if tl.position_max is not None and np.any(sp.q > tl.position_max + tol):
            self._fail("position_max", sp, f"{sp.q.tolist()} vs {tl.position_max.tolist()}")

    def _check_boundary(self, prev: _Sample, sp: _Sample) -> None:
        self.boundaries += 1
        if not self.check_endpoints:
            return
        atol = 1e-9 * (1 + np.abs(sp.q))
        if prev.task_id is not None:
            tl = self.tasks.get(prev.task_id)
            if tl is not None and np.any(np.abs(prev.q - tl.last) > atol):
                self._fail(
                    "end_not_last_waypoint", prev, f"{prev.q.tolist()} vs {tl.last.tolist()}"
                )
        if sp.task_id is not None:
            tl = self.tasks.get(sp.task_id)
            if tl is not None and np.any(np.abs(sp.q - tl.first) > atol):
                self._fail(
                    "start_not_first_waypoint", sp, f"{sp.q.tolist()} vs {tl.first.tolist()}"
                )
            if sp.t is None or sp.t < 0 or sp.t > self.dt:
                self._fail("start_t", sp, f"t {sp.t}")

    def _check_differences(self) -> None:
        w = self._win
        dt = self.dt
        q = np.array([s.q for s in w])
        scale = 1.0 + float(np.max(np.abs(q)))
        err_q = 64 * EPS * scale  # rounding in the daemon's evaluation and in JSON
        last = w[-1]
        if len(w) >= 2:
            pair = w[-2:]
            fd_v = (pair[1].q - pair[0].q) / dt
            vb = self._bound(pair, "velocity")
            if vb is not None:
                self._ratio("fd_velocity", fd_v, vb)
                if np.any(np.abs(fd_v) > vb * (1 + LIMIT_RTOL) + 2 * err_q / dt):
                    self._fail("fd_velocity", last, f"dq/dt {fd_v.tolist()} vs {vb.tolist()}")
            jb = self._bound(pair, "jerk")
            ab = self._bound(pair, "acceleration")
            # Continuity of the reported values (at task boundaries above all).
            for name, dx, bound in (
                ("jump_velocity", pair[1].v - pair[0].v, ab),
                ("jump_acceleration", pair[1].a - pair[0].a, jb),
            ):
                if bound is not None and np.any(
                    np.abs(dx) > bound * dt * (1 + 1e-6) + 1e-9 * (1 + bound * dt)
                ):
                    self._fail(name, last, f"step {dx.tolist()} > {(bound * dt).tolist()}")
            if jb is not None:
                mean_v = (pair[0].v + pair[1].v) / 2
                tol = jb * dt * dt / 12 * (1 + 1e-6) + 2 * err_q / dt + 1e-9 * (1 + np.abs(mean_v))
                if np.any(np.abs(fd_v - mean_v) > tol):
                    self._fail(
                        "velocity_vs_positions",
                        last,
                        f"dq/dt {fd_v.tolist()} vs mean v {mean_v.tolist()}",
                    )
                fd_a = (pair[1].v - pair[0].v) / dt
                mean_a = (pair[0].a + pair[1].a) / 2
                tol = jb * dt / 2 * (1 + 1e-6) + 1e-9 * (
                    1 + np.abs(mean_a) + (ab if ab is not None else 0) * dt
                )
                if np.any(np.abs(fd_a - mean_a) > tol):
                    self._fail(
                        "acceleration_vs_velocities",
                        last,
                        f"dv/dt {fd_a.tolist()} vs mean a {mean_a.tolist()}",
                    )
        if len(w) >= 3:
            tri = w[-3:]
            d2 = (tri[2].q - 2 * tri[1].q + tri[0].q) / dt**2
            ab = self._bound(tri, "acceleration")
            if ab is not None:
                self._ratio("fd_acceleration", d2, ab)
                if np.any(np.abs(d2) > ab * (1 + LIMIT_RTOL) + 4 * err_q / dt**2):
                    self._fail("fd_acceleration", last, f"d2q/dt2 {d2.tolist()} vs {ab.tolist()}")
        if len(w) >= 4:
            d3 = (w[3].q - 3 * w[2].q + 3 * w[1].q - w[0].q) / dt**3
            jb = self._bound(w, "jerk")
            if jb is not None:
                self._ratio("fd_jerk", d3, jb)
                if np.any(np.abs(d3) > jb * (1 + LIMIT_RTOL) + 8 * err_q / dt**3):
                    self._fail("fd_jerk", last, f"d3q/dt3 {d3.tolist()} vs {jb.tolist()}")

    @property
    def ok(self) -> bool:
        return not self.violations
