"""stream.realtime end to end: what a real daemon process gets, says and refuses.

Without CAP_SYS_NICE (dropped with setpriv, as an unprivileged service
would be) ``auto`` runs SCHED_OTHER and says why in the log and Status, ``on``
refuses to start naming the key; with it (root here) ``auto`` runs the
setpoint thread and the dedicated publisher process SCHED_FIFO while the
planner workers stay SCHED_OTHER and niced.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import pytest

from tests.integration._support import ROOT, DaemonProcess

pytestmark = pytest.mark.integration

SETPRIV = shutil.which("setpriv")
NO_SYS_NICE = [SETPRIV or "setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", "--"]
needs_root_setpriv = pytest.mark.skipif(
    SETPRIV is None or os.geteuid() != 0, reason="needs root and setpriv to drop CAP_SYS_NICE"
)


def _policies(pid: int) -> dict[int, tuple[int, int]]:
    """Thread id -> (policy, priority) of every thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = (
                os.sched_getscheduler(int(tid)) & ~os.SCHED_RESET_ON_FORK,
                os.sched_getparam(int(tid)).sched_priority,
            )
        except OSError:
            continue
    return out


def _children(pid: int) -> list[int]:
    """Planner worker processes of ``pid`` (multiprocessing spawn children; not its resource
    tracker)."""
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", "rb") as f:
                    if int(f.read().rsplit(b")", 1)[1].split()[1]) != pid:
                        continue
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if b"spawn_main" in f.read():
                        kids.append(int(entry))
            except OSError:
                continue
    return kids


@pytest.fixture(scope="module")
def plain_daemon(tmp_module: Path) -> Iterator[DaemonProcess]:
    """The defaults (zenoh.runtime zenoh, no cpu_latency_us), not recording: shared by the
    tests that only look at such a daemon."""
    d = DaemonProcess(tmp_module, sets=["recording.enabled=false", "zenoh.runtime=zenoh"])
    try:
        yield d
    finally:
        d.close()


def _status(d: DaemonProcess) -> dict[str, Any]:
    client = d.client()
    try:
        d.wait_ready(client)
        with client.subscribe_status() as sub:
            return sub.get(5)
    finally:
        client.close()


@needs_root_setpriv
def test_on_refuses_to_start_without_real_time(tmp_path: Path) -> None:
    cmd = [
        *NO_SYS_NICE,
        sys.executable,
        "-m",
        "tjd",
        "run",
        "--set",
        "stream.realtime=on",
        "--set",
        "zenoh.listen=[tcp/127.0.0.1:0]",
        "--set",
        f"recording.dir={tmp_path}",
    ]
    out = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=str(ROOT),
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert (
        "stream.realtime" in out.stderr
        and "not permitted" in out.stderr
        and "LimitRTPRIO" in out.stderr
    )


@needs_root_setpriv
def test_auto_without_permission_runs_and_says_why(tmp_path: Path) -> None:
    real_popen = subprocess.Popen

    def popen(args: list[str], *a: Any, **kw: Any) -> subprocess.Popen:
        return real_popen([*NO_SYS_NICE, *args], *a, **kw)

    with mock.patch.object(subprocess, "Popen", popen):
        d = DaemonProcess(
            tmp_path,
            sets=[
                "recording.enabled=false",
                "stream.initial_position=[0,0]",
                "stream.publisher=auto",
            ],
        )
    try:
        st = _status(d)
        sched = st["scheduling"]
        assert (
            sched["mode"] == "auto" and sched["policy"] == "SCHED_OTHER" and sched["priority"] == 0
        )
        assert "not permitted" in sched["reason"]
        # auto: no SCHED_FIFO, so no publisher process either, and the reason says so
        assert sched["publisher"] == "thread" and "stream.publisher is auto" in sched["reason"]
        assert "runs SCHED_OTHER" in d.log() and "not permitted" in d.log()
        assert all(policy == os.SCHED_OTHER for policy, _ in _policies(d.proc.pid).values())
    finally:
        d.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
@pytest.mark.parametrize("publisher", ["thread", "process", "auto"])
def test_auto_with_permission_gives_the_stream_fifo_and_workers_stay_niced(
    tmp_path: Path, publisher: str
) -> None:
    chosen = publisher  # what the config asks for; publisher: who must put the setpoints
    if chosen == "auto":
        # auto: the process where SCHED_FIFO is permitted and a second CPU is there
        # (pinned to one CPU, e.g. by taskset, the daemon's thread)
        publisher = "process" if len(os.sched_getaffinity(0)) >= 2 else "thread"
    d = DaemonProcess(
        tmp_path,
        sets=[
            "recording.enabled=false",
            "stream.initial_position=[0,0]",
            "stream.realtime_priority=37",
            f"stream.publisher={chosen}",
        ],
    )
    try:
        st = _status(d)
        assert st["scheduling"]["publisher"] == publisher, st["scheduling"]
        assert f"stream.publisher is {chosen}" in st["scheduling"]["reason"], st["scheduling"]
        assert st["scheduling"]["policy"] == "SCHED_FIFO" and st["scheduling"]["priority"] == 37, (
            st["scheduling"]
        )
        fifo = [prio for policy, prio in _policies(d.proc.pid).values() if policy == os.SCHED_FIFO]
        # The setpoint thread (37; feeding a publisher process, 35: below Zenoh's threads that
        # route its samples on) and Zenoh's threads that carry setpoints (36, promoted once links
        # exist).
        # The daemon's other threads: SCHED_FIFO 1 (HELPER_PRIORITY) once the monitor saw them.
        own = 37 if publisher == "thread" else 35
        assert fifo.count(own) == 1 and set(fifo) <= {1, 36, own}, fifo
        assert st["scheduling"]["helper_priority"] == 1
        log = d.log()
        assert "setpoint stream at 500 Hz runs SCHED_FIFO priority 37" in log
        match = re.search(r"publisher process pid (\d+)", log)
        publisher_pid = int(match.group(1)) if match else None
        if publisher == "process":
            # The dedicated publisher process puts the setpoints: SCHED_FIFO 37, its Zenoh threads
            # just below.
            assert publisher_pid is not None, log
            assert sorted(_policies(publisher_pid).values())[-1] == (os.SCHED_FIFO, 37)
        else:
            assert publisher_pid is None and "from the daemon's own thread" in log
        workers = [pid for pid in _children(d.proc.pid) if pid != publisher_pid]
        assert workers, "no planner worker process found"
        for pid in workers:
            assert all(policy == os.SCHED_OTHER for policy, _ in _policies(pid).values()), pid
            assert os.getpriority(os.PRIO_PROCESS, pid) >= 10
    finally:
        d.close()


def _thread_names(pid: int) -> set[str]:
    names = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                names.add(f.read().strip())
        except OSError:
            continue
    return names


@pytest.mark.parametrize(
    "runtime, env, logged",
    [
        ("shared", None, "Zenoh threads: zenoh.runtime shared (ZENOH_RUNTIME=(rx: (handover: app)"),
        ("zenoh", None, "Zenoh threads: zenoh.runtime zenoh (Zenoh's default thread pools)"),
        ("shared", "(rx: (worker_threads: 1))", "from the environment (zenoh.runtime ignored)"),
    ],
)
def test_zenoh_runtime_reaches_zenoh(
    tmp_path: Path, request: pytest.FixtureRequest, runtime: str, env: str | None, logged: str
) -> None:
    """``zenoh.runtime: shared`` really reaches Zenoh: its receive tasks run on the app runtime
    (no ``rx-*`` thread once a client is connected); ``zenoh`` keeps Zenoh's own rx pool; a
    ZENOH_RUNTIME in the environment wins, and the log says which."""
    shared = runtime == "zenoh" and env is None  # the module's plain daemon is that one
    d = (
        request.getfixturevalue("plain_daemon")
        if shared
        else DaemonProcess(
            tmp_path,
            sets=["recording.enabled=false", f"zenoh.runtime={runtime}"],
            env={"ZENOH_RUNTIME": env} if env is not None else None,
        )
    )
    try:
        _status(d)  # a client connected, received Status: Zenoh's rx runs somewhere
        names = _thread_names(d.proc.pid)
        has_rx = any(n.startswith(("rx-", "acc-")) for n in names)
        assert has_rx == (runtime == "zenoh" or env is not None), names
        assert logged in d.log()
    finally:
        if not shared:
            d.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="/dev/cpu_dma_latency needs root")
def test_cpu_latency_is_held_while_the_daemon_runs(
    tmp_path: Path, plain_daemon: DaemonProcess
) -> None:
    d = DaemonProcess(tmp_path, sets=["recording.enabled=false", "stream.cpu_latency_us=0"])
    try:
        st = _status(d)
        assert st["scheduling"]["cpu_latency_us"] == 0, st["scheduling"]
        assert "CPU wake-up latency held at <= 0 us (/dev/cpu_dma_latency)" in d.log()
    finally:
        d.close()
    # not asked for: left alone
    assert _status(plain_daemon)["scheduling"]["cpu_latency_us"] is None
