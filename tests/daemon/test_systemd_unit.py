"""tools/systemd/tjd.service: valid for systemd, hardened (exposure <= 2.0), and the stack runs in
its sandbox."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "tools" / "systemd" / "tjd.service"
SAMPLE_CONFIG = REPO / "configs" / "etc-tjd-config.yaml"
EMULATOR = REPO / "tools" / "systemd" / "seccomp_emulate.py"
SHIPPED_EXEC = "/usr/local/bin/tjd"
MAX_EXPOSURE = 2.0

ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")


def parse_unit(text: str) -> dict[str, list[tuple[str, str]]]:
    """Sections of a unit file as ordered (key, value) lists (keys may repeat)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = line[1:-1]
            sections.setdefault(current, [])
            continue
        assert current is not None, f"key outside a section: {raw!r}"
        assert not line.endswith("\\"), "no line continuations, please"
        key, sep, value = line.partition("=")
        assert sep, f"not a key=value line: {raw!r}"
        sections[current].append((key.strip(), value.strip()))
    return sections


def values(section: list[tuple[str, str]], key: str) -> list[str]:
    return [v for k, v in section if k == key]


def installable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart pointing at an executable that exists here."""
    text = UNIT.read_text()
    assert text.count(f"ExecStart={SHIPPED_EXEC} ") == 1
    text = text.replace(f"ExecStart={SHIPPED_EXEC} ", f"ExecStart={sys.executable} -m tjd ")
    path = tmp_path / "tjd.service"
    path.write_text(text)
    return path


def analyze(*args: str) -> subprocess.CompletedProcess[str]:
    assert ANALYZE is not None
    return subprocess.run([ANALYZE, *args], capture_output=True, text=True, timeout=60)


def verify_problems(path: Path) -> list[str]:
    """systemd-analyze verify's complaints about ``path`` (it exits 0 on mere warnings)."""
    out = analyze("verify", str(path))
    lines = (out.stdout + out.stderr).splitlines()
    problems = [line for line in lines if path.name in line or str(path) in line]
    if out.returncode != 0:
        problems.append(f"exit status {out.returncode}: {out.stderr.strip()}")
    return problems


# --------------------------------------------------------------------------- #
# the file itself


def test_unit_directives() -> None:
    unit = parse_unit(UNIT.read_text())
    assert set(unit) == {"Unit", "Service", "Install"}
    svc = unit["Service"]
    one = {k: v[0] for k, v in ((k, values(svc, k)) for k, _ in svc) if len(v) == 1}
    expected = {
        "Type": "notify",
        "NotifyAccess": "main",
        "ExecStart": f"{SHIPPED_EXEC} run --config /etc/tjd/config.yaml",
        "ExecReload": "/bin/kill -HUP $MAINPID",
        "WatchdogSec": "5s",
        "Restart": "on-failure",
        "RestartSec": "1s",
        "TimeoutStopSec": "10s",
        "DynamicUser": "yes",
        "StateDirectory": "tjd",
        "ConfigurationDirectory": "tjd",
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "PrivateDevices": "yes",
        "NoNewPrivileges": "yes",
        "CapabilityBoundingSet": "",
        "AmbientCapabilities": "",
        "RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6",
        "RestrictNamespaces": "yes",
        "LockPersonality": "yes",
        "MemoryDenyWriteExecute": "yes",
        "RestrictRealtime": "no",
        "LimitRTPRIO": "40",
        "LimitRTTIME": "200ms",
        "LimitMEMLOCK": "512M",
        "SystemCallArchitectures": "native",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectKernelLogs": "yes",
        "ProtectControlGroups": "yes",
        "ProtectClock": "yes",
        "ProtectHostname": "yes",
        "ProtectProc": "invisible",
        "ProcSubset": "pid",
        "UMask": "0027",
        "IPAddressDeny": "any",
        "IPAddressAllow": "localhost",
        "DevicePolicy": "closed",
        "RemoveIPC": "yes",
        "KeyringMode": "private",
    }
    for key, value in expected.items():
        assert one.get(key) == value, f"{key}= is {values(svc, key)!r}, want {value!r}"
    assert values(svc, "SystemCallFilter")[0] == "@system-service"
    # Of @resources only what SCHED_FIFO for the setpoint thread needs comes back.
    assert values(svc, "SystemCallFilter")[1:] == ["~@privileged @resources", "sched_setscheduler"]
    # The shipped default priority is one LimitRTPRIO= permits (a higher one falls back to
    # SCHED_OTHER).
    config_module = pytest.importorskip("tjd.config")
    assert config_module.load_config(SAMPLE_CONFIG).stream.realtime_priority <= int(
        one["LimitRTPRIO"]
    )
    # The service must still open TCP sockets and write its state directory.
    assert "PrivateNetwork" not in one
    assert "ReadOnlyPaths" not in one and "InaccessiblePaths" not in one
    assert values(unit["Install"], "WantedBy") == ["multi-user.target"]


def test_sample_config_matches_the_unit() -> None:
    config = yaml.safe_load(SAMPLE_CONFIG.read_text())
    allowed = {
        "robot": None,
        "zenoh": {"mode", "listen", "connect", "config_file"},
        "planner": {"method", "budget_ms", "weights", "min_interval"},
        "stream": {"rate_hz", "idle", "realtime", "realtime_priority", "publisher"},
        "recording": {
            "enabled",
            "dir",
            "flush_seconds",
            "rotate_bytes",
            "rotate_seconds",
            "max_total_bytes",
            "setpoint_every",
        },
        "log": {"level"},
    }
    assert set(config) == set(allowed)
    for section, keys in allowed.items():
        if keys is not None:
            assert set(config[section]) == keys, section
    assert set(config["planner"]["weights"]) == {"time", "jerk"}
    # StateDirectory=tjd is the only writable place: recordings must live there.
    assert config["recording"]["dir"] == "/var/lib/tjd/recordings"
    # IPAddressAllow=localhost: the sample listens on loopback only.
    assert all("127.0.0.1" in ep or "[::1]" in ep for ep in config["zenoh"]["listen"])
    from tjd.daemon.logsetup import parse_level

    parse_level(config["log"]["level"])
    # The unit runs exactly this file.
    assert "--config /etc/tjd/config.yaml" in UNIT.read_text()


# --------------------------------------------------------------------------- #
# systemd-analyze


@needs_analyze
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    assert verify_problems(installable_copy(tmp_path)) == []


@needs_analyze
def test_verify_harness_catches_mistakes(tmp_path: Path) -> None:
    """The check above can fail: typos and bad values are reported."""
    good = installable_copy(tmp_path).read_text()
    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    for old, new in [
        ("ProtectSystem=strict", "ProtectSytem=strict"),
        ("WatchdogSec=5s", "WatchdogSec=five"),
        (f"ExecStart={sys.executable}", "ExecStart=/nonexistent/tjd"),
    ]:
        assert old in good
        broken = bad_dir / "tjd.service"
        broken.write_text(good.replace(old, new, 1))
        assert verify_problems(broken), f"verify did not notice {new!r}"


def overall_exposure(path: Path) -> float:
    out = analyze("security", "--offline=true", "--no-pager", str(path))
    text = out.stdout + out.stderr
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", text)
    assert match, f"no overall exposure in systemd-analyze output:\n{text}"
    return float(match.group(1))


@needs_analyze
def test_security_exposure(tmp_path: Path) -> None:
    path = installable_copy(tmp_path)
    score = overall_exposure(path)
    assert score <= MAX_EXPOSURE, f"exposure {score} > {MAX_EXPOSURE}"
    # --threshold is in tenths: exit status non-zero above it.
    assert analyze("security", "--offline=true", "--threshold=20", str(path)).returncode == 0

    # The parse is real: an unhardened unit scores high.
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "tjd.service").write_text(
        f"[Service]\nType=notify\nExecStart={sys.executable} -m tjd run\n"
    )
    assert overall_exposure(plain / "tjd.service") > 9.0


@needs_analyze
def test_security_key_checks_pass(tmp_path: Path) -> None:
    import json

    out = analyze("security", "--offline=true", "--json=short", str(installable_copy(tmp_path)))
    assert out.returncode == 0, out.stderr
    checks = {item["json_field"]: item for item in json.loads(out.stdout)}
    must = [
        "NoNewPrivileges",
        "MemoryDenyWriteExecute",
        "LockPersonality",
        "ProtectHome",
        "PrivateTmp",
        "PrivateDevices",
        "ProtectKernelTunables",
        "ProtectKernelModules",
        "ProtectControlGroups",
        "ProtectClock",
        "SystemCallArchitectures",
        "RestrictNamespaces_user",
        "CapabilityBoundingSet_CAP_SYS_ADMIN",
        "UserOrDynamicUser",
        "SystemCallFilter_privileged",
        "RestrictAddressFamilies_AF_PACKET",
        "RestrictAddressFamilies_AF_NETLINK",
    ]
    for field in must:
        if field in checks:  # names differ a little between systemd versions
            assert checks[field]["set"], f"{field}: {checks[field]['description']}"
    assert sum(field in checks for field in must) >= len(must) - 3
    # What stays open is networking (Zenoh needs TCP) and a few minor items.
    unset = {item["name"] for item in checks.values() if item["set"] is False}
    assert "PrivateNetwork=" in unset
    # Real-time scheduling is open on purpose (the setpoint thread); nothing else of @resources.
    for field in ("RestrictRealtime", "SystemCallFilter_resources"):
        if field in checks:
            assert checks[field]["set"] is False, checks[field]
    assert not any(name.startswith(("ProtectSystem", "CapabilityBoundingSet")) for name in unset), (
        unset
    )


# --------------------------------------------------------------------------- #
# the stack inside an emulation of the unit's seccomp sandbox


def _emulator():
    spec = importlib.util.spec_from_file_location("seccomp_emulate", EMULATOR)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PROBE = textwrap.dedent(
    """
    import errno, io, json, mmap, multiprocessing as mp, os, socket, sys, time
    import numpy as np, scipy.optimize as so, zenoh
    from mcap.reader import make_reader
    from mcap.writer import Writer, CompressionType

    def child(q):
        import numpy as np
        q.put(float(np.linalg.solve(2 * np.eye(3), np.ones(3)).sum()))

    def main():
        state_dir = sys.argv[1]
        # The filter is active: netlink and W+X memory are refused.
        try:
            socket.socket(socket.AF_NETLINK, socket.SOCK_RAW)
            raise SystemExit("AF_NETLINK allowed")
        except OSError as e:
            assert e.errno == errno.EAFNOSUPPORT, e
        try:
            mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
            raise SystemExit("W+X mmap allowed")
        except OSError as e:
            assert e.errno == errno.EPERM, e
        # SCHED_FIFO for the setpoint thread may be asked for (the kernel decides); pinning is
        # refused.
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        try:
            os.sched_setaffinity(0, os.sched_getaffinity(0))
            raise SystemExit("sched_setaffinity allowed")
        except OSError as e:
            assert e.errno == errno.EPERM, e
        # numpy/OpenBLAS and SciPy's SLSQP (the planner's default solver).
        a = np.random.default_rng(0).standard_normal((200, 200))
        assert np.allclose(np.linalg.solve(a, a @ np.ones(200)), 1.0)
        res = so.minimize(lambda x: ((x - 1) ** 2).sum(), np.zeros(4), method="SLSQP")
        assert res.success
        # MCAP with zstd chunks, written to the "state directory" and read back.
        path = os.path.join(state_dir, "probe.mcap")
        with open(path, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start()
            sid = w.register_schema("tjd.Status", "jsonschema", b'{"type":"object"}')
            cid = w.register_channel("/tjd/status", "json", sid)
            for i in range(100):
                w.add_message(cid, log_time=i, publish_time=i, data=json.dumps({"i": i}).encode())
            w.finish()
        with open(path, "rb") as f:
            assert sum(1 for _ in make_reader(f).iter_messages()) == 100
        # Planner worker processes use the spawn start method.
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        p = ctx.Process(target=child, args=(q,))
        p.start()
        assert q.get(timeout=60) == 1.5
        p.join(10)
        # Zenoh on loopback: peer listening, client connecting, one sample through.
        s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
        def config(mode, key, endpoint):
            c = zenoh.Config()
            c.insert_json5("mode", json.dumps(mode))
            c.insert_json5(key, json.dumps([endpoint]))
            c.insert_json5("scouting/multicast/enabled", "false")
            return c
        got = []
        with zenoh.open(config("peer", "listen/endpoints", f"tcp/127.0.0.1:{port}")) as peer:
            sub = peer.declare_subscriber(
                "tjd/probe/x", lambda smp: got.append(smp.payload.to_bytes())
            )
            with zenoh.open(config("client", "connect/endpoints", f"tcp/127.0.0.1:{port}")) as cli:
                deadline = time.monotonic() + 10
                while not got and time.monotonic() < deadline:
                    cli.put("tjd/probe/x", b"hello")
                    time.sleep(0.1)
            sub.undeclare()
        assert got and got[0] == b"hello", got
        print("SANDBOX-OK")

    if __name__ == "__main__":
        main()
    """
)


def test_stack_runs_in_emulated_sandbox(tmp_path: Path) -> None:
    emulator = _emulator()
    if not emulator.supported():
        pytest.skip("seccomp emulation needs Linux x86_64 or aarch64")
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    state = tmp_path / "state"
    state.mkdir()
    env = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1", "HOME": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, str(EMULATOR), sys.executable, str(probe), str(state)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert proc.stdout.strip().endswith("SANDBOX-OK")
    assert (state / "probe.mcap").stat().st_size > 0


def test_sample_config_loads_with_the_daemon_loader() -> None:
    config_module = pytest.importorskip("tjd.config")
    config = config_module.load_config(SAMPLE_CONFIG)
    assert config.recording.dir == "/var/lib/tjd/recordings"
    assert tuple(config.zenoh.listen) == ("tcp/127.0.0.1:7447",)
    assert config.log.level == "info"
