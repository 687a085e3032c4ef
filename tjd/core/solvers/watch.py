"""CasADi plumbing shared by the built solvers: the iteration callback and a quiet stdout."""

from __future__ import annotations

import io
import threading
import time
from collections import deque
from collections.abc import Callable
from contextlib import contextmanager, redirect_stdout

import casadi as ca
import numpy as np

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
        self.recent: deque[np.ndarray] = deque(maxlen=RECENT_ITERATES)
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

    def has_eval_buffer(self) -> bool:
        # Raw buffers instead of one DM per input and call: about a tenth of
        # the cost per iteration (docs/solver.md).
        return True

    def eval_buffer(self, arg, res) -> int:
        self.iterations += 1
        # The iterate x, copied: CasADi reuses the buffer.
        self.recent.append(np.frombuffer(arg[0], dtype=np.float64).copy())
        now = self.clock()
        # Stop when the next iteration, as long as the last one, would end
        # past the deadline: the answer comes back within the budget.
        step, self._last_tick = now - self._last_tick, now
        stop = self.deadline is not None and now + step > self.deadline
        if stop:
            self.deadline_hit = True
        np.frombuffer(res[0], dtype=np.float64)[0] = 1.0 if stop else 0.0
        return 0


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
