"""Helpers for the integration tests: real `tjd run` processes on loopback ports."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tjd.client import Client

ROOT = Path(__file__).resolve().parents[2]
RATE_HZ = 500
PERIOD_NS = 2_000_000


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def quick_task(task_id: str, waypoints: Sequence[Sequence[float]], **extra: Any) -> dict[str, Any]:
    """A 2-joint task with large limits: well under a second of motion.

    Its budget is one no solve runs out of, however loaded the machine (a budget
    is a cap, not a wait): what a test asserts must not depend on speed.
    """
    task: dict[str, Any] = {
        "id": task_id,
        "joints": ["j1", "j2"],
        "waypoints": [list(map(float, w)) for w in waypoints],
        "limits": {
            "velocity": [100.0, 100.0],
            "acceleration": [500.0, 500.0],
            "jerk": [5000.0, 5000.0],
            "position_min": [-90.0, -90.0],
            "position_max": [90.0, 90.0],
        },
        "weights": {"time": 1.0, "jerk": 0.0001},
        "budget_ms": 2000,
    }
    task.update(extra)
    return task


class DaemonProcess:
    """`python -m tjd run` on a free loopback port; SIGTERM + kill on close."""

    #: Start the daemon as the leader of a new session (its own process group).
    own_session = False

    def __init__(
        self,
        tmp: Path,
        *,
        robot: str = "arm",
        sets: Sequence[str] = (),
        port: int | None = None,
        zenoh_sets: Sequence[str] | None = None,
        args: Sequence[str] = (),
        env: dict[str, str] | None = None,
    ) -> None:
        self.port = port or free_port()
        self.robot = robot
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.recdir = tmp / f"rec-{robot}-{self.port}"
        self.log_path = tmp / f"daemon-{robot}-{self.port}.log"
        zs = list(zenoh_sets) if zenoh_sets is not None else [f"zenoh.listen=[{self.endpoint}]"]
        self.cmd = [
            sys.executable,
            "-m",
            "tjd",
            "run",
            *args,
            *[a for s in zs for a in ("--set", s)],
            "--set",
            f"recording.dir={self.recdir}",
            "--set",
            f"robot={robot}",
            "--set",
            f"stream.rate_hz={RATE_HZ}",
            # The default (auto) spawns a publisher process wherever SCHED_FIFO is
            # permitted (root): a process and ~15 % of a core more per daemon, which a
            # suite on a loaded 2-core machine cannot spare. Tests of the process
            # and of auto set it themselves (test_publisher_process, test_realtime).
            "--set",
            "stream.publisher=thread",
            *[a for s in sets for a in ("--set", s)],
        ]
        extra_env = env or {}
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.pop("NOTIFY_SOCKET", None)
        env.update(extra_env)
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - the daemon writes it until close()
        self.proc = subprocess.Popen(
            self.cmd,
            cwd=str(ROOT),
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=self.own_session,
        )

    def wait_listening(self, timeout_s: float = 30.0) -> None:
        """Until the daemon's TCP endpoint accepts connections (a Zenoh client fails at once
        otherwise)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.proc.returncode}: {self.log()}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"daemon not listening on {self.port}: {self.log()}")

    def client(self, **kwargs: Any) -> Client:
        self.wait_listening()
        return Client(self.endpoint, robot=self.robot, **kwargs)

    def wait_ready(self, client: Client, timeout_s: float = 30.0) -> None:
        if not client.wait_alive(timeout_s):
            raise RuntimeError(f"daemon did not come up: {self.log()}")
        # The liveliness token is declared before the queryable; wait for the queryable too.
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.proc.returncode}: {self.log()}")
            try:
                client.plan(b"x", timeout_s=1.0)
                return
            except Exception:
                time.sleep(0.05)
        raise RuntimeError(f"daemon queryable not reachable: {self.log()}")

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-4000:]
        except OSError:
            return ""

    def terminate(self, timeout_s: float = 5.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode

    def close(self) -> None:
        self.terminate()


def live_processes() -> Iterator[tuple[int, list[bytes]]]:
    """Every process as (pid, the fields of ``/proc/<pid>/stat`` after its name): fields[0]
    is the state, fields[1] the parent pid, fields[2] the process group."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                yield int(pid), f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue  # gone meanwhile


class GroupDaemon(DaemonProcess):
    """A :class:`DaemonProcess` started as the leader of a new session (own process group).

    The planner workers are spawned children of the daemon: only a signal to
    the whole group reaches them when the daemon is killed with SIGKILL.
    """

    own_session = True

    def __init__(self, tmp: Path, **kwargs: Any) -> None:
        super().__init__(tmp, **kwargs)
        self.pgid = self.proc.pid  # session leader: pgid == pid

    def kill_group(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the daemon and all its workers; reap the daemon."""
        try:
            os.killpg(self.pgid, sig)
        except ProcessLookupError:
            pass
        if sig == signal.SIGKILL:
            self.proc.wait(10)

    def group_alive(self) -> bool:
        """True while any process of the daemon's group exists (zombies excluded)."""
        return any(
            int(fields[2]) == self.pgid and fields[0] != b"Z" for _, fields in live_processes()
        )

    def close(self) -> None:
        self.terminate()
        # Whatever survived a clean stop (a wedged worker): kill it. Only while the group
        # has members: Linux does not reuse a pid as long as a group of that id exists.
        if self.group_alive():
            self.kill_group(signal.SIGKILL)
        deadline = time.monotonic() + 5.0
        while self.group_alive() and time.monotonic() < deadline:
            time.sleep(0.05)


@contextlib.contextmanager
def serving(daemon: DaemonProcess) -> Iterator[tuple[DaemonProcess, Client]]:
    """``daemon`` and a client once it serves (for a module-scoped fixture: tests that need
    no daemon of their own share one); both closed afterwards."""
    client: Client | None = None
    try:
        client = daemon.client()
        daemon.wait_ready(client)
        yield daemon, client
    finally:
        if client is not None:
            client.close()
        daemon.close()


def wait_recording_synced_after(client: Client, after_ns: int, timeout_s: float = 60.0) -> int:
    """The first Status ``recording_synced_ns`` later than ``after_ns`` (wall clock [ns]):
    everything recorded before it is on disk, whatever a crash does next."""
    deadline = time.monotonic() + timeout_s
    seen = None
    with client.subscribe_status() as statuses:
        while time.monotonic() < deadline:
            try:
                st = statuses.get(max(0.01, deadline - time.monotonic()))
            except Exception:
                break
            seen = st.get("recording_synced_ns")
            if isinstance(seen, int) and seen > after_ns:
                return seen
    raise AssertionError(f"the recording did not sync after {after_ns} ns (last said {seen})")


def current_position(client: Client, timeout_s: float = 3.0) -> list[float] | None:
    """The daemon's commanded position from its next setpoint (None if it is silent)."""
    with client.subscribe_setpoints() as sub:
        try:
            return sub.get(timeout_s)["position"]
        except Exception:
            return None


def wait_idle(client: Client, timeout_s: float = 10.0) -> dict[str, Any]:
    """Wait for a hold setpoint (task_id null) and return it."""
    deadline = time.monotonic() + timeout_s
    with client.subscribe_setpoints() as sub:
        while time.monotonic() < deadline:
            sp = sub.get(max(0.01, deadline - time.monotonic()))
            if sp["task_id"] is None:
                return sp
    raise AssertionError("daemon did not become idle")


def collect_until_idle(
    sub: Any, task_ids: set[str], timeout_s: float = 10.0, extra_idle: int = 10
) -> list[dict[str, Any]]:
    """Collect setpoints until all of ``task_ids`` ran and ``extra_idle`` hold samples followed."""
    out: list[dict[str, Any]] = []
    seen: set[str] = set()
    idle_after = 0
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sp = sub.get(max(0.01, deadline - time.monotonic()))
        out.append(sp)
        if sp["task_id"] is not None:
            seen.add(sp["task_id"])
            idle_after = 0
        elif task_ids <= seen:
            idle_after += 1
            if idle_after >= extra_idle:
                return out
    raise AssertionError(f"tasks {task_ids - seen} did not run within {timeout_s} s (saw {seen})")


def trajectory_of(solution: dict[str, Any]):
    from tjd.core.solution import Solution

    return Solution.from_dict(solution).trajectory()


def check_values(setpoints: list[dict[str, Any]], solution: dict[str, Any]) -> int:
    """Setpoints of the solution's task equal its trajectory at t (1e-9); returns how many."""
    traj = trajectory_of(solution)
    start = solution["start_stamp_ns"]
    mine = [sp for sp in setpoints if sp["task_id"] == solution["task_id"]]
    for sp in mine:
        t = (sp["stamp_ns"] - start) / 1e9
        assert sp["t"] == pytest.approx(t, abs=1e-12)
        p, v, a = traj.evaluate(sp["t"])
        np.testing.assert_allclose(sp["position"], p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sp["velocity"], v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sp["acceleration"], a, rtol=0, atol=1e-9)
    return len(mine)


def dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"))


# --------------------------------------------------------------------------- motion checks
# (shared by test_daemon.py and test_daemon_replace.py)

VMAX, AMAX, JMAX = 100.0, 500.0, 5000.0  # quick_task's limits


def go_to(client: Client, target: list[float], task_id: str) -> dict[str, Any]:
    """Move (queue mode) from wherever the daemon is to ``target`` and wait for the hold."""
    pos = current_position(client, timeout_s=1.0)
    if pos is None:  # nothing known yet: the first task defines the position
        start = [target[0] + 1.0, target[1]]
    else:
        start = wait_idle(client)["position"]
        if np.allclose(start, target):
            return {}
    sol = client.execute(quick_task(task_id, [start, target]), timeout_s=10)
    assert sol["status"] in ("optimal", "feasible"), sol
    wait_idle(client)
    return sol


def assert_continuous_and_within_limits(setpoints: list[dict[str, Any]]) -> None:
    """No setpoint over quick_task's velocity and acceleration limits, and no step between two
    setpoints more than those limits (and the jerk limit) allow in one period."""
    dt = PERIOD_NS / 1e9
    p = np.array([sp["position"] for sp in setpoints])
    v = np.array([sp["velocity"] for sp in setpoints])
    a = np.array([sp["acceleration"] for sp in setpoints])
    tol = 1e-6
    assert np.abs(v).max() <= VMAX + tol and np.abs(a).max() <= AMAX + tol
    assert np.abs(np.diff(p, axis=0)).max() <= VMAX * dt + tol
    assert np.abs(np.diff(v, axis=0)).max() <= AMAX * dt + tol
    assert np.abs(np.diff(a, axis=0)).max() <= JMAX * dt + tol


def missed_hand_over(sol: dict[str, Any]) -> bool:
    """A replace whose re-plan was ready only after its hand-over (a slow machine): the
    contract's answer is busy and the motion continues unchanged, so asking again is fair."""
    return (
        sol["status"] == "rejected"
        and sol["error"]["code"] == "busy"
        and "hand-over" in sol["error"]["message"]
    )


# --------------------------------------------------------------------------- fixtures
# (registered for all tests by tests/conftest.py's pytest_plugins: a conftest.py here
# would clash with tests/conftest.py, both imported as the module `conftest`)


@pytest.fixture(scope="module")
def tmp_module(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("tjd-int")


@pytest.fixture
def start_daemon(tmp_path: Path) -> Iterator[Any]:
    """Factory: start_daemon(**kwargs) -> (DaemonProcess, Client); everything closed afterwards."""
    made: list[tuple[DaemonProcess, Client]] = []

    def start(**kwargs: Any) -> tuple[DaemonProcess, Client]:
        d = DaemonProcess(tmp_path, **kwargs)
        try:
            c = d.client()
        except Exception:
            d.close()
            raise
        made.append((d, c))
        d.wait_ready(c)
        return d, c

    yield start
    for d, c in made:
        c.close()
        d.close()


@pytest.fixture
def daemon_factory(tmp_path: Path) -> Iterator[Callable[..., tuple[GroupDaemon, Client]]]:
    """Factory: ``daemon_factory(**DaemonProcess kwargs) -> (GroupDaemon, Client)``.

    Pass ``ready=False`` to get the daemon before any client connects (the
    client is then None). Everything is closed and killed afterwards.
    """
    daemons: list[GroupDaemon] = []
    clients: list[Client] = []

    def start(*, ready: bool = True, **kwargs: Any) -> tuple[GroupDaemon, Client | None]:
        d = GroupDaemon(tmp_path, **kwargs)
        daemons.append(d)
        if not ready:
            return d, None
        c = d.client()
        clients.append(c)
        d.wait_ready(c)
        return d, c

    yield start  # type: ignore[misc]
    for c in clients:
        c.close()
    for d in daemons:
        d.close()
