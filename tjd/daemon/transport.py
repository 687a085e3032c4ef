"""The daemon's Zenoh wiring: the session, what it declares, and the transport tuning.

Declared on ``<prefix>`` (docs/contracts.md):

- publishers (:class:`Outlets`): ``solution`` (congestion control BLOCK: a
  Solution is never lost), ``setpoint`` (DROP, priority real-time, express: a
  subscriber that does not read loses its own setpoints instead of stalling
  the stream) and ``status`` (DROP: sent again within a second);
- intake (:func:`declare_intake`): the ``task`` subscriber and the ``plan``
  queryable, then the ``alive`` liveliness token, last: a client that sees
  it finds the intake declared (declarations travel in order).

:func:`tune_zenoh_config` is shared with the dedicated publisher process
(publisher.py), which opens a session of its own.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from typing import Any

import zenoh

from ..config.loader import ZenohConfig
from ..endpoints import open_failure_text
from ..errors import ConfigError, TjdError
from .sdnotify import Notifier
from .support import quiet

__all__ = [
    "JSON",
    "REAL_TIME_QUEUE_BATCHES",
    "SHARED_RUNTIME",
    "WAIT_BEFORE_DROP_KEY",
    "Outlets",
    "apply_zenoh_runtime",
    "declare_intake",
    "is_delete",
    "open_session",
    "tune_zenoh_config",
    "wait_before_drop_us",
]

log = logging.getLogger("tjd.daemon")

WAIT_BEFORE_DROP_KEY = "transport/link/tx/queue/congestion_control/drop/wait_before_drop"
REAL_TIME_QUEUE_KEY = "transport/link/tx/queue/size/real_time"
#: Zenoh's largest transmission queue [batches] (its default is 2).
REAL_TIME_QUEUE_BATCHES = 16
#: The environment variable Zenoh reads its runtime (thread pools) from, once per process.
ZENOH_RUNTIME_ENV = "ZENOH_RUNTIME"
#: ``zenoh.runtime: shared``: Zenoh's receive (rx) and accept (acc) tasks on its app runtime, whose
#: reactor owns the sockets. With Zenoh's defaults a received message wakes the reactor thread
#: (app), which wakes an rx worker, which wakes the other rx worker: on a VM each wake-up of
#: another thread costs tens of microseconds (tools/bench_daemon.py, the bare rows).
SHARED_RUNTIME = "(rx: (handover: app), acc: (handover: app))"
#: The encoding of everything the daemon sends.
JSON = zenoh.Encoding.APPLICATION_JSON


def wait_before_drop_us(period_ns: int) -> int:
    """The longest a DROP put may wait for a full link queue [us]: a quarter period, 10 us at least.

    Long enough that a healthy link whose sender thread is briefly behind
    loses nothing, short enough that a stuck one costs a put less than the
    miss threshold (Zenoh then drops that link's samples at once until its
    queue moves again).
    """
    return max(10, int(period_ns // 4_000))


def tune_zenoh_config(conf: Any, period_ns: int) -> int:
    """Tune ``conf`` (a ``zenoh.Config``) for the stream; returns ``wait_before_drop`` in [us].

    Caps Zenoh's ``wait_before_drop`` (default 1000 us) to
    :func:`wait_before_drop_us`, and gives the real-time
    priority the largest transmission queue (16 batches, default 2): with
    ``express`` every setpoint is a batch of its own, so 2 would drop a
    healthy link's setpoints whenever Zenoh's sending thread is 2 periods
    behind on a loaded machine. Smaller or larger values from the user's
    Zenoh config file are kept.
    """
    cap = wait_before_drop_us(period_ns)
    current = _config_int(conf, WAIT_BEFORE_DROP_KEY, cap + 1)
    if current > cap:
        conf.insert_json5(WAIT_BEFORE_DROP_KEY, str(cap))
        current = cap
    if _config_int(conf, REAL_TIME_QUEUE_KEY, REAL_TIME_QUEUE_BATCHES) < REAL_TIME_QUEUE_BATCHES:
        conf.insert_json5(REAL_TIME_QUEUE_KEY, str(REAL_TIME_QUEUE_BATCHES))
    return current


def apply_zenoh_runtime(z: ZenohConfig) -> str:
    """Export ``zenoh.runtime`` as ``ZENOH_RUNTIME`` for this process (and the processes it spawns)
    before its first Zenoh session; returns what Zenoh's threads run with, for the log.

    A ``ZENOH_RUNTIME`` already in the environment wins (the operator's own tuning).
    """
    current = os.environ.get(ZENOH_RUNTIME_ENV)
    if current is not None and current != SHARED_RUNTIME:
        return f"{ZENOH_RUNTIME_ENV}={current} from the environment (zenoh.runtime ignored)"
    if z.runtime == "shared":
        os.environ[ZENOH_RUNTIME_ENV] = SHARED_RUNTIME
        return f"zenoh.runtime shared ({ZENOH_RUNTIME_ENV}={SHARED_RUNTIME})"
    os.environ.pop(ZENOH_RUNTIME_ENV, None)
    return "zenoh.runtime zenoh (Zenoh's default thread pools)"


def _config_int(conf: Any, key: str, default: int) -> int:
    try:
        return int(json.loads(conf.get_json(key)))
    except Exception:  # not readable: treat as unset
        return default


def open_session(
    z: ZenohConfig,
    period_ns: int,
    notifier: Notifier,
    stop_requested: Callable[[float], bool],
) -> Any:
    """Open the daemon's Zenoh session.

    A ``client`` waits for its router, retrying every second until it answers
    or ``stop_requested(1.0)`` (which waits up to that long [s]) says stop:
    then None. Every other failure (port in use, bad endpoint) raises TjdError.
    """
    log.info("Zenoh threads: %s", apply_zenoh_runtime(z))
    waited = 0
    while True:
        try:
            conf = z.to_zenoh()
            tune_zenoh_config(conf, period_ns)
            return zenoh.open(conf)
        except ConfigError:
            raise
        except Exception as exc:  # zenoh.ZError
            if z.mode != "client" or "connect" not in str(exc).lower():
                raise TjdError(
                    f"cannot open the Zenoh session (mode {z.mode}, listen {list(z.listen)}, "
                    f"connect {list(z.connect)}): {open_failure_text(exc)}"
                ) from exc
            if waited % 10 == 0:
                log.warning(
                    "no Zenoh router reachable at %s yet; retrying every second", list(z.connect)
                )
            waited += 1
            notifier.status(f"waiting for a Zenoh router at {', '.join(z.connect)}")
        if stop_requested(1.0):
            return None


class Outlets:
    """The daemon's publishers on ``<prefix>/solution``, ``/setpoint`` and ``/status``."""

    def __init__(self, session: Any, prefix: str) -> None:
        self.solution = session.declare_publisher(
            f"{prefix}/solution", encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.setpoint = session.declare_publisher(
            f"{prefix}/setpoint",
            encoding=JSON,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.status = session.declare_publisher(
            f"{prefix}/status", encoding=JSON, congestion_control=zenoh.CongestionControl.DROP
        )
        self._open = True

    def put_solution(self, body: str) -> None:
        """Publish a Solution; a failure is logged, never raised (the task is answered)."""
        if not self._open:
            return
        try:
            self.solution.put(body)
        except Exception as exc:
            log.error("cannot publish a solution: %s", exc)

    def put_status(self, body: str) -> None:
        """Publish a Status (raises what Zenoh raises)."""
        if self._open:
            self.status.put(body)

    def close(self) -> None:
        """Undeclare the publishers (idempotent)."""
        if not self._open:
            return
        self._open = False
        for pub in (self.setpoint, self.solution, self.status):
            quiet(pub.undeclare)


def declare_intake(
    session: Any, prefix: str, on_task: Callable[[Any], None], on_query: Callable[[Any], None]
) -> list[Any]:
    """The ``<prefix>/task`` subscriber and the ``<prefix>/plan`` queryable, in that order."""
    return [
        session.declare_subscriber(f"{prefix}/task", on_task),
        session.declare_queryable(f"{prefix}/plan", on_query),
    ]


def declare_token(session: Any, prefix: str) -> Any:
    """The ``<prefix>/alive`` liveliness token: declare it last (see the module doc)."""
    return session.liveliness().declare_token(f"{prefix}/alive")


def is_delete(sample: Any) -> bool:
    """True for a DELETE sample (it carries no payload)."""
    try:
        return sample.kind == zenoh.SampleKind.DELETE
    except Exception:
        return False
