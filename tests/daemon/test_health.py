"""Stream lateness over a sliding window (tjd.daemon.health), on injected times."""

from __future__ import annotations

from tjd.daemon.health import MIN_SAMPLES, LateWindow


def test_late_fraction_over_the_last_five_seconds() -> None:
    w = LateWindow(0.01)
    # 10 s at 500 Hz, on time.
    for i in range(101):
        h = w.update(i * 0.1, i * 50, 0)
    assert h.healthy and h.late_fraction == 0.0 and h.cause is None
    assert h.samples == 2500 and abs(h.window_s - 5.0) < 1e-9  # the window, not since start
    # 0.5 s where every sample is late: 250 of 2500 = 10 %.
    for i in range(101, 106):
        h = w.update(i * 0.1, i * 50, (i - 100) * 50)
    assert not h.healthy and abs(h.late_fraction - 0.1) < 1e-9
    assert "250 of 2500 samples (10.0 %)" in h.cause and "stream.max_late_fraction 1 %" in h.cause
    # 5 s later the late burst has left the window.
    for i in range(106, 157):
        h = w.update(i * 0.1, i * 50, 250)
    assert h.healthy and h.late == 0


def test_exactly_at_the_limit_is_healthy_and_few_samples_say_nothing() -> None:
    w = LateWindow(0.01)
    w.update(0.0, 0, 0)
    assert w.update(5.0, 1000, 10).healthy  # 1 % is allowed
    assert not w.update(5.1, 1100, 12).healthy
    idle = LateWindow(0.01)
    idle.update(0.0, 0, 0)
    h = idle.update(5.0, MIN_SAMPLES - 1, MIN_SAMPLES - 1)  # all late, but too few to judge
    assert h.healthy and h.late_fraction == 1.0
    young = LateWindow(0.01)
    young.update(0.0, 0, 0)
    h = young.update(2.0, 1000, 500)  # half late, but only 2 s since the first look: not judged yet
    assert h.healthy and h.window_s == 2.0
