"""Task model: what a client asks the planner for, validated once at the boundary.

A task is M >= 2 waypoints for N >= 1 joints plus per-joint limits
(docs/contracts.md). :meth:`Task.from_dict` turns a decoded JSON/YAML mapping into a
:class:`Task` or raises :class:`~tjd.errors.InputError` naming the field by
JSON pointer, the value and the rule. Everything downstream trusts a Task.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = [
    "MAX_BUDGET_MS",
    "MAX_ID_LENGTH",
    "METHODS",
    "MODES",
    "BoundaryState",
    "Limits",
    "Task",
    "TaskDefaults",
    "Weights",
]

METHODS = ("sqp", "ga")
MODES = ("queue", "replace")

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
_JOINT_NAME_RE = re.compile(r"[A-Za-z0-9_.:/-]{1,%d}" % MAX_JOINT_NAME_LENGTH)
#: What the setpoint stream carries: joints x stream.rate_hz [joint samples/s]
#: (32 joints at 500 Hz, 16 at 1 kHz). One source of truth for task and config checks.
MAX_JOINT_SAMPLES_PER_S = 16_000


def stream_capacity_error(n_joints: int, rate_hz: float) -> str | None:
    """Why ``n_joints`` at ``rate_hz`` [Hz] are more than the setpoint stream carries; None if they fit."""
    product = n_joints * rate_hz
    if product <= MAX_JOINT_SAMPLES_PER_S:
        return None
    return (
        f"{n_joints} joints x stream.rate_hz {rate_hz:g} = {product:g} joint samples/s exceed the "
        f"{MAX_JOINT_SAMPLES_PER_S} the setpoint stream carries (at most {int(MAX_JOINT_SAMPLES_PER_S // rate_hz)} joints at this rate)"
    )


#: Largest budget a task may ask for [ms] when no daemon config sets one (``tjd.plan``,
#: ``tjd plan``, replay of a recording without its config). A daemon's is
#: ``planner.max_budget_ms`` (:data:`tjd.config.loader.DAEMON_MAX_BUDGET_MS` by default).
MAX_BUDGET_MS = 10_000.0


@dataclass(frozen=True)
class TaskDefaults:
    """Defaults and size caps applied while reading a task (from the config)."""

    method: str = "sqp"
    budget_ms: float = 250.0
    max_budget_ms: float = MAX_BUDGET_MS
    weight_time: float = 1.0
    weight_jerk: float = 0.02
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
class Weights:
    """Objective weights: ``time * duration + jerk * sum_j max|jerk_j|``."""

    time: float = 1.0
    jerk: float = 0.02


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
        return not (np.any(self.velocity) or np.any(self.acceleration))

    def to_dict(self) -> dict[str, list[float]]:
        return {"velocity": self.velocity.tolist(), "acceleration": self.acceleration.tolist()}


@dataclass(frozen=True)
class Task:
    """A validated planning task.

    ``waypoints`` has shape (M, N): M waypoints of N joints. ``start`` and
    ``end`` are the boundary velocity/acceleration (zero by default).
    ``min_interval`` in [s] bounds every knot interval from below;
    ``budget_ms`` in [ms] is the planner's wall-clock budget.
    """

    id: str
    joints: tuple[str, ...]
    waypoints: np.ndarray
    limits: Limits
    weights: Weights = field(default_factory=Weights)
    min_interval: float = 0.01
    method: str = "sqp"
    budget_ms: float = 250.0
    mode: str = "queue"
    start: BoundaryState | None = None
    end: BoundaryState | None = None
    seed: int | None = None
    free_knots: int = 0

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
            "method": self.method,
            "budget_ms": self.budget_ms,
            "mode": self.mode,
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


# --------------------------------------------------------------------------- #
# validation helpers


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, Mapping):
        return "object"
    return type(value).__name__


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _pointer_token(key: str) -> str:
    return key.replace("~", "~0").replace("/", "~1")


def _object(value: Any, path: str, allowed: set[str], required: tuple[str, ...] = ()) -> Mapping:
    if not isinstance(value, Mapping):
        raise InputError("invalid_task", f"must be an object, got {_type_name(value)}", path)
    for key in value:
        if not isinstance(key, str):
            raise InputError("invalid_task", f"keys must be strings, got {_short(key)}", path)
        if key not in allowed:
            raise InputError(
                "invalid_task",
                f"unknown field {key!r} (allowed: {', '.join(sorted(allowed))})",
                f"{path}/{_pointer_token(key)}",
            )
    for key in required:
        if key not in value:
            raise InputError("invalid_task", f"missing required field {key!r}", path)
    return value


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(
            "invalid_task", f"must be a number, got {_type_name(value)} {_short(value)}", path
        )
    try:
        number = float(value)
    except OverflowError:  # an integer literal beyond any float
        raise InputError(
            "invalid_value", f"must be finite, got an integer of {len(str(value))} digits", path
        ) from None
    if not math.isfinite(number):
        raise InputError("invalid_value", f"must be finite, got {value!r}", path)
    return number


def _non_negative_integer(value: Any, path: str) -> int:
    """An integer >= 0 as JSON Schema reads "integer": any number with a zero fractional
    part, so ``0.0`` from a client that writes every number as a float is the integer 0."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(
            "invalid_task", f"must be a non-negative integer, got {_short(value)}", path
        )
    return value


def _positive(value: Any, path: str) -> float:
    number = _number(value, path)
    if number <= 0.0:
        raise InputError("invalid_value", f"must be > 0, got {number!r}", path)
    return number


def _vector(value: Any, path: str, n: int, positive: bool = False) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise InputError(
            "invalid_task", f"must be an array of {n} numbers, got {_type_name(value)}", path
        )
    if len(value) != n:
        raise InputError(
            "invalid_task", f"must have {n} entries (one per joint), got {len(value)}", path
        )
    check = _positive if positive else _number
    return np.array([check(x, f"{path}/{i}") for i, x in enumerate(value)], dtype=float)


def _read_joints(joints: Any, defaults: TaskDefaults) -> list[str]:
    """The ``joints`` array: its size against the caps, each name's form, no duplicates."""
    if not isinstance(joints, (list, tuple)):
        raise InputError(
            "invalid_task", f"must be an array of joint names, got {_type_name(joints)}", "/joints"
        )
    if len(joints) < 1:
        raise InputError("invalid_task", "must name at least 1 joint", "/joints")
    if len(joints) > defaults.max_joints:
        raise InputError(
            "too_large",
            f"{len(joints)} joints exceed the limit of {defaults.max_joints}",
            "/joints",
        )
    if defaults.rate_hz is not None and (
        why := stream_capacity_error(len(joints), defaults.rate_hz)
    ):
        raise InputError("too_large", why, "/joints")
    seen: dict[str, int] = {}
    for i, name in enumerate(joints):
        if not isinstance(name, str) or not name:
            raise InputError(
                "invalid_task", f"must be a non-empty string, got {_short(name)}", f"/joints/{i}"
            )
        if not _JOINT_NAME_RE.fullmatch(name):
            raise InputError(
                "invalid_value",
                f"joint name {_short(name)} ({len(name)} characters) must be 1 to "
                f"{MAX_JOINT_NAME_LENGTH} characters of {JOINT_NAME_CHARS}",
                f"/joints/{i}",
            )
        if name in seen:
            raise InputError(
                "invalid_value",
                f"duplicate joint name {name!r} (also at index {seen[name]})",
                f"/joints/{i}",
            )
        seen[name] = i
    return list(joints)


def _read_task(data: Any, defaults: TaskDefaults) -> Task:
    obj = _object(data, "", _TASK_KEYS, ("id", "joints", "waypoints", "limits"))

    task_id = obj["id"]
    if not isinstance(task_id, str):
        raise InputError("invalid_task", f"must be a string, got {_type_name(task_id)}", "/id")
    if not 1 <= len(task_id) <= MAX_ID_LENGTH:
        raise InputError(
            "invalid_task", f"must be 1 to {MAX_ID_LENGTH} characters, got {len(task_id)}", "/id"
        )

    joints = _read_joints(obj["joints"], defaults)
    n = len(joints)

    rows = obj["waypoints"]
    if not isinstance(rows, (list, tuple)):
        raise InputError(
            "invalid_task", f"must be an array of waypoints, got {_type_name(rows)}", "/waypoints"
        )
    if len(rows) > defaults.max_waypoints:
        raise InputError(
            "too_large",
            f"{len(rows)} waypoints exceed the limit of {defaults.max_waypoints}",
            "/waypoints",
        )
    if len(rows) < 2:
        raise InputError(
            "invalid_task", f"needs at least 2 waypoints, got {len(rows)}", "/waypoints"
        )
    waypoints = np.stack([_vector(row, f"/waypoints/{i}", n) for i, row in enumerate(rows)])

    lim = _object(obj["limits"], "/limits", _LIMIT_KEYS, ("velocity", "acceleration"))
    velocity = _vector(lim["velocity"], "/limits/velocity", n, positive=True)
    acceleration = _vector(lim["acceleration"], "/limits/acceleration", n, positive=True)
    jerk = _vector(lim["jerk"], "/limits/jerk", n, positive=True) if "jerk" in lim else None
    pos_min = (
        _vector(lim["position_min"], "/limits/position_min", n) if "position_min" in lim else None
    )
    pos_max = (
        _vector(lim["position_max"], "/limits/position_max", n) if "position_max" in lim else None
    )
    if pos_min is not None and pos_max is not None:
        for j in range(n):
            if not pos_min[j] < pos_max[j]:
                raise InputError(
                    "invalid_value",
                    f"joint {joints[j]!r}: position_max {float(pos_max[j])!r} must be > position_min {float(pos_min[j])!r}",
                    f"/limits/position_max/{j}",
                )
    for i in range(waypoints.shape[0]):
        for j in range(n):
            q = float(waypoints[i, j])
            if pos_min is not None and q < pos_min[j]:
                raise InputError(
                    "invalid_value",
                    f"joint {joints[j]!r}: waypoint {q!r} is below position_min {float(pos_min[j])!r}",
                    f"/waypoints/{i}/{j}",
                )
            if pos_max is not None and q > pos_max[j]:
                raise InputError(
                    "invalid_value",
                    f"joint {joints[j]!r}: waypoint {q!r} is above position_max {float(pos_max[j])!r}",
                    f"/waypoints/{i}/{j}",
                )
    limits = Limits(velocity, acceleration, jerk, pos_min, pos_max)

    weights = Weights(defaults.weight_time, defaults.weight_jerk)
    if "weights" in obj:
        w = _object(obj["weights"], "/weights", _WEIGHT_KEYS)
        w_time = _number(w["time"], "/weights/time") if "time" in w else weights.time
        w_jerk = _number(w["jerk"], "/weights/jerk") if "jerk" in w else weights.jerk
        for name, value in (("time", w_time), ("jerk", w_jerk)):
            if value < 0.0:
                raise InputError(
                    "invalid_value", f"must be >= 0, got {value!r}", f"/weights/{name}"
                )
        weights = Weights(w_time, w_jerk)
    if weights.time == 0.0 and weights.jerk == 0.0:
        raise InputError("invalid_value", "weights time and jerk must not both be 0", "/weights")
    if weights.time == 0.0:
        # Without a time weight the optimum is an infinitely slow motion.
        raise InputError(
            "invalid_value",
            "must be > 0 (with no time weight the optimum is infinitely slow)",
            "/weights/time",
        )

    min_interval = (
        _positive(obj["min_interval"], "/min_interval")
        if "min_interval" in obj
        else defaults.min_interval
    )

    method = obj.get("method", defaults.method)
    if method not in METHODS:
        raise InputError(
            "invalid_task", f"must be one of {', '.join(METHODS)}, got {_short(method)}", "/method"
        )

    budget_ms = (
        _positive(obj["budget_ms"], "/budget_ms") if "budget_ms" in obj else defaults.budget_ms
    )
    if budget_ms > defaults.max_budget_ms:
        raise InputError(
            "invalid_value",
            f"{budget_ms!r} exceeds the maximum budget of {defaults.max_budget_ms!r} ms",
            "/budget_ms",
        )

    mode = obj.get("mode", defaults.mode)
    if mode not in MODES:
        raise InputError(
            "invalid_task", f"must be one of {', '.join(MODES)}, got {_short(mode)}", "/mode"
        )

    states: dict[str, BoundaryState | None] = {"start": None, "end": None}
    for name in states:
        if name in obj:
            st = _object(obj[name], f"/{name}", _STATE_KEYS)
            vel = (
                _vector(st["velocity"], f"/{name}/velocity", n) if "velocity" in st else np.zeros(n)
            )
            acc = (
                _vector(st["acceleration"], f"/{name}/acceleration", n)
                if "acceleration" in st
                else np.zeros(n)
            )
            states[name] = BoundaryState(vel, acc)

    seed = _non_negative_integer(obj["seed"], "/seed") if "seed" in obj else None

    free_knots = _read_free_knots(obj, defaults, waypoints.shape[0], method, limits)

    return Task(
        id=task_id,
        joints=tuple(joints),
        waypoints=waypoints,
        limits=limits,
        weights=weights,
        min_interval=min_interval,
        method=method,
        budget_ms=budget_ms,
        mode=mode,
        start=states["start"],
        end=states["end"],
        seed=seed,
        free_knots=free_knots,
    )


def _read_free_knots(
    obj: Mapping, defaults: TaskDefaults, n_waypoints: int, method: str, limits: Limits
) -> int:
    """``free_knots`` (integer >= 0, default from the config) within the knot cap, for sqp without position limits."""
    value = obj.get("free_knots", defaults.free_knots)
    if isinstance(value, float) and value.is_integer():
        value = int(value)  # JSON Schema's integer: a number with no fractional part
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(
            "invalid_task", f"must be a non-negative integer, got {_short(value)}", "/free_knots"
        )
    knots = n_waypoints + 2 + value * (n_waypoints - 1)
    if knots > defaults.max_knots:
        raise InputError(
            "too_large",
            f"{n_waypoints} waypoints with {value} free knots per gap make {knots} knots, over the limit of {defaults.max_knots}",
            "/free_knots",
        )
    if value and method != "sqp":
        raise InputError(
            "invalid_value",
            f"free knots are planned by method sqp only, not {method!r}",
            "/free_knots",
        )
    if value and (limits.position_min is not None or limits.position_max is not None):
        raise InputError(
            "invalid_value", "free knots cannot be combined with position limits yet", "/free_knots"
        )
    return value
