"""What runs inside a planner worker process (module level: picklable).

Kept apart from :mod:`tjd.daemon.workers` (the daemon side) so that a
worker imports only what it needs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from typing import Any

from ..core.task import TaskDefaults

__all__ = ["WORKER_NICE", "error_solution", "plan_job", "worker_main"]

#: Niceness added to worker processes: when CPU is short the setpoint loop wins.
WORKER_NICE = 10


def _worker_init() -> None:
    # Import the planning stack and build the paper shape's solvers once per
    # worker so the first job is not slow; ignore SIGINT: the daemon stops
    # its workers itself on shutdown.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(WORKER_NICE)
    except OSError:  # pragma: no cover - not permitted: plan at normal priority
        pass
    from tjd.core.planner import warm_up

    warm_up()


def worker_main(conn: Connection, job_fn: Callable[..., dict[str, Any]]) -> None:
    """A worker's life: ``("ready", pid)``, then one answer per request until EOF or None.

    Requests: ``("ping",)`` -> ``("pong", pid)``; ``("job", payload, defaults,
    received_ns)`` -> ``("ok", solution_dict)`` or ``("error", text)``.
    """
    _worker_init()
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
        _, payload, defaults, received_ns = msg
        try:
            answer: tuple[str, Any] = ("ok", job_fn(payload, defaults, received_ns))
        except Exception as exc:
            answer = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(answer)
        except Exception as exc:  # an unpicklable result: say so instead
            conn.send(("error", f"result not transferable: {type(exc).__name__}: {exc}"))


def plan_job(
    payload: bytes | str | Mapping[str, Any], defaults: TaskDefaults | None, received_ns: int | None
) -> dict[str, Any]:
    """Worker entry point: ``tjd.core.planner.plan_payload`` -> the wire Solution dict.

    ``received_ns`` is the daemon's receive stamp (kept for logs; the planner
    does not need it).
    """
    from tjd.core.planner import plan_payload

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


def error_solution(task_id: str | None, code: str, message: str, path: str = "") -> dict[str, Any]:
    """A rejected (or, for ``infeasible``, infeasible) wire Solution made by the daemon itself."""
    from ..core.solution import Solution

    return Solution.from_error(task_id, {"code": code, "message": message, "path": path}).to_dict()
