"""A small Python client for a running tjd daemon (used by ``tjd send`` and the tests).

::

    with Client("tcp/127.0.0.1:7447", robot="arm") as c:
        c.wait_alive(5.0)
        solution = c.plan(task, timeout_s=5.0)       # <prefix>/plan, nothing executes
        solution = c.execute(task, timeout_s=10.0)   # <prefix>/task, waits for its Solution
        with c.subscribe_setpoints() as sub:
            for sp in sub.iter(timeout_s=1.0): ...

Sessions are Zenoh ``client`` (default) or ``peer`` mode connected to the
given endpoint(s), multicast scouting off.
"""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from .endpoints import endpoint_problem, zenoh_error_text
from .errors import ErrorCode, InputError, TjdError

__all__ = ["Client", "ClientError", "Subscription", "UnreachableError"]


class ClientError(TjdError):
    """No daemon answered, or it answered something unreadable."""


class UnreachableError(ClientError):
    """No Zenoh peer or router accepted a connection at any of the endpoints given
    (none listens there, or it refused our credentials)."""

    def __init__(self, endpoints: Sequence[str], detail: str) -> None:
        super().__init__(
            f"cannot open a Zenoh session to {', '.join(endpoints)}: "
            f"no peer or router accepted it ({detail})"
        )
        self.endpoints = list(endpoints)


def _decoded(raw: bytes) -> Any:
    """``raw`` as JSON, or None when it is not JSON."""
    try:
        return json.loads(raw)
    except ValueError:
        return None


def _dumps(message: Any) -> str:
    return json.dumps(message, separators=(",", ":"))


class Subscription:
    """A queue-backed subscription delivering decoded JSON messages.

    Iterate with :meth:`iter` (stops after ``timeout_s`` [s] without a message)
    or :meth:`get`. A context manager; :meth:`close` is safe twice.

    Zenoh's callback only copies the payload into the queue: decoding
    happens in the caller's thread, so a busy caller never holds up Zenoh's
    receive thread (whose backlog would make the publisher drop samples).
    Messages that are not JSON are skipped.
    """

    def __init__(self, session: Any, key: str, maxsize: int = 0) -> None:
        self.key = key
        self._queue: queue.Queue[bytes] = queue.Queue(maxsize)
        self.dropped = 0
        self._sub = session.declare_subscriber(key, self._on_sample)
        self._closed = False

    def _on_sample(self, sample: Any) -> None:
        try:
            self._queue.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            self.dropped += 1

    def get(self, timeout_s: float | None = None) -> dict[str, Any]:
        """Next message; raises ``queue.Empty`` after ``timeout_s`` [s]."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = _decoded(self._queue.get(timeout=left))
            if msg is not None:
                return msg

    def drain(self) -> list[dict[str, Any]]:
        """Everything received so far, without waiting."""
        out = []
        while True:
            try:
                raw = self._queue.get_nowait()
            except queue.Empty:
                return out
            msg = _decoded(raw)
            if msg is not None:
                out.append(msg)

    def settle(self, timeout_s: float = 5.0, quiet_s: float = 0.1) -> bool:
        """Wait until messages flow, then discard what arrived meanwhile.

        A Zenoh subscription takes a moment to propagate; samples published
        while it does may arrive out of step. Call this before relying on an
        unbroken stream (e.g. setpoint ``seq``). Returns False if nothing
        arrived within ``timeout_s`` [s] (e.g. ``stream.idle: silent``).
        """
        try:
            self.get(timeout_s)
        except queue.Empty:
            return False
        time.sleep(quiet_s)
        self.drain()
        return True

    def iter(self, timeout_s: float = 1.0) -> Iterator[dict[str, Any]]:
        """Yield messages until none arrives for ``timeout_s`` [s]."""
        while True:
            try:
                yield self.get(timeout_s)
            except queue.Empty:
                return

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return self.iter()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._sub.undeclare()
        except Exception:
            pass

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Client:
    """Talks to the daemon at key prefix ``tjd/<robot>`` (or ``prefix``).

    ``connect``: one endpoint or a list; ``mode``: ``client`` or ``peer``.
    """

    def __init__(
        self,
        connect: str | Sequence[str] = "tcp/127.0.0.1:7447",
        robot: str = "arm",
        *,
        prefix: str | None = None,
        mode: str = "client",
        config_file: str | None = None,
        connect_timeout_s: float = 0.0,
    ) -> None:
        """``connect_timeout_s`` [s]: keep retrying the endpoint that long (0: fail at once)."""
        import zenoh

        if mode not in ("client", "peer"):
            raise InputError(
                ErrorCode.INVALID_VALUE, f"mode must be 'client' or 'peer', got {mode!r}"
            )
        self.prefix = prefix if prefix is not None else f"tjd/{robot}"
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        for endpoint in endpoints:
            if problem := endpoint_problem(endpoint):
                raise ClientError(f"endpoint {problem}")
        try:
            conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
            conf.insert_json5("mode", json.dumps(mode))
            conf.insert_json5("connect/endpoints", json.dumps(endpoints))
            conf.insert_json5("scouting/multicast/enabled", "false")
            if mode == "peer":
                conf.insert_json5("listen/endpoints", "[]")
            if connect_timeout_s > 0:
                conf.insert_json5("connect/timeout_ms", str(int(connect_timeout_s * 1000)))
        except Exception as exc:  # zenoh.ZError: a config file or endpoint Zenoh refuses
            raise ClientError(
                "Zenoh refuses the client configuration"
                f"{f' in {config_file}' if config_file else ''}: "
                f"{zenoh_error_text(exc)}"
            ) from exc
        self._zenoh = zenoh
        try:
            self.session = zenoh.open(conf)
        except Exception as exc:
            text = zenoh_error_text(exc)
            if "unable to connect" in text.lower():
                raise UnreachableError(endpoints, text) from exc
            raise ClientError(
                f"cannot open a Zenoh session to {', '.join(endpoints)}: {text}"
            ) from exc
        self._closed = False
        self._enc = zenoh.Encoding.APPLICATION_JSON

    # ------------------------------------------------------------------ #

    def wait_alive(self, timeout_s: float = 5.0) -> bool:
        """True once the daemon's liveliness token ``<prefix>/alive`` is seen
        (within ``timeout_s`` [s])."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            try:
                for reply in self.session.liveliness().get(
                    f"{self.prefix}/alive", timeout=min(1.0, remaining)
                ):
                    if reply.ok is not None:
                        return True
            except Exception:
                pass
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))

    def plan(
        self, task: Mapping[str, Any] | str | bytes, timeout_s: float = 10.0
    ) -> dict[str, Any]:
        """Plan only (``<prefix>/plan``): the Solution, accepted or not.

        Raises :class:`ClientError` when nothing answered within ``timeout_s`` [s].
        """
        payload = task if isinstance(task, (str, bytes)) else _dumps(task)
        deadline = time.monotonic() + timeout_s
        while True:
            # A get that no queryable matched ends at once with no reply (a
            # daemon starting up, its declaration still on the way): ask
            # again until the timeout. The daemon answers each query once.
            remaining = deadline - time.monotonic()
            answer = self._plan_once(payload, max(remaining, 0.001))
            if answer is not None or time.monotonic() >= deadline:
                break
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
        if answer is None:
            raise ClientError(f"no daemon answered on {self.prefix}/plan within {timeout_s:g} s")
        return answer

    def _plan_once(self, payload: str | bytes, timeout_s: float) -> dict[str, Any] | None:
        replies = self.session.get(
            f"{self.prefix}/plan", payload=payload, encoding=self._enc, timeout=timeout_s
        )
        for reply in replies:
            sample = reply.ok if reply.ok is not None else reply.err
            if sample is None:
                continue
            data = sample.payload.to_bytes()
            try:
                msg = json.loads(data)
            except ValueError:
                if reply.ok is None:
                    # Zenoh itself answers errors such as a query timeout.
                    why = data.decode("utf-8", "replace")
                    raise ClientError(f"plan query failed: {why}") from None
                raise ClientError(f"unreadable reply: {data[:200]!r}") from None
            if isinstance(msg, dict) and "status" in msg:
                return msg
            raise ClientError(f"unexpected reply: {str(msg)[:200]}")
        return None

    def put_task(self, task: Mapping[str, Any] | str | bytes) -> None:
        """Put a task on ``<prefix>/task`` without waiting."""
        payload = task if isinstance(task, (str, bytes)) else _dumps(task)
        self.session.put(
            f"{self.prefix}/task",
            payload,
            encoding=self._enc,
            congestion_control=self._zenoh.CongestionControl.BLOCK,
        )

    def execute(
        self, task: Mapping[str, Any] | str | bytes, timeout_s: float = 10.0
    ) -> dict[str, Any]:
        """Put ``task`` on ``<prefix>/task`` and wait for its Solution on ``<prefix>/solution``.

        The Solution is matched by ``task_id`` (the task's ``id``). Raises
        :class:`ClientError` after ``timeout_s`` [s].
        """
        task_id: Any = None
        if isinstance(task, Mapping):
            task_id = task.get("id")
        else:
            try:
                obj = json.loads(task)
                task_id = obj.get("id") if isinstance(obj, dict) else None
            except ValueError:
                task_id = None
        # Subscribe before putting: the Solution may come back at once.
        with self.subscribe_solutions() as sub:
            self.put_task(task)
            deadline = time.monotonic() + timeout_s
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise ClientError(
                        f"no Solution for task {task_id!r} on {self.prefix}/solution "
                        f"within {timeout_s:g} s"
                    )
                try:
                    msg = sub.get(timeout_s=remaining)
                except queue.Empty:
                    continue
                if msg.get("task_id") == task_id:
                    return msg

    def subscribe_solutions(self, maxsize: int = 0) -> Subscription:
        return Subscription(self.session, f"{self.prefix}/solution", maxsize)

    def subscribe_setpoints(self, maxsize: int = 0) -> Subscription:
        return Subscription(self.session, f"{self.prefix}/setpoint", maxsize)

    def subscribe_status(self, maxsize: int = 0) -> Subscription:
        return Subscription(self.session, f"{self.prefix}/status", maxsize)

    # ------------------------------------------------------------------ #

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.session.close()
        except Exception:
            pass

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
