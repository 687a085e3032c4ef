"""Config loading: defaults, user file, --set overrides, validation naming the key."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tjd.config import Config, default_config_path, load_config, parse_override
from tjd.core.task import TaskDefaults
from tjd.errors import ConfigError


def write(tmp_path: Path, data: object, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def test_defaults_match_the_shipped_file_and_the_issue() -> None:
    cfg = load_config()
    assert default_config_path().name == "default.yaml"
    assert cfg.robot == "arm" and cfg.prefix == "tjd/arm"
    assert cfg.zenoh.mode == "peer"
    assert cfg.zenoh.listen == ("tcp/127.0.0.1:7447",)
    assert (
        cfg.zenoh.connect == ()
        and cfg.zenoh.multicast_scouting is False
        and cfg.zenoh.config_file is None
    )
    p = cfg.planner
    assert (p.method, p.budget_ms, p.max_budget_ms, p.weights.time, p.weights.jerk) == (
        "sqp",
        250.0,
        2000.0,
        1.0,
        0.02,
    )
    assert (p.min_interval, p.max_joints, p.max_waypoints, p.max_payload_bytes, p.workers) == (
        0.01,
        32,
        1000,
        1048576,
        1,
    )
    s = cfg.stream
    assert (
        s.rate_hz,
        s.idle,
        s.start_tolerance,
        s.queue_max,
        s.initial_position,
        s.handover_s,
    ) == (500.0, "hold", 1e-6, 16, None, 0.05)
    assert s.period_ns == 2_000_000
    r = cfg.recording
    assert (
        r.enabled,
        r.dir,
        r.flush_seconds,
        r.rotate_bytes,
        r.rotate_seconds,
        r.max_total_bytes,
        r.setpoint_every,
    ) == (True, "./recordings", 1.0, 67108864, 3600.0, 1073741824, 1)
    assert cfg.log.level == "info"
    # The dict form is the default.yaml shape, JSON-ready.
    assert json.loads(json.dumps(cfg.to_dict()))["stream"]["rate_hz"] == 500.0
    assert Config().to_dict() == cfg.to_dict()


def test_task_defaults_come_from_the_planner_section() -> None:
    cfg = load_config(
        None, ["planner.budget_ms=50", "planner.weights.jerk=0.5", "planner.max_joints=6"]
    )
    d = cfg.task_defaults()
    assert isinstance(d, TaskDefaults)
    assert (d.budget_ms, d.weight_jerk, d.max_joints, d.max_budget_ms, d.min_interval) == (
        50.0,
        0.5,
        6,
        2000.0,
        0.01,
    )


def test_user_file_merges_over_defaults(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        {
            "robot": "left-arm",
            "stream": {"rate_hz": 1000, "initial_position": [0, 1.5]},
            "planner": {"max_joints": 16},
        },
    )
    cfg = load_config(path)
    assert cfg.prefix == "tjd/left-arm"
    assert cfg.stream.rate_hz == 1000.0 and cfg.stream.period_ns == 1_000_000
    assert cfg.stream.initial_position == (0.0, 1.5)
    assert cfg.stream.queue_max == 16  # untouched default
    assert cfg.zenoh.explicit == frozenset()


def test_overrides_are_yaml_values_applied_last(tmp_path: Path) -> None:
    path = write(tmp_path, {"stream": {"rate_hz": 1000}})
    cfg = load_config(
        path,
        [
            "stream.rate_hz=250",
            "zenoh.listen=[tcp/127.0.0.1:7999]",
            "recording.enabled=false",
            "stream.start_tolerance=1e-3",
            "stream.idle=silent",
        ],
    )
    assert cfg.stream.rate_hz == 250.0
    assert cfg.zenoh.listen == ("tcp/127.0.0.1:7999",)
    assert cfg.recording.enabled is False
    assert cfg.stream.start_tolerance == pytest.approx(1e-3)
    assert cfg.stream.idle == "silent"
    assert cfg.zenoh.explicit == frozenset({"listen"})
    assert parse_override("a.b= [1, 2]") == ("a.b", [1, 2])


@pytest.mark.parametrize(
    "data, key",
    [
        ({"robt": "x"}, "robt"),
        ({"stream": {"rate": 5}}, "stream.rate"),
        ({"planner": {"weights": {"tme": 1}}}, "planner.weights.tme"),
        ({"stream": {"rate_hz": "fast"}}, "stream.rate_hz"),
        ({"stream": {"rate_hz": 5000}}, "stream.rate_hz"),
        ({"stream": {"rate_hz": 0}}, "stream.rate_hz"),
        ({"stream": {"queue_max": 1.5}}, "stream.queue_max"),
        ({"stream": {"queue_max": True}}, "stream.queue_max"),
        ({"stream": {"idle": "sleep"}}, "stream.idle"),
        ({"stream": {"initial_position": [1, "a"]}}, "stream.initial_position[1]"),
        ({"stream": 3}, "stream"),
        ({"zenoh": {"mode": "broker"}}, "zenoh.mode"),
        ({"zenoh": {"listen": "tcp/127.0.0.1:1"}}, "zenoh.listen"),
        ({"zenoh": {"listen": [7447]}}, "zenoh.listen[0]"),
        ({"recording": {"enabled": "yes please"}}, "recording.enabled"),
        ({"recording": {"setpoint_every": -1}}, "recording.setpoint_every"),
        ({"log": {"level": "loud"}}, "log.level"),
        ({"robot": "a/b"}, "robot"),
        ({"planner": {"budget_ms": 5000}}, "planner.budget_ms"),
        ({"planner": {"weights": {"time": 0}}}, "planner.weights.time"),
    ],
)
def test_bad_files_name_the_key(tmp_path: Path, data: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, data))
    assert info.value.key == key
    assert key in str(info.value)


@pytest.mark.parametrize(
    "override, key",
    [
        ("stream.bogus=1", "stream.bogus"),
        ("nothing=1", "nothing"),
        ("stream.rate_hz=abc", "stream.rate_hz"),
        ("stream=1", "stream"),
        ("stream.rate_hz.x=1", "stream.rate_hz.x"),
        ("planner.workers=0", "planner.workers"),
    ],
)
def test_bad_overrides_name_the_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert info.value.key == key


def test_zenoh_runtime_is_zenohs_by_default_and_checked() -> None:
    assert load_config(None).zenoh.runtime == "zenoh"
    assert load_config(None, ["zenoh.runtime=shared"]).zenoh.runtime == "shared"
    with pytest.raises(ConfigError) as info:
        load_config(None, ["zenoh.runtime=fast"])
    assert info.value.key == "zenoh.runtime"
    assert "must be one of shared, zenoh, got 'fast'" in str(info.value)


def test_override_without_equals_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"dotted\.key=value"):
        load_config(None, ["stream.rate_hz"])
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(write(tmp_path, "stream: [unclosed"))
    with pytest.raises(ConfigError, match="mapping"):
        load_config(write(tmp_path, "- 1\n- 2\n"))
    assert load_config(write(tmp_path, "")).robot == "arm"  # an empty file is all defaults


def test_live_and_restart_changes() -> None:
    old = load_config()
    new = load_config(
        None,
        [
            "planner.budget_ms=20",
            "log.level=debug",
            "recording.setpoint_every=10",
            "stream.rate_hz=1000",
            "planner.max_joints=16",
            "zenoh.listen=[tcp/127.0.0.1:1]",
            "planner.workers=2",
        ],
    )
    assert old.restart_changes(new) == ["planner.workers", "stream.rate_hz", "zenoh.listen"]
    merged = old.with_live(new)
    assert merged.planner.budget_ms == 20.0 and merged.planner.workers == 1
    assert merged.log.level == "debug" and merged.recording.setpoint_every == 10
    assert merged.stream.rate_hz == 500.0 and merged.zenoh.listen == old.zenoh.listen


def test_zenoh_config_applies_our_keys() -> None:
    zenoh = pytest.importorskip("zenoh")
    conf = load_config(
        None, ["zenoh.listen=[tcp/127.0.0.1:7111]", "zenoh.connect=[tcp/127.0.0.1:7112]"]
    ).zenoh.to_zenoh()
    assert isinstance(conf, zenoh.Config)
    assert json.loads(conf.get_json("listen/endpoints")) in (
        ["tcp/127.0.0.1:7111"],
        {"router": ["tcp/127.0.0.1:7111"], "peer": ["tcp/127.0.0.1:7111"]},
    )
    assert "tcp/127.0.0.1:7112" in conf.get_json("connect/endpoints")
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("mode")) == "peer"


def test_zenoh_config_file_is_the_base_and_only_explicit_keys_override(tmp_path: Path) -> None:
    pytest.importorskip("zenoh")
    zfile = tmp_path / "z.json5"
    zfile.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7333"] }, '
        "scouting: { multicast: { enabled: false } } }"
    )
    cfg = load_config(None, [f"zenoh.config_file={zfile}"])
    conf = cfg.zenoh.to_zenoh()
    assert json.loads(conf.get_json("mode")) == "client"  # the file's, not our default "peer"
    assert "7333" in conf.get_json("connect/endpoints")
    cfg2 = load_config(None, [f"zenoh.config_file={zfile}", "zenoh.mode=peer"])
    assert json.loads(cfg2.zenoh.to_zenoh().get_json("mode")) == "peer"
    bad = load_config(None, [f"zenoh.config_file={tmp_path / 'nope.json5'}"])
    with pytest.raises(ConfigError) as info:
        bad.zenoh.to_zenoh()
    assert info.value.key == "zenoh.config_file"


def test_joints_times_rate_beyond_the_stream_is_refused_naming_both() -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["stream.rate_hz=1000"])  # with the default planner.max_joints 32
    msg = str(exc.value)
    assert (
        "planner.max_joints" in msg
        and "32 joints x stream.rate_hz 1000 = 32000 joint samples/s" in msg
    )
    assert "at most 16 joints at this rate" in msg
    cfg = load_config(None, ["stream.rate_hz=2000", "planner.max_joints=8"])
    assert cfg.task_defaults().rate_hz == 2000.0 and cfg.task_defaults().max_joints == 8


def test_max_wait_below_max_budget_is_refused() -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["planner.max_wait_ms=1000"])
    assert "planner.max_wait_ms" in str(exc.value) and "planner.max_budget_ms 2000" in str(
        exc.value
    )
    assert load_config(None, ["planner.max_wait_ms=2000"]).planner.max_wait_ms == 2000.0


def test_every_nested_section_is_built_as_its_own_dataclass() -> None:
    from tjd.config import loader
    from tjd.core.task import Weights

    nested = [
        (name, key)
        for name, section in loader._SCHEMA.items()
        if isinstance(section, dict)
        for key, check in section.items()
        if isinstance(check, dict)
    ]
    assert nested == list(loader._NESTED_SECTIONS)
    cfg = load_config(None, ["planner.weights.jerk=0.5"])
    assert isinstance(cfg.planner.weights, Weights)
    assert cfg.planner.weights.jerk == 0.5
