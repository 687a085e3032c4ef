"""What runs inside a planner worker process (module level: picklable).

Kept apart from :mod:`tjd.daemon.workers` (the daemon side) so that a
worker imports only what it needs.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from typing import Any, NamedTuple

from ..core.planner import plan_payload
from ..core.solvers.simultaneous import build_wanted, wanted_builds
from ..core.task import TaskDefaults
from ..core.warm_up import warm_up

__all__ = ["WORKER_NICE", "BuildNotice", "plan_job", "worker_main"]

#: Niceness added to worker processes: when CPU is short the setpoint loop wins.
WORKER_NICE = 10


class BuildNotice(NamedTuple):
    """What a worker says with ``("building", notice)``: its pid, the estimated build time
    [s] (the sum of the wanted structures' ``StructureKey.build_seconds``) and the
    shapes, in words (the pool's build watchdog: :mod:`tjd.daemon.pool_timing`)."""

    pid: int
    estimate_s: float
    shapes: str


def _worker_init(free_knots: int) -> None:
    # Import the planning stack and build the paper shape's solvers (with the
    # config's free knots) once per worker so the first job is not slow;
    # ignore SIGINT: the daemon stops its workers itself on shutdown.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # whatever thread spawned it: planning never competes with the stream as real-time
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):  # pragma: no cover - no scheduling control here
        pass
    try:
        os.nice(WORKER_NICE)
    except OSError:  # pragma: no cover - not permitted: plan at normal priority
        pass
    warm_up(free_knots)


def worker_main(
    conn: Connection, job_fn: Callable[..., dict[str, Any]], free_knots: int = 0
) -> None:
    """A worker's life: ``("ready", pid)``, then one answer per request until EOF or None.

    Requests: ``("ping",)`` -> ``("pong", pid)``; ``("job", payload, defaults)``
    -> ``("ok", solution_dict)`` (the wire Solution) or ``("error", text)``, between
    ``("building", BuildNotice)`` and ``("built", pid)`` when solvers are built after it.
    ``free_knots``: the config's default (``planner.free_knots``), warmed up before
    ``ready`` too.
    """
    _worker_init(free_knots)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return  # the daemon is gone
        if msg is None:
            return
        if msg[0] == "ping":
            conn.send(("pong", os.getpid()))
            continue
        _, payload, defaults = msg
        try:
            answer: tuple[str, Any] = ("ok", job_fn(payload, defaults))
        except Exception as exc:
            answer = ("error", f"{type(exc).__name__}: {exc}")
        # The solvers the plan answered without, because its budget could not pay for
        # their build, are built now, for the next plan of the shape; said first, so the
        # pool hands this worker no job meanwhile (nor counts the build's CPU to one).
        wanted = wanted_builds()
        if wanted:
            notice = BuildNotice(
                os.getpid(),
                sum(key.build_seconds for key in wanted),
                "; ".join(key.description for key in wanted),
            )
            conn.send(("building", notice))
        try:
            conn.send(answer)
        except Exception as exc:  # an unpicklable result: say so instead
            conn.send(("error", f"result not transferable: {type(exc).__name__}: {exc}"))
        if wanted:
            _build_wanted()
            conn.send(("built", os.getpid()))


def _build_wanted() -> None:
    hang_s = os.environ.get("TJD_FAULT_HANG_BUILD_S")
    if hang_s:
        # Fault injection for tests: a build that does not end (for this many seconds),
        # so the pool's build watchdog can be provoked. Off unless set.
        time.sleep(float(hang_s))
    try:
        build_wanted()
    except Exception:  # the next plan of that shape builds it again, and fails there
        pass


def plan_job(
    payload: bytes | str | Mapping[str, Any], defaults: TaskDefaults | None
) -> dict[str, Any]:
    """Worker entry point: ``tjd.core.planner.plan_payload`` -> the wire Solution dict."""

    fault_id = os.environ.get("TJD_FAULT_CRASH_TASK_ID")
    if fault_id:
        # Fault injection for tests: a planner failure on one task id, so the
        # `internal` path can be provoked over Zenoh. Off unless set.
        try:
            task_id = (
                json.loads(payload).get("id")
                if not isinstance(payload, Mapping)
                else payload.get("id")
            )
        except (ValueError, AttributeError, TypeError, RecursionError):
            task_id = None
        if task_id == fault_id:
            raise RuntimeError(f"injected planner failure for task {fault_id!r}")
    return plan_payload(payload, defaults).to_dict()
