"""Daemon configuration: ``configs/default.yaml`` + a user file + ``--set`` overrides.

:func:`load_config` merges three layers (shipped defaults, the optional user
YAML file, then ``--set dotted.key=value`` overrides, each value read as a YAML
scalar or flow list) and validates the result into frozen dataclasses. Unknown
keys and wrong types raise :class:`~tjd.errors.ConfigError` naming the dotted
key, the value and the rule.

``zenoh.config_file`` semantics: when set, that Zenoh JSON5 file is the base
configuration and tjd applies ``mode``, ``listen``, ``connect`` and
``multicast_scouting`` on top of it only for the keys given explicitly in the
user file or by ``--set`` (:attr:`ZenohConfig.explicit`). Without a file, all
four are always applied (so multicast scouting is off unless asked for).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml

from ..core.task import TaskDefaults, Weights, stream_capacity_error
from ..core.taskfile import yaml_error_text
from ..errors import ConfigError
from ..resources import ShippedFileError, config_path
from .values import (
    _bool,
    _endpoints,
    _float,
    _int,
    _opt_int,
    _opt_str,
    _position,
    _realtime,
    _str,
    _type_name,
)

# The public names are those tjd/config/__init__.py re-exports.

_ROBOT_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
LOG_LEVELS = ("debug", "info", "warning", "error", "critical")

#: Dotted keys (or key prefixes) that SIGHUP can change while running.
LIVE_KEYS = (
    "planner.method",
    "planner.budget_ms",
    "planner.max_budget_ms",
    "planner.weights",
    "planner.min_interval",
    "planner.max_joints",
    "planner.max_waypoints",
    "planner.max_payload_bytes",
    "log.level",
    "recording.setpoint_every",
    "planner.max_wait_ms",
    "planner.free_knots",
    "planner.max_knots",
    "planner.build_timeout_s",
)
#: Everything else needs a restart (logged on SIGHUP, old value kept).
RESTART_KEYS = ("robot", "zenoh", "planner.workers", "stream", "recording")


def default_config_path() -> Path:
    """The shipped default.yaml (inside the wheel, else ``../configs/`` of a source checkout)."""
    try:
        return config_path("default.yaml")
    except ShippedFileError as exc:
        raise ConfigError("", str(exc)) from exc


# --------------------------------------------------------------------------- #
# dataclasses


@dataclass(frozen=True)
class ZenohConfig:
    """Zenoh session settings. ``explicit`` holds the zenoh keys the user set."""

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    config_file: str | None = None
    runtime: str = "zenoh"
    explicit: frozenset[str] = field(default=frozenset(), compare=False)

    def to_zenoh(self) -> Any:
        """Build a ``zenoh.Config`` (imports zenoh lazily: the core has no zenoh dependency)."""
        import zenoh

        if self.config_file is not None:
            try:
                conf = zenoh.Config.from_file(self.config_file)
            except Exception as exc:  # zenoh raises its own ZError
                raise ConfigError(
                    "zenoh.config_file", f"cannot load {self.config_file!r}: {exc}"
                ) from exc
            apply = self.explicit
        else:
            conf = zenoh.Config()
            apply = frozenset({"mode", "listen", "connect", "multicast_scouting"})
        if "mode" in apply:
            conf.insert_json5("mode", json.dumps(self.mode))
        if "listen" in apply:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if "connect" in apply:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if "multicast_scouting" in apply:
            conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return conf


#: The defaults a daemon config shares with the planning core: each one is
#: written once, in :class:`~tjd.core.task.TaskDefaults`.
_TASK_DEFAULTS = TaskDefaults()
#: A daemon's default ``planner.max_budget_ms`` [ms]: tighter than the planning
#: core's :data:`~tjd.core.task.MAX_BUDGET_MS`, because a daemon answers while a
#: robot waits (and ``planner.max_wait_ms`` must cover it).
DAEMON_MAX_BUDGET_MS = 2000.0


@dataclass(frozen=True)
class PlannerConfig:
    """Planner defaults; ``budget_ms`` / ``max_budget_ms`` in [ms], ``min_interval`` in [s]."""

    method: str = _TASK_DEFAULTS.method
    budget_ms: float = _TASK_DEFAULTS.budget_ms
    max_budget_ms: float = DAEMON_MAX_BUDGET_MS
    weights: Weights = field(default_factory=Weights)
    min_interval: float = _TASK_DEFAULTS.min_interval
    max_joints: int = _TASK_DEFAULTS.max_joints
    max_waypoints: int = _TASK_DEFAULTS.max_waypoints
    max_payload_bytes: int = _TASK_DEFAULTS.max_payload_bytes
    workers: int = 1
    max_wait_ms: float = 5000.0
    free_knots: int = _TASK_DEFAULTS.free_knots
    max_knots: int = _TASK_DEFAULTS.max_knots
    #: A worker building solvers between jobs longer than this [s] (or 10 times its
    #: estimate, if longer) is killed and replaced (tjd.daemon.pool_timing). Most
    #: estimates are 0.1-0.4 s, where the factor alone would shoot a build slowed by a
    #: burst of load or a cold page cache; a hung build costs one worker this long,
    #: which admission counts.
    build_timeout_s: float = 30.0


@dataclass(frozen=True)
class StreamConfig:
    """Setpoint stream; ``rate_hz`` in [Hz], ``handover_s`` in [s]."""

    rate_hz: float = 500.0
    idle: str = "hold"
    start_tolerance: float = 1e-6
    queue_max: int = 16
    initial_position: tuple[float, ...] | None = None
    handover_s: float = 0.05
    max_late_fraction: float = 0.01
    realtime: str = "auto"
    realtime_priority: int = 40
    publisher: str = "auto"
    cpu_latency_us: int | None = None

    @property
    def period_ns(self) -> int:
        """The sample period in [ns] (rounded; stamps are exact multiples of it)."""
        return round(1e9 / self.rate_hz)


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = True
    dir: str = "./recordings"
    flush_seconds: float = 1.0
    rotate_bytes: int = 67108864
    rotate_seconds: float = 3600.0
    max_total_bytes: int = 1073741824
    setpoint_every: int = 1
    queue_max: int = 100000


@dataclass(frozen=True)
class LogConfig:
    level: str = "info"


@dataclass(frozen=True)
class Config:
    """The validated daemon configuration."""

    robot: str = "arm"
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    stream: StreamConfig = field(default_factory=StreamConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    log: LogConfig = field(default_factory=LogConfig)

    @property
    def prefix(self) -> str:
        """The key-expression prefix ``tjd/<robot>``."""
        return f"tjd/{self.robot}"

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists, no tuples), the same shape as default.yaml."""
        return _to_plain(self)

    def task_defaults(self) -> TaskDefaults:
        """The planner section as :class:`~tjd.core.task.TaskDefaults`."""
        p = self.planner
        return TaskDefaults(
            method=p.method,
            budget_ms=p.budget_ms,
            max_budget_ms=p.max_budget_ms,
            weight_time=p.weights.time,
            weight_jerk=p.weights.jerk,
            min_interval=p.min_interval,
            mode="queue",
            max_joints=p.max_joints,
            max_waypoints=p.max_waypoints,
            rate_hz=self.stream.rate_hz,
            free_knots=p.free_knots,
            max_knots=p.max_knots,
            max_payload_bytes=p.max_payload_bytes,
        )

    def with_live(self, new: Config) -> Config:
        """This config with the live-reloadable parts (:data:`LIVE_KEYS`) taken from ``new``."""
        planner = dataclasses.replace(new.planner, workers=self.planner.workers)
        recording = dataclasses.replace(self.recording, setpoint_every=new.recording.setpoint_every)
        return dataclasses.replace(self, planner=planner, log=new.log, recording=recording)

    def restart_changes(self, other: Config) -> list[str]:
        """Dotted keys that differ between ``self`` and ``other`` and need a restart."""
        a, b = _flatten(self.to_dict()), _flatten(other.to_dict())
        out = []
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key) and not any(
                key == k or key.startswith(k + ".") for k in LIVE_KEYS
            ):
                out.append(key)
        return out


def _to_plain(value: Any) -> Any:
    if is_dataclass(value):
        return {
            f.name: _to_plain(getattr(value, f.name)) for f in fields(value) if f.name != "explicit"
        }
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    return value


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


_SCHEMA: dict[str, Any] = {
    "robot": _str(pattern=_ROBOT_RE),
    "zenoh": {
        "mode": _str(("peer", "client", "router")),
        "listen": _endpoints,
        "connect": _endpoints,
        "multicast_scouting": _bool,
        "config_file": _opt_str,
        "runtime": _str(("shared", "zenoh")),
    },
    "planner": {
        "method": _str(("sqp", "ga")),
        "budget_ms": _float(0.0, lo_open=True),
        "max_budget_ms": _float(0.0, lo_open=True),
        "weights": {"time": _float(0.0, lo_open=True), "jerk": _float(0.0)},
        "min_interval": _float(0.0, lo_open=True),
        "max_joints": _int(1),
        "max_waypoints": _int(2),
        "max_payload_bytes": _int(1024),
        "workers": _int(1, 64),
        "max_wait_ms": _float(0.0, lo_open=True),
        "free_knots": _int(0),
        "max_knots": _int(4),
        "build_timeout_s": _float(0.0, lo_open=True),
    },
    "stream": {
        "rate_hz": _float(1.0, 2000.0),
        "idle": _str(("hold", "silent")),
        "start_tolerance": _float(0.0),
        "queue_max": _int(1),
        "initial_position": _position,
        "handover_s": _float(0.0, 10.0, lo_open=True),
        "max_late_fraction": _float(0.0, 1.0, lo_open=True),
        "realtime": _realtime,
        "realtime_priority": _int(1, 99),
        "publisher": _str(("auto", "process", "thread")),
        "cpu_latency_us": _opt_int(0, 1_000_000),
    },
    "recording": {
        "enabled": _bool,
        "dir": _str(),
        "flush_seconds": _float(0.0, lo_open=True),
        "rotate_bytes": _int(1),
        "rotate_seconds": _float(0.0, lo_open=True),
        "max_total_bytes": _int(1),
        "setpoint_every": _int(0),
        "queue_max": _int(1),
    },
    "log": {"level": _str(LOG_LEVELS)},
}


def _check_keys(data: Any, schema: Mapping[str, Any], prefix: str) -> None:
    """Reject unknown keys and non-mappings where a section is expected."""
    if not isinstance(data, Mapping):
        raise ConfigError(
            prefix.rstrip(".") or "", f"must be a mapping, got {_type_name(data)} {data!r}"
        )
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if not isinstance(key, str) or key not in schema:
            allowed = ", ".join(sorted(schema))
            raise ConfigError(dotted, f"unknown key (allowed here: {allowed})")
        if isinstance(schema[key], dict):
            _check_keys(value, schema[key], dotted + ".")


def _merge(base: dict[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = copy.deepcopy(value)
    return base


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``dotted.key=value``; the value is read as YAML (scalar or flow list)."""
    if "=" not in text:
        raise ConfigError(text, "an override must look like dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(text, "an override needs a key before '='")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(key, f"value {raw!r} is not valid YAML: {yaml_error_text(exc)}") from None
    return key, value


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node: Any = _SCHEMA
    target = data
    for i, part in enumerate(parts):
        dotted = ".".join(parts[: i + 1])
        if not isinstance(node, dict) or part not in node:
            allowed = ", ".join(sorted(node)) if isinstance(node, dict) else "none (not a section)"
            raise ConfigError(dotted, f"unknown key (allowed here: {allowed})")
        node = node[part]
        if i < len(parts) - 1:
            target = target.setdefault(part, {})
    if isinstance(node, dict) and not isinstance(value, Mapping):
        raise ConfigError(key, f"is a section; set one of its keys ({', '.join(sorted(node))})")
    target[parts[-1]] = value


def _read_yaml(path: Path, what: str) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("", f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(
            "", f"{what} {str(path)!r} is not valid YAML: {yaml_error_text(exc)}"
        ) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("", f"{what} {str(path)!r} must hold a mapping, got {_type_name(data)}")
    return data


#: The dataclass of each nested section of _SCHEMA.
_NESTED_SECTIONS: dict[tuple[str, str], type] = {("planner", "weights"): Weights}


def _build(data: Mapping[str, Any], explicit_zenoh: frozenset[str]) -> Config:
    def section(name: str, cls: type) -> Any:
        raw = data.get(name, {})
        kwargs = {}
        for key, check in _SCHEMA[name].items():
            if key not in raw:
                continue
            if isinstance(check, dict):  # a nested section: its own dataclass
                sub = raw[key]
                kwargs[key] = _NESTED_SECTIONS[name, key](
                    **{k: c(sub[k], f"{name}.{key}.{k}") for k, c in check.items() if k in sub}
                )
            else:
                kwargs[key] = check(raw[key], f"{name}.{key}")
        return cls(**kwargs)

    robot = _SCHEMA["robot"](data.get("robot", "arm"), "robot")
    zenoh = section("zenoh", ZenohConfig)
    zenoh = ZenohConfig(
        **{**{f.name: getattr(zenoh, f.name) for f in fields(zenoh)}, "explicit": explicit_zenoh}
    )
    planner = section("planner", PlannerConfig)
    if planner.budget_ms > planner.max_budget_ms:
        raise ConfigError(
            "planner.budget_ms",
            f"{planner.budget_ms!r} exceeds planner.max_budget_ms {planner.max_budget_ms!r}",
        )
    if planner.max_wait_ms < planner.max_budget_ms:
        raise ConfigError(
            "planner.max_wait_ms",
            f"{planner.max_wait_ms!r} is less than planner.max_budget_ms "
            f"{planner.max_budget_ms!r}: a task with the largest budget would always be busy",
        )
    stream = section("stream", StreamConfig)
    if (why := stream_capacity_error(planner.max_joints, stream.rate_hz)) is not None:
        raise ConfigError(
            "planner.max_joints", f"{why}: lower planner.max_joints or stream.rate_hz"
        )
    if stream.initial_position is not None and len(stream.initial_position) > planner.max_joints:
        raise ConfigError(
            "stream.initial_position",
            f"has {len(stream.initial_position)} entries, "
            f"more than planner.max_joints {planner.max_joints}",
        )
    return Config(
        robot=robot,
        zenoh=zenoh,
        planner=planner,
        stream=stream,
        recording=section("recording", RecordingConfig),
        log=section("log", LogConfig),
    )


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load and validate the configuration.

    ``path``: a user YAML file merged over the shipped default.yaml (None: defaults only).
    ``overrides``: ``dotted.key=value`` strings applied last, in order.
    Raises :class:`ConfigError` naming the dotted key for unknown keys, wrong types
    and out-of-range values.
    """
    data = _read_yaml(default_config_path(), "default config")
    _check_keys(data, _SCHEMA, "")
    explicit: set[str] = set()
    if path is not None:
        user = _read_yaml(Path(path), "config file")
        _check_keys(user, _SCHEMA, "")
        explicit.update(k for k in (user.get("zenoh") or {}))
        _merge(data, user)
    for text in overrides:
        key, value = parse_override(text)
        _set_dotted(data, key, value)
        if key.startswith("zenoh."):
            explicit.add(key.split(".", 1)[1])
    _check_keys(data, _SCHEMA, "")
    return _build(data, frozenset(explicit))
