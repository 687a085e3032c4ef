"""Execution state machine: which trajectory owns which setpoint sample.

Pure logic on the sample grid of a :class:`~tjd.daemon.schedule.Ticker`
(sample ``k`` stamped ``origin_ns + k * period_ns``); no threads of its own,
no Zenoh. The service calls :meth:`Executor.sample` from the setpoint loop
and :meth:`enqueue` / :meth:`replace` from the planning side, all under the
executor's lock.

Timeline rules (docs/contracts.md, Execution):

- a :class:`Segment` owns samples ``start_k .. last_k`` (inclusive) with
  ``last_k = start_k + ceil(duration / period)``: its last sample has
  ``t >= duration`` and so carries the exact end state;
- ``queue`` appends: the next segment starts at ``last_k + 1`` of the
  previous one (or at the next sample when idle); its first waypoint must
  equal the position where the robot will be (``start_tolerance``), else
  ``start_mismatch``;
- ``replace`` cuts the timeline at a hand-over sample ``k_h`` in the future:
  the segment owning ``k_h`` ends at ``k_h - 1``, later ones are dropped, and
  the new segment starts at ``k_h`` from the commanded state there;
- while idle the last position is held with zero velocity and acceleration
  (``idle="hold"``) or nothing is produced (``"silent"``). Before any task
  the joint names are unknown, so nothing is produced either.
"""

from __future__ import annotations

import threading
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..core.trajectory import Trajectory
from ..errors import ErrorCode, InputError

__all__ = [
    "Commanded",
    "Executor",
    "HandOver",
    "SampleValue",
    "ScalarEvaluator",
    "Segment",
    "start_mismatch",
]


class ScalarEvaluator:
    """``Trajectory.evaluate(t)`` for one scalar ``t``, in plain Python floats.

    Bit-identical to :meth:`tjd.core.trajectory.Trajectory.evaluate` (same
    operations in the same order, IEEE doubles) but ~10x cheaper per call than
    NumPy's small-array overhead, which matters at 1 kHz. Returns three lists
    of N floats: position, velocity, acceleration.
    """

    __slots__ = ("_a", "_end", "_j", "_last", "_p", "_t", "_v")

    def __init__(self, trajectory: Trajectory) -> None:
        self._t = trajectory.knot_times.tolist()
        self._p = trajectory.positions.tolist()
        self._v = trajectory.velocities.tolist()
        self._a = trajectory.accelerations.tolist()
        self._j = trajectory.jerks.tolist()
        self._last = len(self._t) - 2
        self._end = (self._p[-1], self._v[-1], self._a[-1])

    def __call__(self, t: float) -> tuple[list[float], list[float], list[float]]:
        times = self._t
        end = times[-1]
        if t > end:
            # Past the end the motion is over: the end state exactly.
            return list(self._end[0]), list(self._end[1]), list(self._end[2])
        tc = 0.0 if t < 0.0 else t
        i = bisect_right(times, tc) - 1
        i = 0 if i < 0 else (self._last if i > self._last else i)
        tau = tc - times[i]
        pos = [
            p0 + tau * (v0 + tau * (a0 / 2.0 + tau * j0 / 6.0))
            for p0, v0, a0, j0 in zip(self._p[i], self._v[i], self._a[i], self._j[i], strict=False)
        ]
        vel = [
            v0 + tau * (a0 + tau * j0 / 2.0)
            for v0, a0, j0 in zip(self._v[i], self._a[i], self._j[i], strict=False)
        ]
        acc = [a0 + tau * j0 for a0, j0 in zip(self._a[i], self._j[i], strict=False)]
        return pos, vel, acc


@dataclass(frozen=True)
class Segment:
    """One trajectory placed on the sample grid (indices inclusive)."""

    task_id: str
    joints: tuple[str, ...]
    trajectory: Trajectory
    start_k: int
    last_k: int
    start_stamp_ns: int
    end_position: np.ndarray  # shape (N,)
    evaluate: ScalarEvaluator = field(compare=False, repr=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.evaluate is None:
            object.__setattr__(self, "evaluate", ScalarEvaluator(self.trajectory))

    def owns(self, k: int) -> bool:
        return self.start_k <= k <= self.last_k


@dataclass(frozen=True)
class SampleValue:
    """What the streamer publishes for one sample; ``t`` in [s] or None while idle.

    ``position``, ``velocity``, ``acceleration``: lists of N floats (ready for JSON).
    """

    k: int
    stamp_ns: int
    task_id: str | None
    t: float | None
    joints: tuple[str, ...]
    position: list[float]
    velocity: list[float]
    acceleration: list[float]


class Commanded(NamedTuple):
    """The joints and states (shapes (N,)) the timeline commands at one sample (None: none)."""

    joints: tuple[str, ...] | None
    position: np.ndarray | None
    velocity: np.ndarray | None
    acceleration: np.ndarray | None


@dataclass(frozen=True)
class HandOver:
    """The commanded state at a future hand-over sample ``k`` (stamp in [ns]), shapes (N,)."""

    k: int
    stamp_ns: int
    joints: tuple[str, ...] | None
    position: np.ndarray | None
    velocity: np.ndarray | None
    acceleration: np.ndarray | None
    version: int


class Executor:
    """The trajectory timeline of one daemon.

    ``period_ns`` and ``origin_ns`` define the sample grid; ``initial_position``
    (shape (N,) or None) is where the robot is before the first task.
    """

    def __init__(
        self,
        period_ns: int,
        origin_ns: int,
        *,
        idle: str = "hold",
        start_tolerance: float = 1e-6,
        initial_position: Sequence[float] | None = None,
    ) -> None:
        if idle not in ("hold", "silent"):
            raise InputError(
                ErrorCode.INVALID_VALUE, f"idle must be 'hold' or 'silent', got {idle!r}"
            )
        self.period_ns = int(period_ns)
        self.origin_ns = int(origin_ns)
        self.idle = idle
        self.start_tolerance = float(start_tolerance)
        self.held_position: np.ndarray | None = (
            None if initial_position is None else np.asarray(initial_position, dtype=float).copy()
        )
        self.held_joints: tuple[str, ...] | None = None
        self.segments: list[Segment] = []
        self.next_k = 0  # the first sample index not yet produced
        self.completed = 0
        self.version = 0  # bumps on every timeline change made by enqueue/replace
        # How far ahead of its deadline the streamer takes a sample [ns] (a dedicated
        # publisher puts it on time): a replace must be committed that much earlier.
        self.lead_ns = 0
        self._hold: tuple[np.ndarray, list[float], list[float]] | None = None  # cached hold sample
        self.lock = threading.RLock()

    # ------------------------------------------------------------------ grid

    def stamp(self, k: int) -> int:
        """Realtime stamp of sample ``k`` in [ns]."""
        return self.origin_ns + k * self.period_ns

    def index_at_or_after(self, stamp_ns: int) -> int:
        """First sample index with stamp >= ``stamp_ns`` and not yet produced."""
        k = -(-(int(stamp_ns) - self.origin_ns) // self.period_ns)
        return max(int(k), self.next_k)

    def _last_k(self, start_k: int, trajectory: Trajectory) -> int:
        duration_ns = trajectory.duration * 1e9
        return start_k + int(np.ceil(duration_ns / self.period_ns - 1e-9))

    # ----------------------------------------------------------------- state

    @property
    def active(self) -> Segment | None:
        """The segment owning the next sample, if any."""
        with self.lock:
            seg = self.segments[0] if self.segments else None
            return seg if seg is not None and seg.start_k <= self.next_k else None

    @property
    def queued_count(self) -> int:
        """Segments placed on the timeline that have not started yet."""
        with self.lock:
            return sum(1 for s in self.segments if s.start_k > self.next_k)

    def expected_start(self) -> tuple[tuple[str, ...] | None, np.ndarray | None]:
        """Joints and position (shape (N,)) where a queued task must start (None: anywhere)."""
        with self.lock:
            if self.segments:
                last = self.segments[-1]
                return last.joints, last.end_position
            return self.held_joints, self.held_position

    def check_start(self, joints: Sequence[str], first_waypoint: np.ndarray) -> InputError | None:
        """``start_mismatch`` error for a queue-mode task that does not start where the robot will
        be."""
        exp_joints, exp_pos = self.expected_start()
        return start_mismatch(
            exp_joints,
            exp_pos,
            tuple(joints),
            np.asarray(first_waypoint, dtype=float),
            self.start_tolerance,
        )

    def commanded_at(self, k: int) -> Commanded:
        """What the timeline commands at sample ``k``."""
        with self.lock:
            for seg in self.segments:
                if seg.owns(k):
                    t = (self.stamp(k) - seg.start_stamp_ns) / 1e9
                    p, v, a = seg.evaluate(t)
                    return Commanded(seg.joints, np.array(p), np.array(v), np.array(a))
            joints, pos = self.expected_start()
            if pos is None:
                return Commanded(joints, None, None, None)
            return Commanded(joints, pos.copy(), np.zeros_like(pos), np.zeros_like(pos))

    def hand_over(self, stamp_ns: int) -> HandOver:
        """The commanded state at the first sample at or after ``stamp_ns`` (replace mode)."""
        with self.lock:
            k = self.index_at_or_after(stamp_ns)
            return HandOver(k, self.stamp(k), *self.commanded_at(k), self.version)

    # ------------------------------------------------------------- mutation

    def enqueue(
        self,
        task_id: str,
        joints: Sequence[str],
        trajectory: Trajectory,
        *,
        first_waypoint: np.ndarray | None = None,
    ) -> Segment:
        """Append a trajectory (queue mode). Raises InputError ``start_mismatch``.

        Starts right after the last segment, or at the next sample when idle.
        """
        joints = tuple(joints)
        with self.lock:
            first = (
                trajectory.positions[0]
                if first_waypoint is None
                else np.asarray(first_waypoint, dtype=float)
            )
            err = self.check_start(joints, first)
            if err is not None:
                raise err
            start_k = self.segments[-1].last_k + 1 if self.segments else self.next_k
            start_k = max(start_k, self.next_k)
            seg = self._segment(task_id, joints, trajectory, start_k)
            self.segments.append(seg)
            if self.held_joints is None:
                self.held_joints = joints
            self.version += 1
            return seg

    def replace(
        self,
        task_id: str,
        joints: Sequence[str],
        trajectory: Trajectory,
        at_k: int,
        *,
        version: int | None = None,
    ) -> tuple[Segment, list[str]]:
        """Switch to ``trajectory`` at sample ``at_k`` (replace mode).

        Raises InputError ``busy`` when ``at_k`` is no longer in the future or
        the timeline changed since ``version`` was read; returns the new
        segment and the ids of queued tasks that were dropped.
        """
        joints = tuple(joints)
        with self.lock:
            if at_k < self.next_k:
                late_ms = (self.next_k - at_k) * self.period_ns / 1e6
                raise InputError(
                    ErrorCode.BUSY,
                    f"re-plan ready {late_ms:.1f} ms after the hand-over sample {at_k}; the "
                    "current motion continues",
                    "",
                )
            if version is not None and version != self.version:
                raise InputError(
                    ErrorCode.BUSY,
                    "the timeline changed while re-planning; the current motion continues",
                    "",
                )
            if self.held_joints is not None and joints != self.held_joints:
                raise InputError(
                    ErrorCode.START_MISMATCH,
                    f"joints {list(joints)} differ from the executing joints "
                    f"{list(self.held_joints)}",
                    "/joints",
                )
            kept: list[Segment] = []
            dropped: list[str] = []
            for seg in self.segments:
                if seg.last_k < at_k:
                    kept.append(seg)
                elif seg.start_k < at_k:
                    # Cut the owner of the hand-over sample just before it.
                    kept.append(
                        Segment(
                            seg.task_id,
                            seg.joints,
                            seg.trajectory,
                            seg.start_k,
                            at_k - 1,
                            seg.start_stamp_ns,
                            seg.end_position,
                            seg.evaluate,
                        )
                    )
                else:
                    dropped.append(seg.task_id)
            new = self._segment(task_id, joints, trajectory, at_k)
            kept.append(new)
            self.segments = kept
            if self.held_joints is None:
                self.held_joints = joints
            self.version += 1
            return new, dropped

    def _segment(
        self, task_id: str, joints: tuple[str, ...], trajectory: Trajectory, start_k: int
    ) -> Segment:
        end_position = trajectory.evaluate(trajectory.duration)[0].copy()
        return Segment(
            task_id,
            joints,
            trajectory,
            start_k,
            self._last_k(start_k, trajectory),
            self.stamp(start_k),
            end_position,
        )

    # --------------------------------------------------------------- stream

    def sample(self, k: int) -> SampleValue | None:
        """Produce sample ``k`` (call with increasing k) and advance the timeline.

        Returns None when nothing is to be published (silent idle, or no
        position known yet).
        """
        with self.lock:
            self.next_k = k + 1
            # Retire segments that ended before k (their last sample has been produced).
            while self.segments and self.segments[0].last_k < k:
                self._retire(self.segments.pop(0))
            seg = self.segments[0] if self.segments and self.segments[0].owns(k) else None
            stamp = self.stamp(k)
            if seg is not None:
                t = (stamp - seg.start_stamp_ns) / 1e9
                p, v, a = seg.evaluate(t)
                if k == seg.last_k:
                    self._retire(self.segments.pop(0))
                return SampleValue(k, stamp, seg.task_id, t, seg.joints, p, v, a)
            if self.idle == "silent" or self.held_position is None or self.held_joints is None:
                return None
            if self.held_position.shape[0] != len(self.held_joints):
                return None
            hold = self._hold
            if hold is None or hold[0] is not self.held_position:
                n = self.held_position.shape[0]
                hold = self._hold = (self.held_position, self.held_position.tolist(), [0.0] * n)
            return SampleValue(
                k, stamp, None, None, self.held_joints, list(hold[1]), list(hold[2]), list(hold[2])
            )

    def _retire(self, seg: Segment) -> None:
        # The hold position is where the segment's last sample was: the exact
        # end state when it ran to the end (t >= duration clamps).
        t = (self.stamp(seg.last_k) - seg.start_stamp_ns) / 1e9
        self.held_position = np.array(seg.evaluate(t)[0])
        self.held_joints = seg.joints
        if (seg.last_k - seg.start_k) * self.period_ns >= seg.trajectory.duration * 1e9 - 1e-3:
            self.completed += 1

    @property
    def state(self) -> str:
        """``moving`` while a segment owns the next sample, else ``idle``."""
        with self.lock:
            if self.segments and self.segments[0].start_k <= self.next_k:
                return "moving"
            return "idle"

    @property
    def active_task(self) -> str | None:
        with self.lock:
            if self.segments and self.segments[0].start_k <= self.next_k:
                return self.segments[0].task_id
            return None

    def snapshot(self) -> dict[str, object]:
        """State for Status messages (the queue's length: TaskPipeline.counts, which
        counts the tasks still being planned with it)."""
        with self.lock:
            active = self.active_task
            return {
                "state": "moving" if active is not None else "idle",
                "active_task": active,
                "tasks_completed": self.completed,
            }


def start_mismatch(
    exp_joints: tuple[str, ...] | None,
    exp_pos: np.ndarray | None,
    joints: tuple[str, ...],
    first: np.ndarray,
    tolerance: float,
) -> InputError | None:
    """``start_mismatch`` when a task with ``joints`` whose first waypoint is ``first``
    (shape (N,)) does not start where the robot will be: ``exp_joints`` at
    ``exp_pos`` (either None: not known yet, anything goes), within ``tolerance``."""
    if exp_joints is not None and joints != exp_joints:
        return InputError(
            ErrorCode.START_MISMATCH,
            f"joints {list(joints)} differ from the executing joints {list(exp_joints)}",
            "/joints",
        )
    if exp_pos is None:
        return None
    if exp_pos.shape[0] != first.shape[0]:
        return InputError(
            ErrorCode.START_MISMATCH,
            f"first waypoint has {first.shape[0]} joints, the robot has {exp_pos.shape[0]}",
            "/waypoints/0",
        )
    err = np.abs(first - exp_pos)
    j = int(np.argmax(err))
    if err[j] > tolerance:
        return InputError(
            ErrorCode.START_MISMATCH,
            f"first waypoint {first.tolist()} is not where the robot will be {exp_pos.tolist()} "
            f"(joint {j} off by {err[j]:.6g} > start_tolerance {tolerance:g})",
            "/waypoints/0",
        )
    return None
