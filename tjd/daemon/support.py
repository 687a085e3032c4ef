"""Helpers of the daemon (split from :mod:`tjd.daemon.service`): wire JSON, task decoding,
payload peeks, and stand-ins for the sd_notify pieces when they cannot load."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

from ..core.task import Task, TaskDefaults
from ..errors import InputError
from .worker_main import error_solution

__all__ = ["decode_task", "dumps", "tjd_version"]

log = logging.getLogger("tjd.daemon")


def dumps(message: Any) -> str:
    """Compact JSON for the wire."""
    return json.dumps(message, separators=(",", ":"))


def tjd_version() -> str:
    from .. import __version__

    return __version__


def _task_id_of(obj: Any) -> str | None:
    if isinstance(obj, Mapping):
        tid = obj.get("id")
        if isinstance(tid, str) and 1 <= len(tid) <= 256:
            return tid
    return None


def decode_task(
    payload: bytes, defaults: TaskDefaults, max_bytes: int
) -> tuple[Any, Task | None, dict[str, Any] | None]:
    """Decode and validate a task payload (the same rules as ``tjd.core.planner.plan_payload``).

    Returns ``(decoded_object_or_None, task_or_None, rejected_solution_or_None)``:
    exactly one of task / rejected solution is set. ``decoded`` is None when the
    bytes were not JSON at all (those go to ``/tjd/rejected`` in recordings).
    """
    from ..core.planner import decode_payload

    try:
        obj = decode_payload(payload, max_bytes)
    except InputError as exc:
        return None, None, error_solution(None, exc.code, exc.message, exc.path)
    try:
        task = Task.from_dict(obj, defaults)
    except InputError as exc:
        return obj, None, error_solution(_task_id_of(obj), exc.code, exc.message, exc.path)
    except Exception as exc:  # a validator bug must not stop the daemon
        log.exception("task validation failed")
        return (
            obj,
            None,
            error_solution(
                _task_id_of(obj),
                "internal",
                f"task validation failed: {type(exc).__name__}: {exc}",
                "",
            ),
        )
    return obj, task, None


def _env_seconds(name: str) -> float:
    """A non-negative number of seconds from the environment; 0 when unset or unreadable."""
    try:
        return max(0.0, float(os.environ.get(name, "0") or 0))
    except ValueError:
        return 0.0


def _is_delete(sample: Any) -> bool:
    try:
        import zenoh

        return sample.kind == zenoh.SampleKind.DELETE
    except Exception:
        return False


def _try_decode(payload: bytes) -> Any:
    """The decoded JSON value, or None when the bytes are not JSON (the worker says why)."""
    try:
        return json.loads(payload)
    except (ValueError, RecursionError):
        return None


def _budget_of(decoded: Any, defaults: TaskDefaults) -> float:
    """The budget [ms] a plan query asks for, for the overrun guard (no validation: the worker validates)."""
    if isinstance(decoded, dict):
        b = decoded.get("budget_ms", defaults.budget_ms)
        if (
            isinstance(b, (int, float))
            and not isinstance(b, bool)
            and 0 < b <= defaults.max_budget_ms
        ):
            return float(b)
    return float(defaults.max_budget_ms)


def _quiet(fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as exc:
        log.debug("ignored during shutdown: %r", exc)


class _NullNotifier:
    enabled = False
    watchdog_interval_s = None

    def ready(self, status: str | None = None) -> bool:
        return False

    def status(self, text: str) -> bool:
        return False

    def watchdog(self) -> bool:
        return False

    def reloading(self) -> bool:
        return False

    def stopping(self) -> bool:
        return False

    def close(self) -> None:
        pass


class _SimpleGate:
    """Fallback for tjd.daemon.sdnotify.WatchdogGate (same interface, monotonic seconds)."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}

    def register(self, name: str, now_s: float | None = None) -> None:
        self._last[name] = time.monotonic() if now_s is None else now_s

    def beat(self, name: str, now_s: float | None = None) -> None:
        self._last[name] = time.monotonic() if now_s is None else now_s

    def stale(self, now_s: float | None = None, max_age_s: float = 1.0) -> list[str]:
        now = time.monotonic() if now_s is None else now_s
        return sorted(n for n, t in self._last.items() if now - t > max_age_s)


def _make_gate() -> Any:
    try:
        from .sdnotify import WatchdogGate

        return WatchdogGate()
    except Exception:
        return _SimpleGate()


def _make_notifier() -> Any:
    try:
        from .sdnotify import Notifier

        # Unset the variables so planner workers do not inherit NOTIFY_SOCKET.
        return Notifier.from_env(unset_environment=True)
    except Exception:
        return _NullNotifier()
