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
            tmp_path, sets=["recording.enabled=false", "stream.initial_position=[0,0]"]
        )
    try:
        st = _status(d)
        sched = st["scheduling"]
        assert (
            sched["mode"] == "auto" and sched["policy"] == "SCHED_OTHER" and sched["priority"] == 0
        )
        assert "not permitted" in sched["reason"]
        assert "runs SCHED_OTHER" in d.log() and "not permitted" in d.log()
        assert all(policy == os.SCHED_OTHER for policy, _ in _policies(d.proc.pid).values())
    finally:
        d.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
@pytest.mark.parametrize("publisher", ["thread", "process"])
def test_auto_with_permission_gives_the_stream_fifo_and_workers_stay_niced(
    tmp_path: Path, publisher: str
) -> None:
    d = DaemonProcess(
        tmp_path,
        sets=[
            "recording.enabled=false",
            "stream.initial_position=[0,0]",
            "stream.realtime_priority=37",
            f"stream.publisher={publisher}",
        ],
    )
    try:
        st = _status(d)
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
