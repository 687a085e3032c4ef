"""Task model: what a client asks the planner for, validated once at the boundary.

A task is M >= 2 waypoints for N >= 1 joints plus per-joint limits
(docs/contracts.md). :meth:`Task.from_dict` turns a decoded JSON/YAML mapping into a
:class:`Task` or raises :class:`~tjd.errors.InputError` naming the field by
JSON pointer, the value and the rule. Everything downstream trusts a Task.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, TypeVar

import numpy as np

from ..errors import ErrorCode, InputError
from .parsing import (
    json_type_name,
    read_non_negative_integer,
    read_number,
    read_object,
    read_positive,
    read_vector,
    short_repr,
)

__all__ = [
    "MAX_BUDGET_MS",
    "MAX_ID_LENGTH",
    "METHODS",
    "MODES",
    "BoundaryState",
    "Limits",
    "Method",
    "Mode",
    "Task",
    "TaskDefaults",
    "Weights",
    "read_task_id",
]


class Method(str, Enum):
    """The optimiser a task asks for (a ``str`` enum: compares equal to its wire value)."""

    SQP = "sqp"  # the structured NLP (CasADi), or the reduced formulation with position limits
    GA = "ga"  # the paper's genetic algorithm

    def __str__(self) -> str:
        return self.value


class Mode(str, Enum):
    """How an executed task follows the motion in progress."""

    QUEUE = "queue"  # after everything queued, from where that ends
    REPLACE = "replace"  # from the commanded state at the hand-over, dropping what is queued

    def __str__(self) -> str:
        return self.value


_E = TypeVar("_E", Method, Mode)
METHODS = tuple(m.value for m in Method)
MODES = tuple(m.value for m in Mode)

_TASK_KEYS = {
    "id",
    "joints",
    "waypoints",
    "limits",
    "weights",
    "min_interval",
    "method",
    "budget_ms",
    "mode",
    "start",
    "end",
    "seed",
    "free_knots",
}
_LIMIT_KEYS = {"velocity", "acceleration", "jerk", "position_min", "position_max"}
_WEIGHT_KEYS = {"time", "jerk"}
_STATE_KEYS = {"velocity", "acceleration"}
MAX_ID_LENGTH = 256
#: Joint names: every setpoint repeats them, so they are short and plain.
MAX_JOINT_NAME_LENGTH = 64
JOINT_NAME_CHARS = "A-Z a-z 0-9 _ - . / :"
_JOINT_NAME_RE = re.compile(rf"[A-Za-z0-9_.:/-]{{1,{MAX_JOINT_NAME_LENGTH}}}")
#: What the setpoint stream carries: joints x stream.rate_hz [joint samples/s]
#: (32 joints at 500 Hz, 16 at 1 kHz). One source of truth for task and config checks.
MAX_JOINT_SAMPLES_PER_S = 16_000


def stream_capacity_error(n_joints: int, rate_hz: float) -> str | None:
    """Why ``n_joints`` at ``rate_hz`` [Hz] are more than the setpoint stream carries;
    None if they fit."""
    product = n_joints * rate_hz
    if product <= MAX_JOINT_SAMPLES_PER_S:
        return None
    return (
        f"{n_joints} joints x stream.rate_hz {rate_hz:g} = {product:g} joint samples/s exceed the "
        f"{MAX_JOINT_SAMPLES_PER_S} the setpoint stream carries "
        f"(at most {int(MAX_JOINT_SAMPLES_PER_S // rate_hz)} joints at this rate)"
    )


#: Largest budget a task may ask for [ms] when no daemon config sets one (``tjd.plan``,
#: ``tjd plan``, replay of a recording without its config). A daemon's is
#: ``planner.max_budget_ms`` (:data:`tjd.config.loader.DAEMON_MAX_BUDGET_MS` by default).
MAX_BUDGET_MS = 10_000.0


@dataclass(frozen=True)
class Weights:
    """Objective weights: ``time * duration + jerk * sum_j max|jerk_j|``."""

    time: float = 1.0
    jerk: float = 0.02


@dataclass(frozen=True)
class TaskDefaults:
    """Defaults and size caps applied while reading a task (from the config)."""

    method: str = "sqp"
    budget_ms: float = 250.0
    max_budget_ms: float = MAX_BUDGET_MS
    weight_time: float = Weights.time
    weight_jerk: float = Weights.jerk
    min_interval: float = 0.01
    mode: str = "queue"
    max_joints: int = 32
    max_waypoints: int = 1000
    max_payload_bytes: int = 1 << 20
    rate_hz: float | None = None  # the stream's rate [Hz]; None: planning only, no stream check
    free_knots: int = 0  # free knots per waypoint gap (0: the paper's model)
    max_knots: int = 4000  # cap on all knots, waypoints + 2 virtual + free


@dataclass(frozen=True)
class Limits:
    """Per-joint kinematic limits, each shape (N,), in the task's units.

    ``velocity`` [u/s], ``acceleration`` [u/s^2] are required and positive;
    ``jerk`` [u/s^3] and the position bounds [u] are optional (None).
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray | None = None
    position_min: np.ndarray | None = None
    position_max: np.ndarray | None = None

    def to_dict(self) -> dict[str, list[float]]:
        out: dict[str, list[float]] = {
            "velocity": self.velocity.tolist(),
            "acceleration": self.acceleration.tolist(),
        }
        for name in ("jerk", "position_min", "position_max"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value.tolist()
        return out


@dataclass(frozen=True)
class BoundaryState:
    """Velocity and acceleration at the start or end, each shape (N,)."""

    velocity: np.ndarray
    acceleration: np.ndarray

    @staticmethod
    def zero(n_joints: int) -> BoundaryState:
        return BoundaryState(np.zeros(n_joints), np.zeros(n_joints))

    @property
    def is_zero(self) -> bool:
        # (the arrays' own any(): np.any costs twice as much on these tiny arrays)
        return not (np.asarray(self.velocity).any() or np.asarray(self.acceleration).any())

    def to_dict(self) -> dict[str, list[float]]:
        return {"velocity": self.velocity.tolist(), "acceleration": self.acceleration.tolist()}


@dataclass(frozen=True)
class Task:
    """A validated planning task.

    ``waypoints`` has shape (M, N): M waypoints of N joints. ``start`` and
    ``end`` are the boundary velocity/acceleration (zero by default).
    ``min_interval`` in [s] bounds every knot interval from below (with free
    knots each piece of a split interval by its share:
    :meth:`tjd.core.knots.KnotLayout.min_intervals`);
    ``budget_ms`` in [ms] is the planner's wall-clock budget.
    """

    id: str
    joints: tuple[str, ...]
    waypoints: np.ndarray
    limits: Limits
    weights: Weights = field(default_factory=Weights)
    min_interval: float = 0.01
    method: Method = Method.SQP
    budget_ms: float = 250.0
    mode: Mode = Mode.QUEUE
    start: BoundaryState | None = None
    end: BoundaryState | None = None
    seed: int | None = None
    free_knots: int = 0

    def __post_init__(self) -> None:
        # one vocabulary: whoever builds a Task may pass the wire strings
        object.__setattr__(self, "method", Method(self.method))
        object.__setattr__(self, "mode", Mode(self.mode))

    @property
    def n_joints(self) -> int:
        return self.waypoints.shape[1]

    @property
    def n_waypoints(self) -> int:
        return self.waypoints.shape[0]

    @property
    def start_state(self) -> BoundaryState:
        return self.start if self.start is not None else BoundaryState.zero(self.n_joints)

    @property
    def end_state(self) -> BoundaryState:
        return self.end if self.end is not None else BoundaryState.zero(self.n_joints)

    @property
    def rests_at_ends(self) -> bool:
        """True when both boundary states are zero (the scaling law holds)."""
        return self.start_state.is_zero and self.end_state.is_zero

    def with_changes(self, **changes: Any) -> Task:
        """A copy with some fields replaced (not re-validated: callers pass valid values)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The task as a complete wire message (defaults filled in)."""
        out: dict[str, Any] = {
            "id": self.id,
            "joints": list(self.joints),
            "waypoints": self.waypoints.tolist(),
            "limits": self.limits.to_dict(),
            "weights": {"time": self.weights.time, "jerk": self.weights.jerk},
            "min_interval": self.min_interval,
            "method": self.method.value,
            "budget_ms": self.budget_ms,
            "mode": self.mode.value,
        }
        if self.start is not None:
            out["start"] = self.start.to_dict()
        if self.end is not None:
            out["end"] = self.end.to_dict()
        if self.seed is not None:
            out["seed"] = self.seed
        if self.free_knots:
            out["free_knots"] = self.free_knots
        return out

    @classmethod
    def from_dict(cls, data: Any, defaults: TaskDefaults | None = None) -> Task:
        """Validate a decoded message and build a Task.

        Raises :class:`InputError` with code ``invalid_task`` (shape, type,
        unknown or missing field: what the JSON Schema says), ``invalid_value``
        (non-finite numbers, non-positive limits, duplicate joints, waypoints
        outside the position limits, ...) or ``too_large`` (size caps).
        """
        return _read_task(data, defaults or TaskDefaults())


_INVALID_TASK, _INVALID_VALUE, _TOO_LARGE = (
    ErrorCode.INVALID_TASK,
    ErrorCode.INVALID_VALUE,
    ErrorCode.TOO_LARGE,
)


def _read_task(data: Any, defaults: TaskDefaults) -> Task:
    obj = read_object(data, "", _TASK_KEYS, ("id", "joints", "waypoints", "limits"))
    task_id = read_task_id(obj["id"], "/id")
    joints = _read_joints(obj["joints"], defaults)
    waypoints = _read_waypoints(obj["waypoints"], len(joints), defaults)
    limits = _read_limits(obj["limits"], joints, waypoints)
    method = _read_choice(obj, "method", Method, defaults.method)
    return Task(
        id=task_id,
        joints=tuple(joints),
        waypoints=waypoints,
        limits=limits,
        weights=_read_weights(obj, defaults),
        min_interval=(
            read_positive(obj["min_interval"], "/min_interval")
            if "min_interval" in obj
            else defaults.min_interval
        ),
        method=method,
        budget_ms=_read_budget(obj, defaults),
        mode=_read_choice(obj, "mode", Mode, defaults.mode),
        start=_read_state(obj, "start", len(joints)),
        end=_read_state(obj, "end", len(joints)),
        seed=read_non_negative_integer(obj["seed"], "/seed") if "seed" in obj else None,
        free_knots=_read_free_knots(obj, defaults, waypoints.shape[0], method),
    )


def read_task_id(value: Any, path: str) -> str:
    """A task id: a string of 1 to :data:`MAX_ID_LENGTH` characters."""
    if not isinstance(value, str):
        raise InputError(_INVALID_TASK, f"must be a string, got {json_type_name(value)}", path)
    if not 1 <= len(value) <= MAX_ID_LENGTH:
        raise InputError(
            _INVALID_TASK, f"must be 1 to {MAX_ID_LENGTH} characters, got {len(value)}", path
        )
    return value


def _read_joints(joints: Any, defaults: TaskDefaults) -> list[str]:
    """The ``joints`` array: its size against the caps, each name's form, no duplicates."""
    if not isinstance(joints, (list, tuple)):
        why = f"must be an array of joint names, got {json_type_name(joints)}"
        raise InputError(_INVALID_TASK, why, "/joints")
    if len(joints) < 1:
        raise InputError(_INVALID_TASK, "must name at least 1 joint", "/joints")
    if len(joints) > defaults.max_joints:
        why = f"{len(joints)} joints exceed the limit of {defaults.max_joints}"
        raise InputError(_TOO_LARGE, why, "/joints")
    if defaults.rate_hz is not None and (
        why := stream_capacity_error(len(joints), defaults.rate_hz)
    ):
        raise InputError(_TOO_LARGE, why, "/joints")
    seen: dict[str, int] = {}
    for i, name in enumerate(joints):
        if not isinstance(name, str) or not name:
            why = f"must be a non-empty string, got {short_repr(name)}"
            raise InputError(_INVALID_TASK, why, f"/joints/{i}")
        if not _JOINT_NAME_RE.fullmatch(name):
            raise InputError(
                _INVALID_VALUE,
                f"joint name {short_repr(name)} ({len(name)} characters) must be 1 to "
                f"{MAX_JOINT_NAME_LENGTH} characters of {JOINT_NAME_CHARS}",
                f"/joints/{i}",
            )
        if name in seen:
            why = f"duplicate joint name {name!r} (also at index {seen[name]})"
            raise InputError(_INVALID_VALUE, why, f"/joints/{i}")
        seen[name] = i
    return list(joints)


def _read_waypoints(rows: Any, n: int, defaults: TaskDefaults) -> np.ndarray:
    """``waypoints``: 2 to ``max_waypoints`` arrays of ``n`` numbers, shape (M, N)."""
    if not isinstance(rows, (list, tuple)):
        why = f"must be an array of waypoints, got {json_type_name(rows)}"
        raise InputError(_INVALID_TASK, why, "/waypoints")
    if len(rows) > defaults.max_waypoints:
        why = f"{len(rows)} waypoints exceed the limit of {defaults.max_waypoints}"
        raise InputError(_TOO_LARGE, why, "/waypoints")
    if len(rows) < 2:
        raise InputError(
            _INVALID_TASK, f"needs at least 2 waypoints, got {len(rows)}", "/waypoints"
        )
    return np.stack([read_vector(row, f"/waypoints/{i}", n) for i, row in enumerate(rows)])


def _read_limits(value: Any, joints: list[str], waypoints: np.ndarray) -> Limits:
    """``limits``: positive velocity, acceleration (and jerk); position bounds that hold
    every waypoint."""
    n = len(joints)
    lim = read_object(value, "/limits", _LIMIT_KEYS, ("velocity", "acceleration"))

    def vector(name: str, positive: bool) -> np.ndarray | None:
        return read_vector(lim[name], f"/limits/{name}", n, positive) if name in lim else None

    velocity, acceleration = vector("velocity", True), vector("acceleration", True)
    jerk = vector("jerk", True)
    pos_min, pos_max = vector("position_min", False), vector("position_max", False)
    if pos_min is not None and pos_max is not None:
        for j in np.flatnonzero(~(pos_min < pos_max))[:1]:
            raise InputError(
                _INVALID_VALUE,
                f"joint {joints[j]!r}: position_max {float(pos_max[j])!r} "
                f"must be > position_min {float(pos_min[j])!r}",
                f"/limits/position_max/{j}",
            )
    for bound, name, side, outside in (
        (pos_min, "position_min", "below", np.less),
        (pos_max, "position_max", "above", np.greater),
    ):
        if bound is None:
            continue
        for i, j in np.argwhere(outside(waypoints, bound))[:1]:
            q = float(waypoints[i, j])
            raise InputError(
                _INVALID_VALUE,
                f"joint {joints[j]!r}: waypoint {q!r} is {side} {name} {float(bound[j])!r}",
                f"/waypoints/{i}/{j}",
            )
    assert velocity is not None and acceleration is not None  # required keys
    return Limits(velocity, acceleration, jerk, pos_min, pos_max)


def _read_weights(obj: Mapping, defaults: TaskDefaults) -> Weights:
    weights = Weights(defaults.weight_time, defaults.weight_jerk)
    if "weights" in obj:
        w = read_object(obj["weights"], "/weights", _WEIGHT_KEYS)
        w_time = read_number(w["time"], "/weights/time") if "time" in w else weights.time
        w_jerk = read_number(w["jerk"], "/weights/jerk") if "jerk" in w else weights.jerk
        for name, value in (("time", w_time), ("jerk", w_jerk)):
            if value < 0.0:
                raise InputError(_INVALID_VALUE, f"must be >= 0, got {value!r}", f"/weights/{name}")
        weights = Weights(w_time, w_jerk)
    if weights.time == 0.0 and weights.jerk == 0.0:
        raise InputError(_INVALID_VALUE, "weights time and jerk must not both be 0", "/weights")
    if weights.time == 0.0:
        # Without a time weight the optimum is an infinitely slow motion.
        raise InputError(
            _INVALID_VALUE,
            "must be > 0 (with no time weight the optimum is infinitely slow)",
            "/weights/time",
        )
    return weights


def _read_choice(obj: Mapping, key: str, choices: type[_E], default: str) -> _E:
    """``method`` or ``mode``: one of the enum's values."""
    value = obj.get(key, default)
    try:
        return choices(value)
    except ValueError:
        allowed = ", ".join(c.value for c in choices)
        why = f"must be one of {allowed}, got {short_repr(value)}"
        raise InputError(_INVALID_TASK, why, f"/{key}") from None


def _read_budget(obj: Mapping, defaults: TaskDefaults) -> float:
    if "budget_ms" not in obj:
        return defaults.budget_ms
    budget_ms = read_positive(obj["budget_ms"], "/budget_ms")
    if budget_ms > defaults.max_budget_ms:
        why = f"{budget_ms!r} exceeds the maximum budget of {defaults.max_budget_ms!r} ms"
        raise InputError(_INVALID_VALUE, why, "/budget_ms")
    return budget_ms


def _read_state(obj: Mapping, name: str, n: int) -> BoundaryState | None:
    """``start`` / ``end``: velocity and acceleration, zero where not given; None if absent."""
    if name not in obj:
        return None
    st = read_object(obj[name], f"/{name}", _STATE_KEYS)
    vel, acc = (
        read_vector(st[key], f"/{name}/{key}", n) if key in st else np.zeros(n)
        for key in ("velocity", "acceleration")
    )
    return BoundaryState(vel, acc)


def _read_free_knots(obj: Mapping, defaults: TaskDefaults, n_waypoints: int, method: Method) -> int:
    """``free_knots`` (integer >= 0, default from the config) within the knot cap, for sqp."""
    value = read_non_negative_integer(obj.get("free_knots", defaults.free_knots), "/free_knots")
    knots = n_waypoints + 2 + value * (n_waypoints - 1)
    if knots > defaults.max_knots:
        raise InputError(
            _TOO_LARGE,
            f"{n_waypoints} waypoints with {value} free knots per gap make {knots} knots, "
            f"over the limit of {defaults.max_knots}",
            "/free_knots",
        )
    if value and method is not Method.SQP:
        why = f"free knots are planned by method sqp only, not {method.value!r}"
        raise InputError(_INVALID_VALUE, why, "/free_knots")
    return value
