"""What the scripts under tools/ share (as zenoh-python's examples/common).

- ``ROOT``, this checkout, put first on ``sys.path`` on import: a script run
  from the checkout uses its ``tjd``, not an installed one;
- loopback endpoints: :func:`free_port`, :func:`loopback_endpoint`;
- ``OK_STATUSES``: a Solution status with a trajectory;
- :func:`table`, :func:`median_ms`, :func:`percentile`: how results are shown;
- /proc readings: :func:`cpu_seconds`, :func:`proc_status_kb`, :func:`group_pids`;
- :class:`DaemonHarness`: ``python -m tjd run`` on a free loopback port in a
  process group of its own, a context manager.

A script imports it after putting its own folder on ``sys.path`` (a script's
folder is there already when it runs; a test that loads it by path needs the
line)::

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import ROOT, table
"""

from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tjd.client import Client  # noqa: E402 - after ROOT is on sys.path
from tjd.core.solution import SolutionStatus  # noqa: E402

__all__ = [
    "LOOPBACK",
    "OK_STATUSES",
    "ROOT",
    "DaemonHarness",
    "cpu_seconds",
    "free_port",
    "group_pids",
    "loopback_endpoint",
    "median_ms",
    "percentile",
    "proc_status_kb",
    "table",
    "wait_ready",
]

LOOPBACK = "127.0.0.1"
#: The statuses of a Solution with a trajectory to execute (as wire strings compare).
OK_STATUSES = tuple(s for s in SolutionStatus if s.ok)
T = TypeVar("T")


# --------------------------------------------------------------------------- loopback


def free_port() -> int:
    """A TCP port on the loopback interface that nothing listens on (now)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int) -> str:
    """The Zenoh endpoint of ``port`` on the loopback interface."""
    return f"tcp/{LOOPBACK}:{port}"


# --------------------------------------------------------------------------- results


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], markdown: bool = True) -> str:
    """An aligned table: a markdown pipe table, or plain columns when ``markdown`` is False."""
    cells = [[str(c) for c in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r: Sequence[str]) -> str:
        padded = [c.ljust(w) for c, w in zip(r, widths, strict=True)]
        return "| " + " | ".join(padded) + " |" if markdown else "  ".join(padded).rstrip()

    rule = (
        "|" + "|".join("-" * (w + 2) for w in widths) + "|"
        if markdown
        else "  ".join("-" * w for w in widths)
    )
    return "\n".join([line(cells[0]), rule] + [line(r) for r in cells[1:]])


def median_ms(fn: Callable[[], T], repeats: int, warm_up: bool = True) -> tuple[float, T]:
    """Median wall time of ``fn()`` in [ms] over ``repeats`` runs (after one untimed warm-up
    unless ``warm_up`` is False) and the last run's result."""
    if warm_up:
        fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), result


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values``, nearest rank; NaN when empty."""
    if not values:
        return float("nan")
    vs = sorted(values)
    return vs[min(len(vs) - 1, max(0, round(q / 100.0 * (len(vs) - 1))))]


# --------------------------------------------------------------------------- /proc


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` in [s] (threads included, children not)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_status_kb(pid: int, key: str) -> int | None:
    """A [kB] line of /proc/<pid>/status (``VmRSS``, ``VmHWM``); None when the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def group_pids(pgid: int) -> list[int]:
    """Live (non-zombie) processes of process group ``pgid``."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != b"Z":
            out.append(int(name))
    return out


# --------------------------------------------------------------------------- the daemon


def wait_ready(client: Client, timeout_s: float = 30.0, *, plan_probe: bool = True) -> None:
    """Until the daemon's liveliness token is seen and (``plan_probe``) its plan queryable
    answers a probe (``b"x"``, answered with an error).

    The token is declared before the queryable: a plan query right after it can go unanswered.
    """
    if not client.wait_alive(timeout_s):
        raise RuntimeError("daemon liveliness token not seen")
    if not plan_probe:
        return
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            client.plan(b"x", timeout_s=1.0)
            return
        except Exception:
            time.sleep(0.05)
    raise RuntimeError("daemon plan queryable not reachable")


class DaemonHarness:
    """``python -m tjd run`` on a free loopback port, in a process group of its own.

    ``config``: written to ``workdir`` as JSON (JSON is YAML) and passed as ``--config``;
    ``sets``: ``--set KEY=VALUE`` after it. The harness itself sets ``zenoh.listen`` (the
    free port) and ``recording.dir`` (``workdir/recordings`` unless ``recdir`` is given).
    ``close()`` (or leaving the ``with`` block) sends SIGTERM (a clean stop: MCAP finished),
    then SIGKILLs whatever is left of the group (planner workers), and returns the exit code.
    """

    def __init__(
        self,
        workdir: Path,
        *,
        sets: Sequence[str] = (),
        config: Mapping[str, Any] | None = None,
        recdir: Path | None = None,
    ) -> None:
        self.port = free_port()
        self.endpoint = loopback_endpoint(self.port)
        self.recdir = recdir or workdir / "recordings"
        self.log_path = workdir / f"daemon-{self.port}.log"
        cmd = [sys.executable, "-m", "tjd", "run"]
        if config is not None:
            config_path = workdir / f"config-{self.port}.json"
            config_path.write_text(json.dumps(config))
            cmd += ["--config", str(config_path)]
        sets = [f"zenoh.listen=[{self.endpoint}]", f"recording.dir={self.recdir}", *sets]
        cmd += [a for s in sets for a in ("--set", s)]
        path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
        env = dict(os.environ, PYTHONPATH=path)
        env.pop("NOTIFY_SOCKET", None)
        self.client: Client | None = None
        self._closed = False
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - the daemon writes it until close()
        self.proc = subprocess.Popen(
            cmd,
            cwd=str(ROOT),
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def wait_listening(self, timeout_s: float = 30.0) -> None:
        """Until the daemon's TCP endpoint accepts connections (a Zenoh client fails at once
        otherwise); raises RuntimeError, with the log's tail, when it exits or times out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.proc.returncode}: {self.log_tail()}")
            try:
                with socket.create_connection((LOOPBACK, self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"daemon not listening on {self.port}: {self.log_tail()}")

    def connect(self, timeout_s: float = 30.0, *, plan_probe: bool = True) -> Client:
        """A :class:`Client` of the ready daemon (``self.client``, closed by :meth:`close`);
        ``plan_probe``: see :func:`wait_ready`."""
        self.wait_listening(timeout_s)
        self.client = Client(self.endpoint)
        try:
            wait_ready(self.client, timeout_s, plan_probe=plan_probe)
        except RuntimeError as exc:
            raise RuntimeError(f"{exc}: {self.log_tail()}") from exc
        return self.client

    def log_tail(self, chars: int = 3000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def close(self) -> int | None:
        """SIGTERM, then SIGKILL to whatever is left of the group; the daemon's exit code."""
        if self._closed:
            return self.proc.returncode
        self._closed = True
        if self.client is not None:
            self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
        # Leftover workers: only while the group has members (a pid is not reused
        # as long as a process group of that id exists).
        if self.proc.poll() is None or group_pids(self.proc.pid):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        self._log.close()
        return self.proc.returncode

    def __enter__(self) -> DaemonHarness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
