"""CasADi plumbing shared by the built solvers: zero-copy calls, the iteration callback,
a quiet stdout and stderr without the LDL's zero-pivot warnings."""

from __future__ import annotations

import io
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from typing import TextIO

import casadi as ca
import numpy as np

__all__ = [
    "RECENT_ITERATES",
    "Buffered",
    "IterationWatch",
    "silent_stdout",
    "without_ldl_warnings",
]

#: Iterates kept for a run the budget cuts short.
RECENT_ITERATES = 4


class Buffered:
    """A CasADi Function evaluated in place: numpy arrays bound to its inputs and outputs.

    An ordinary call converts every numpy argument element by element and
    builds a DM for every result (13 ms instead of 2.6 ms for the interior
    point's KKT Function at N = 7, M = 200; 30 instead of 3 us for a small
    one). ``inputs`` names the inputs that are bound, in call order (default:
    all); the others stay unset, which CasADi reads as their defaults.
    ``bind``: arrays to use as those inputs (float64, contiguous, of their
    sizes), e.g. another Function's results, so that one Function feeds the
    next without a copy; by default new zero arrays. ``results``: the same
    for the outputs.
    """

    def __init__(
        self,
        function: ca.Function,
        shared_first: bool = False,
        inputs: Sequence[str] | None = None,
        bind: Sequence[np.ndarray] | None = None,
        results: Sequence[np.ndarray] | None = None,
    ) -> None:
        self.function, self.shared_first = function, shared_first
        names = function.name_in() if inputs is None else list(inputs)
        slots = [function.index_in(name) for name in names]
        sizes = [function.nnz_in(i) for i in slots]
        self.args = _arrays(function, "input", sizes, bind)
        sizes = [function.nnz_out(i) for i in range(function.n_out())]
        self.res = _arrays(function, "output", sizes, results)
        self._slots = slots
        self._views = [memoryview(a) for a in self.args], [memoryview(r) for r in self.res]
        self._bind()

    def _bind(self) -> None:
        self._buffer, self._trigger = self.function.buffer()
        arg_views, res_views = self._views
        for i, view in zip(self._slots, arg_views, strict=True):
            self._buffer.set_arg(i, view)
        for i, view in enumerate(res_views):
            self._buffer.set_res(i, view)

    def renewed(self, function: ca.Function) -> Buffered:
        """The same arrays bound to ``function``, a Function of this one's signature (a
        memory of its own), without looking the signature up again."""
        new = object.__new__(Buffered)
        new.function, new.shared_first = function, self.shared_first
        new.args, new.res, new._slots, new._views = self.args, self.res, self._slots, self._views
        new._bind()
        return new

    def __call__(self, *args: np.ndarray | float) -> list[np.ndarray]:
        """Evaluate at ``args``; returns copies of the results, except the first
        when ``shared_first`` (a view the next call overwrites: the KKT matrix,
        3 MB at N = 7, M = 1000, used once per iteration)."""
        self.evaluate(*args)
        first = self.res[0] if self.shared_first else self.res[0].copy()
        return [first] + [r.copy() for r in self.res[1:]]

    def evaluate(self, *args: np.ndarray | float) -> int:
        """Evaluate at ``args`` into :attr:`res` (overwritten by the next call); the
        Function's return code (0: success)."""
        for slot, a in zip(self.args, args, strict=True):
            slot[:] = a
        return self.trigger()

    def trigger(self) -> int:
        """Evaluate at the bound inputs as they are now; the return code (0: success)."""
        self._trigger()
        return int(self._buffer.ret())


def _arrays(
    function: ca.Function, what: str, sizes: list[int], given: Sequence[np.ndarray] | None
) -> list[np.ndarray]:
    if given is None:
        return [np.zeros(size) for size in sizes]
    for i, (a, size) in enumerate(zip(given, sizes, strict=True)):
        if a.dtype != np.float64 or a.size != size or not a.flags.c_contiguous:
            raise ValueError(f"{function.name()}: {what} {i} needs {size} contiguous floats")
    return list(given)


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

    def stop_unless(self, seconds: float) -> bool:
        """Whether the budget stopped the solve, or ``seconds`` more would end past the
        deadline (which then counts as hit: :mod:`.continuation`'s second stage)."""
        if not self.deadline_hit and self.deadline is not None:
            self.deadline_hit = self.clock() + seconds > self.deadline
        return self.deadline_hit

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


_stdout_lock = (
    threading.RLock()
)  # re-entrant: a solve builds a new qpOASES inside its own quiet block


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
