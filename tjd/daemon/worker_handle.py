"""One planner worker process as the daemon sees it: spawned, fed through its pipe, ended.

What runs inside the process is :mod:`tjd.daemon.worker_main`; the pool that
owns the handles is :mod:`tjd.daemon.workers`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from .pool_timing import Build
from .worker_main import worker_main

__all__ = ["WorkerHandle"]

_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
#: Thread-count variables of the BLAS libraries, set to 1 for every worker.
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass
class WorkerHandle:
    """One worker process and what it is doing (the pool's dispatcher thread only).

    ``job`` is the pool's job the worker holds (one at most), None when idle;
    ``pinged``: a ping is out, not yet answered; ``build``: between jobs, the
    worker builds solvers a plan could not wait for (no job for it meanwhile),
    None when it does not.
    """

    proc: Any  # multiprocessing.Process (spawn context)
    conn: Connection
    spawned_s: float
    ready: bool = False
    pid: int | None = None
    job: Any = None
    pinged: bool = False
    build: Build | None = None

    @property
    def available(self) -> bool:
        """Ready for a job: started, no job, no ping out, not building."""
        return self.ready and self.job is None and not self.pinged and self.build is None

    @classmethod
    def spawn(cls, ctx: Any, job_fn: Callable[..., Any], free_knots: int = 0) -> WorkerHandle:
        """Start a worker process running ``job_fn`` for each job (``ctx``: a spawn context),
        its solvers warmed up for ``free_knots`` per gap too (:func:`~tjd.core.warm_up.warm_up`)."""
        # One BLAS thread per worker: OpenBLAS threads busy-wait, and on a small
        # machine they would compete with the setpoint loop. Spawned children
        # inherit the environment; users may still override these variables.
        for var in _BLAS_THREADS:
            os.environ.setdefault(var, "1")
        parent, child = ctx.Pipe(duplex=True)
        proc = ctx.Process(
            target=worker_main, args=(child, job_fn, free_knots), name="tjd-planner", daemon=True
        )
        proc.start()
        child.close()
        return cls(proc, parent, time.monotonic())

    def cpu_seconds(self) -> float | None:
        """CPU time [s] the process has used (user + system), None where it cannot be read."""
        if self.pid is None:
            return None
        try:
            with open(f"/proc/{self.pid}/stat", "rb") as f:
                # the command name (field 2) may hold spaces: count fields after its ')'
                fields = f.read().rsplit(b")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS
        except (OSError, IndexError, ValueError):
            return None

    def how_it_ended(self) -> str:
        """``killed by signal 9`` or ``exit code 1`` (after the process has ended)."""
        code = self.proc.exitcode
        if isinstance(code, int) and code < 0:
            return f"killed by signal {-code}"
        return f"exit code {code}"

    def stop(self, *, graceful: bool) -> None:
        """End the process: ask it (graceful), then terminate, then kill; close its pipe."""
        proc = self.proc
        try:
            if graceful and proc.is_alive():
                try:
                    self.conn.send(None)
                except Exception:
                    pass
                proc.join(timeout=0.5)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=1.0)
        except Exception:
            pass
        for close in (self.conn.close, proc.close):
            try:
                close()
            except Exception:
                pass
