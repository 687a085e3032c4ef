"""The tjd daemon (``tjd run``): Zenoh intake, planning in workers, fixed-rate setpoints.

Modules:

- :mod:`~tjd.daemon.service` — the :class:`Daemon`: starts the parts in order,
  serves signals (queued by the handlers, :mod:`~tjd.daemon.signals`),
  reloads on SIGHUP, stops the parts in order;
- :mod:`~tjd.daemon.transport` — the Zenoh session, its publishers and intake;
- :mod:`~tjd.daemon.zenoh_in` — the Zenoh callbacks (tasks enqueued, plan
  queries handed to the workers); :mod:`~tjd.daemon.intake` — size and
  encoding checks before a payload is used;
- :mod:`~tjd.daemon.pipeline` — tasks in arrival order: decoded, planned,
  committed to the timeline, answered; :mod:`~tjd.daemon.journal` — what is
  recorded of each;
- :mod:`~tjd.daemon.workers` — spawned planner processes, priorities, overrun guard,
  build watchdog; :mod:`~tjd.daemon.pool_healing` healing (a dead, runaway or
  hung worker's job answered ``internal``, a new worker started);
  :mod:`~tjd.daemon.pool_timing` the guards' and admission's arithmetic;
  :mod:`~tjd.daemon.worker_handle` one process as the pool sees it,
  :mod:`~tjd.daemon.worker_main` what runs inside it (and the solver builds
  a plan's budget could not pay for, after its answer);
- :mod:`~tjd.daemon.schedule` — the pure absolute-deadline clock (injected clock);
- :mod:`~tjd.daemon.executor` — the pure execution timeline (queue, replace, hold);
- :mod:`~tjd.daemon.stream` — the setpoint loop; :mod:`~tjd.daemon.publisher`
  the dedicated publisher process; :mod:`~tjd.daemon.realtime`, :mod:`~tjd.daemon.links`;
- :mod:`~tjd.daemon.status` — Status, and the stream's health over 5 s
  (:mod:`~tjd.daemon.health`); :mod:`~tjd.daemon.sdnotify` — systemd.

Behaviour worth knowing (details beyond docs/contracts.md):

- Setpoints start once a position is known: before the first task (and with
  ``stream.initial_position`` too, because the joint names are not known yet)
  the daemon publishes nothing. The first sample of a trajectory is ``t = 0``;
  its last one is the first sample with ``t >= duration`` and so carries the
  exact end state; a queued trajectory starts on the next sample.
- ``queue``: the first waypoint is checked against where the robot will be
  (the end of the last queued trajectory, else the held position), within
  ``stream.start_tolerance``; joint names must match too (``/joints``).
- ``replace``: the hand-over is the first sample at or after
  ``now + stream.handover_s``; the task is planned from the commanded state
  there (first waypoint replaced, start velocity/acceleration set) with a
  budget of ``min(budget_ms, time to the hand-over - 5 ms)``. It replaces
  the active trajectory and drops queued ones not yet started (logged). If
  the plan is not ready in time, or its new shape's solver is not built and
  the build does not fit the budget, the Solution is ``rejected``/``busy``; if
  it cannot be made feasible it is ``infeasible``; either way the current
  motion continues. A replace waits for earlier tasks to be committed first.
- ``stream.queue_max`` bounds tasks admitted but not yet executing (being
  planned or queued on the timeline); plan queries have their own bound of
  the same size. Beyond it: ``busy``. A task or query whose expected queue
  wait (every job ahead using its whole budget, every solver build in progress
  its estimate, over the workers) plus its own budget exceeds
  ``planner.max_wait_ms`` is ``busy`` at once too.
- Solutions are published in commit order; an immediate rejection may
  overtake a task that is still being planned.
- Setpoints are published reliably (congestion control ``BLOCK``, express,
  priority real-time): a subscriber that cannot keep up delays the loop
  (counted as lateness) instead of losing samples.
- SIGTERM/SIGINT: every task received but not yet answered (and every plan
  query in flight) gets a ``busy`` Solution ("shutting down") before the
  session closes; exit 0, typically in ~0.1 s.
- Plan queries are recorded like tasks (``/tjd/task`` or ``/tjd/rejected``,
  then ``/tjd/solution``), so replay can re-plan them too.
- ``zenoh.mode: client``: the daemon waits for its router, retrying every
  second (SIGTERM still stops it at once); other Zenoh errors (port in use)
  exit 1 with the reason.
- GC: everything imported at start-up is frozen out of the cyclic collector
  (a full collection took ~15 ms, more than a period).
- ``zenoh.config_file``: see :mod:`tjd.config`.
"""

from __future__ import annotations

__all__ = ["Daemon"]


def __getattr__(name: str):
    # Lazy: importing tjd.daemon.schedule must not pull in Zenoh.
    if name == "Daemon":
        from .service import Daemon

        return Daemon
    raise AttributeError(name)
