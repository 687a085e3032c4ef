"""The daemon's configuration: YAML file, ``--set`` overrides, one validation."""

from .loader import (
    LIVE_KEYS,
    RESTART_KEYS,
    Config,
    LogConfig,
    PlannerConfig,
    RecordingConfig,
    StreamConfig,
    ZenohConfig,
    default_config_path,
    load_config,
    parse_override,
)

__all__ = [
    "LIVE_KEYS",
    "RESTART_KEYS",
    "Config",
    "LogConfig",
    "PlannerConfig",
    "RecordingConfig",
    "StreamConfig",
    "ZenohConfig",
    "default_config_path",
    "load_config",
    "parse_override",
]
