"""CasADi plumbing shared by the built solvers: the iteration callback and a quiet stdout."""

from __future__ import annotations

import io
import threading
import time
from collections import deque
from collections.abc import Callable
from contextlib import contextmanager, redirect_stdout

import casadi as ca

__all__ = ["RECENT_ITERATES", "IterationWatch", "silent_stdout"]

#: Iterates kept for a run the budget cuts short.
RECENT_ITERATES = 4


class IterationWatch(ca.Callback):
    """Called by the solver after every iteration: stops it at the deadline.

    Keeps the latest iterates so that a run cut short still yields its
    last points. Per-solve state (deadline, clock) is set before each call;
    solves of one built solver are serialised by a lock.
    """

    def __init__(self, name: str, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self._dims = {"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": np_}
        self.deadline: float | None = None
        self.clock: Callable[[], float] = time.perf_counter
        self.iterations = 0
        self.recent: deque[ca.DM] = deque(maxlen=RECENT_ITERATES)
        self.deadline_hit = False
        self._last_tick = 0.0
        self.construct(name, {})

    def reset(self, deadline: float | None, clock: Callable[[], float]) -> None:
        self.deadline, self.clock = deadline, clock
        self.iterations, self.deadline_hit = 0, False
        self.recent.clear()
        self._last_tick = clock()

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._dims[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        self.iterations += 1
        self.recent.append(arg[0])  # CasADi DMs; converted only when used
        now = self.clock()
        # Stop when the next iteration, as long as the last one, would end
        # past the deadline: the answer comes back within the budget.
        step, self._last_tick = now - self._last_tick, now
        if self.deadline is not None and now + step > self.deadline:
            self.deadline_hit = True
            return [1]
        return [0]


_stdout_lock = threading.Lock()


@contextmanager
def silent_stdout():
    """Keep qpOASES's banner (printed on every QP set-up) off stdout.

    qpOASES prints its copyright notice from its constructor (when CasADi
    sets up a solver's memory), before any print level applies, and CasADi
    routes that text to Python's ``sys.stdout``; ``tjd plan --json`` and
    pipelines read that stream.
    """
    with _stdout_lock, redirect_stdout(io.StringIO()):
        yield
