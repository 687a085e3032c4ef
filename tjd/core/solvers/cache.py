"""Built solvers, kept per structure; those a plan could not wait for, built between plans.

A structure's solver (CasADi Functions, an IPOPT instance) takes tens of
milliseconds to a second to build (N = 7: M = 200 0.15 s and M = 1000
0.76 s with our interior point, M = 200 with free knots 0.96 s), and a
build cannot be interrupted. A plan whose budget cannot pay for it answers
without it (the closed-form point, feasible by construction) and leaves it
*wanted* here; :meth:`BuiltCache.build_wanted` builds what is wanted when no
plan is running (a daemon worker, after it has sent its answer), so that
the next plan of that shape finds it ready. Not on a thread of its own:
CasADi building one structure while another solves in the same process
crashed (a segmentation fault, N = 7, M = 50 with free knots).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

__all__ = ["BuiltCache"]

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class BuiltCache(Generic[K, V]):
    """The ``size`` most recently used results of ``build(key)``, and the keys wanted."""

    def __init__(self, build: Callable[[K], V], size: int) -> None:
        self._build, self._size = build, size
        self._built: OrderedDict[K, V] = OrderedDict()
        self._wanted: dict[K, None] = {}  # an ordered set
        self._lock = threading.Lock()
        #: The time :meth:`get`'s builds took, in total [s] on the callers' clocks (a plan
        #: tells how much of its budget they took).
        self.build_seconds = 0.0

    def ready(self, key: K) -> bool:
        """Whether ``key`` is built (a :meth:`get` returns at once)."""
        with self._lock:
            return key in self._built

    def get(self, key: K, clock: Callable[[], float] = time.perf_counter) -> V:
        """``key``'s built value: cached, or built now (timed by ``clock``, in [s])."""
        with self._lock:
            if key in self._built:
                self._built.move_to_end(key)
                return self._built[key]
        began = clock()
        value = self._build(key)  # outside the lock: a build takes up to seconds
        took = clock() - began
        with self._lock:
            self.build_seconds += took
            self._built[key] = value
            self._built.move_to_end(key)
            self._wanted.pop(key, None)
            while len(self._built) > self._size:
                self._built.popitem(last=False)
        return value

    def want(self, key: K) -> None:
        """Note ``key`` for :meth:`build_wanted` (unless it is built)."""
        with self._lock:
            if key not in self._built:
                self._wanted[key] = None

    def wanted(self) -> list[K]:
        """The keys noted and not built yet, oldest first."""
        with self._lock:
            return list(self._wanted)

    def build_wanted(self) -> int:
        """Build every wanted key now, oldest first; how many were built."""
        with self._lock:
            keys = list(self._wanted)
            self._wanted.clear()
        for key in keys:
            self.get(key)
        return len(keys)
