"""CasADi plumbing shared by the built solvers: the iteration callback, a quiet stdout and
stderr without the LDL's zero-pivot warnings."""

from __future__ import annotations

import io
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from typing import TextIO

import casadi as ca
import numpy as np

__all__ = ["RECENT_ITERATES", "IterationWatch", "silent_stdout", "without_ldl_warnings"]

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


_stderr_lock = threading.RLock()

#: CasADi's warning when an LDL pivot is zero (linsol_ldl.cpp).
LDL_ZERO_PIVOT = "LDL factorization has zeros in D"


class _WithoutLines(io.TextIOBase):
    """Forwards text to ``target`` line by line, except lines containing ``dropped``."""

    def __init__(self, target: TextIO, dropped: str) -> None:
        self._target, self._dropped, self._line = target, dropped, ""

    def write(self, text: str) -> int:
        self._line += text
        *lines, self._line = self._line.split("\n")
        for line in lines:
            if self._dropped not in line:
                self._target.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        if self._line and self._dropped not in self._line:
            self._target.write(self._line)
        self._line = ""
        self._target.flush()


@contextmanager
def without_ldl_warnings():
    """Keep CasADi's zero-pivot warning of its sparse LDL off stderr; all else passes.

    The interior point factors KKT matrices that are singular by design
    when it tests a step's inertia (a zero pivot is an answer, not a
    fault); CasADi writes each one to Python's ``sys.stderr``, which is the
    daemon workers' journal. CasADi writes a message in pieces, so the
    filter works on whole lines.
    """
    with _stderr_lock:
        stream = _WithoutLines(sys.stderr, LDL_ZERO_PIVOT)
        try:
            with redirect_stderr(stream):
                yield
        finally:
            stream.flush()
