"""Is the setpoint stream on time? Lateness over a sliding window, from two counters.

Kept apart from the setpoint loop on purpose: it needs only the loop's
cumulative counters (samples published, deadline misses), so it works the
same whether the loop runs in a thread or in its own process.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass

__all__ = ["MIN_SAMPLES", "WINDOW_S", "LateWindow", "StreamHealth"]

#: Sliding window over which lateness is judged [s].
WINDOW_S = 5.0
#: Fewer samples than this in the window say nothing (idle silent); nor does
#: a window shorter than WINDOW_S (start-up).
MIN_SAMPLES = 100
#: Counter snapshots are kept at most this often [s].
_SNAPSHOT_S = 0.1


@dataclass(frozen=True)
class StreamHealth:
    """The stream over the last ``window_s`` [s]: ``late`` of ``samples`` were deadline misses."""

    samples: int
    late: int
    window_s: float
    max_late_fraction: float

    @property
    def late_fraction(self) -> float:
        return self.late / self.samples if self.samples else 0.0

    @property
    def healthy(self) -> bool:
        # Judged on a full window only: the first seconds after start say too little.
        if self.samples < MIN_SAMPLES or self.window_s < WINDOW_S - 2 * _SNAPSHOT_S:
            return True
        return self.late_fraction <= self.max_late_fraction

    @property
    def cause(self) -> str | None:
        """Why the stream is unhealthy (for the log and Status), None while healthy."""
        if self.healthy:
            return None
        return (
            f"setpoint stream late: {self.late} of {self.samples} samples "
            f"({100 * self.late_fraction:.1f} %) "
            f"missed their deadline over the last {self.window_s:.1f} s (limit "
            "stream.max_late_fraction "
            f"{100 * self.max_late_fraction:g} %)"
        )


class LateWindow:
    """Feed it cumulative (published, misses) counters; it judges the last ``window_s``.
    Thread-safe."""

    def __init__(self, max_late_fraction: float, window_s: float = WINDOW_S) -> None:
        self.max_late_fraction = float(max_late_fraction)
        self.window_s = float(window_s)
        self._snaps: collections.deque[tuple[float, int, int]] = collections.deque()
        self._lock = threading.Lock()

    def update(self, now_s: float, published: int, misses: int) -> StreamHealth:
        """Add a snapshot taken at monotonic ``now_s`` [s]; the health over the window ending
        now."""
        with self._lock:
            snaps = self._snaps
            if not snaps or now_s - snaps[-1][0] >= _SNAPSHOT_S:
                snaps.append((now_s, int(published), int(misses)))
            # Keep one snapshot at or before the window's start as the baseline.
            while len(snaps) > 1 and snaps[1][0] <= now_s - self.window_s:
                snaps.popleft()
            t0, p0, m0 = snaps[0]
        return StreamHealth(
            max(0, int(published) - p0),
            max(0, int(misses) - m0),
            min(self.window_s, now_s - t0),
            self.max_late_fraction,
        )
