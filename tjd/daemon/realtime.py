"""Scheduling for the setpoint stream: SCHED_FIFO when allowed, said out loud.

``stream.realtime`` (:class:`RealtimeMode`):

- ``auto``: SCHED_FIFO for the streaming thread when the OS allows it (root,
  ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO`` >= the priority; under systemd
  ``LimitRTPRIO=`` and ``RestrictRealtime=no``), SCHED_OTHER otherwise;
- ``on``: SCHED_FIFO or the daemon does not start;
- ``off``: SCHED_OTHER.

Linux schedules threads, so :func:`enter_realtime` called *on* the streaming
thread changes that thread only: Zenoh's threads, the recorder, the status
thread and the planner workers (spawned, niced) stay SCHED_OTHER. The result
(:class:`Scheduling`) says what the stream runs with and why, for the log and
Status. Pure stdlib: no Zenoh.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import enum
import errno
import os
import struct
import sys
import threading
from dataclasses import dataclass

from ..errors import ConfigError

__all__ = [
    "DEFAULT_RT_PRIORITY",
    "HELPER_PRIORITY",
    "RealtimeMode",
    "SchedPolicy",
    "Scheduling",
    "auto_publisher_refusal",
    "enter_realtime",
    "fifo_refusal",
    "hold_cpu_latency",
    "lock_memory",
    "promote_threads",
    "switch_interval_s",
]

#: SCHED_FIFO priority of the streaming thread (1..99): above default kernel
#: threaded IRQs (50) would starve the NIC; below them is enough against userland.
DEFAULT_RT_PRIORITY = 40
#: SCHED_FIFO priority of the daemon's other threads while its stream runs SCHED_FIFO: below
#: everything real-time, above every ordinary process. A thread holding Python's interpreter lock
#: (status, recorder, intake, commit) then cannot be preempted by the machine's other work while
#: the setpoint thread waits for the lock (priority inversion: measured with
#: tools/bench_daemon.py under plan load at 2 kHz, the daemon's own p99 fell from 15-270 ms to
#: 0.3-0.4 ms). Planner workers are processes of their own and stay SCHED_OTHER, niced.
HELPER_PRIORITY = 1
#: The kernel's PM QoS CPU latency request: the lowest value any open file holds is in force
#: system-wide until that file is closed.
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
#: mlockall(2) flags: MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT (Linux >= 4.4), and without the
#: last where the kernel does not know it (EINVAL).
_MCL_ONFAULT_FLAGS = 1 | 2 | 4
_MCL_FLAGS = 1 | 2
#: prctl(PR_SET_TIMERSLACK): a SCHED_OTHER thread's sleeps overshoot by its
#: timer slack (50 us by default); 1 ns makes them as exact as the kernel can.
_PR_SET_TIMERSLACK = 29


class RealtimeMode(str, enum.Enum):
    """``stream.realtime``: whether the streaming thread runs SCHED_FIFO."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"


class SchedPolicy(str, enum.Enum):
    """The scheduling class the streaming thread runs with (Status ``scheduling.policy``)."""

    FIFO = "SCHED_FIFO"
    OTHER = "SCHED_OTHER"


@dataclass(frozen=True)
class Scheduling:
    """What the streaming thread runs with.

    ``priority``: SCHED_FIFO priority (0 for SCHED_OTHER); ``cpu``: the CPU it
    is pinned to, or None; ``switch_interval_us``: the interpreter's GIL switch
    interval in [us]; ``reason``: why (one sentence, for the log and Status).
    """

    mode: RealtimeMode
    policy: SchedPolicy
    priority: int
    cpu: int | None
    switch_interval_us: float
    reason: str

    def to_dict(self) -> dict[str, object]:
        return {
            "mode": self.mode.value,
            "policy": self.policy.value,
            "priority": self.priority,
            "cpu": self.cpu,
            "switch_interval_us": self.switch_interval_us,
            "reason": self.reason,
        }

    def describe(self) -> str:
        where = f", pinned to CPU {self.cpu}" if self.cpu is not None else ""
        prio = f" priority {self.priority}" if self.policy is SchedPolicy.FIFO else ""
        return (
            f"{self.policy.value}{prio}{where} (stream.realtime {self.mode.value}: {self.reason})"
        )


def switch_interval_s(period_ns: int) -> float:
    """The GIL switch interval for a stream of ``period_ns``: a tenth of a period, at most Python's
    5 ms.

    A thread waking for its deadline waits up to this long for the GIL when
    another Python thread holds it; shorter costs the other threads a little
    more switching.
    """
    return max(50e-6, min(0.005, period_ns / 10 / 1e9))


def enter_realtime(mode: RealtimeMode, priority: int, period_ns: int) -> Scheduling:
    """Apply ``mode`` to the CALLING thread; returns what it runs with.

    Raises :class:`~tjd.errors.ConfigError` (``stream.realtime``) when ``mode``
    is ``on`` and SCHED_FIFO is not permitted.
    """
    interval = switch_interval_s(period_ns)
    sys.setswitchinterval(interval)
    _set_timer_slack_ns(1)
    cpu = _pin_when_spare()
    interval_us = sys.getswitchinterval() * 1e6
    if mode is RealtimeMode.OFF:
        return Scheduling(
            mode, SchedPolicy.OTHER, 0, cpu, interval_us, "real-time scheduling switched off"
        )
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        reason = _fifo_refused(priority, exc)
        if mode is RealtimeMode.ON:
            raise ConfigError("stream.realtime", f"is on, but {reason}") from exc
        return Scheduling(
            mode,
            SchedPolicy.OTHER,
            0,
            cpu,
            interval_us,
            reason + "; lateness follows the machine's load",
        )
    return Scheduling(mode, SchedPolicy.FIFO, priority, cpu, interval_us, "permitted by the OS")


def _fifo_refused(priority: int, exc: Exception) -> str:
    why = getattr(exc, "strerror", None) or str(exc)
    return (
        f"SCHED_FIFO priority {priority} not permitted ({why}): it needs root, CAP_SYS_NICE or "
        f"RLIMIT_RTPRIO >= {priority} (systemd: LimitRTPRIO={priority}, RestrictRealtime=no)"
    )


def fifo_refusal(priority: int) -> str | None:
    """Why this process's threads may not run SCHED_FIFO ``priority``; None when they may.

    Asked of the OS itself, on a throwaway thread (a thread's policy ends
    with it, and the caller's stays as it is): whatever grants or refuses
    it (root, ``CAP_SYS_NICE``, ``RLIMIT_RTPRIO``, a seccomp filter) answers.
    """
    found: list[str | None] = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            found.append(_fifo_refused(priority, exc))
        else:
            found.append(None)

    probe = threading.Thread(target=attempt, name="tjd-fifo-probe", daemon=True)
    probe.start()
    probe.join()
    return found[0] if found else "the SCHED_FIFO probe did not finish"


def auto_publisher_refusal(
    mode: RealtimeMode, priority: int, cpus: int | None = None
) -> str | None:
    """For ``stream.publisher: auto``: None when the dedicated publisher process is to put
    the setpoints, else why the daemon's own thread does (one clause, for the log and Status).

    The process pays where its stream runs SCHED_FIFO on a machine with a CPU
    beside the daemon's: measured side by side (tools/bench_daemon.py, the
    README), under 20 plans/s and recording it missed no setpoint at 1 kHz
    where the thread missed 0.5-1 %, and 0.04 % at 2 kHz against 3.3 %, for
    about 30 % of a core more. Without SCHED_FIFO it does no better than the
    thread, and on one CPU it would compete with the stream for it.
    ``cpus``: the CPUs this process may run on (default: its affinity).
    """
    if mode is RealtimeMode.OFF:
        return "stream.realtime is off (the publisher process helps only with SCHED_FIFO)"
    if cpus is None:
        allowed = _allowed_cpus()
        cpus = len(allowed) if allowed is not None else os.cpu_count() or 1
    if cpus < 2:
        return "one CPU: a publisher process would compete with the stream for it"
    refused = fifo_refusal(priority)
    return None if refused is None else f"{refused} (the publisher process helps only with it)"


def lock_memory() -> str | None:
    """Lock this process's memory (mlockall): None when locked, else why not.

    Pages the process has, and every page it touches later, stay in RAM: no
    major fault (a reclaimed page read back from disk) at a deadline.
    ``MCL_ONFAULT`` locks pages as they are touched instead of populating
    every mapping at once (all thread stacks and libraries in full would
    cost this process ~160 MB more). It needs ``RLIMIT_MEMLOCK`` above the
    process's size (systemd: ``LimitMEMLOCK=``) or ``CAP_IPC_LOCK`` (root);
    without them the process runs unlocked and says so.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(_MCL_ONFAULT_FLAGS) == 0:
            return None
        err = ctypes.get_errno()
        if err == errno.EINVAL and libc.mlockall(_MCL_FLAGS) == 0:
            return None
        err = ctypes.get_errno()
    except (OSError, AttributeError) as exc:
        return f"mlockall unavailable ({exc})"
    return f"mlockall refused ({os.strerror(err)}: it needs LimitMEMLOCK= or CAP_IPC_LOCK)"


def hold_cpu_latency(us: int, device: str = CPU_LATENCY_DEVICE) -> tuple[int | None, str]:
    """Ask the kernel that no CPU take longer than ``us`` [us] to wake from idle
    (``stream.cpu_latency_us``) for as long as the returned file descriptor stays open; returns
    it (None when refused) and what happened, for the log.

    Waking a thread on an idle CPU is what a setpoint's way to a subscriber
    is made of (the publisher wakes Zenoh's sender, which wakes the
    subscriber's receiver). An idle CPU halts; on a VM (haltpoll without
    polling, as here) waking a halted one costs a trip through the
    hypervisor, ~0.1 ms at p50 per hop. With 0 idle CPUs poll instead of
    halting: system-wide, at the price of keeping idle cores busy (power).
    Needs root (the device is 0600).
    """
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return None, f"cannot open {device} ({exc.strerror}; it needs root): CPU idle as is"
    try:
        os.write(fd, struct.pack("i", us))
    except OSError as exc:
        os.close(fd)
        return None, f"cannot write {device} ({exc.strerror}): CPU idle as is"
    return fd, f"CPU wake-up latency held at <= {us} us ({device})"


def _set_timer_slack_ns(ns: int) -> None:
    """Best effort: no libc or no prctl just leaves the default slack."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _pin_when_spare() -> int | None:
    """Pin the calling thread to the last allowed CPU when there are >= 4 of them.

    With fewer there is no core to spare: pinning would only forbid the
    scheduler to move the stream away from a busy core.
    """
    allowed = _allowed_cpus()
    if allowed is None or len(allowed) < 4:
        return None
    try:
        os.sched_setaffinity(0, {allowed[-1]})
    except OSError:
        return None
    return allowed[-1]


def _allowed_cpus() -> list[int] | None:
    """The CPUs this process may run on, in order; None where the OS does not say."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return None


def promote_threads(prefixes: tuple[str, ...] | None, priority: int, done: set[int]) -> list[str]:
    """SCHED_FIFO ``priority`` for this process's threads whose name starts with one of
    ``prefixes``.

    For Zenoh's sending threads (``tx-*``): a setpoint put only queues the
    message, the socket write happens there, so a SCHED_OTHER sender makes
    the stream as late as the machine's load. Zenoh starts them lazily (with
    the first link), hence called periodically; ``done`` holds the thread
    ids already looked at. Returns the names promoted now; failures are
    silent (the caller only calls this when the stream itself got SCHED_FIFO).

    ``prefixes`` None: every thread still SCHED_OTHER (see
    :data:`HELPER_PRIORITY`).
    """
    promoted: list[str] = []
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return promoted
    for tid in tids:
        if not tid.isdigit() or int(tid) in done:
            continue
        done.add(int(tid))  # looked at once: a thread's name is set when it starts
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        if prefixes is not None and not name.startswith(prefixes):
            continue
        try:
            if prefixes is None and os.sched_getscheduler(int(tid)) != os.SCHED_OTHER:
                continue
            # Reset on fork: a process this thread spawns (a planner worker) starts SCHED_OTHER.
            os.sched_setscheduler(
                int(tid), os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
            )
        except OSError:
            continue
        promoted.append(name)
    return promoted
