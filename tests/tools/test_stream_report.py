"""tools/_stream_report.py: medians over interleaved runs and the targets judged on them."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parents[2] / "tools"


def _report():
    sys.path.insert(0, str(TOOLS))
    spec = importlib.util.spec_from_file_location("_stream_report", TOOLS / "_stream_report.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(p99: float, misses: float, publisher: str = "thread", **extra) -> dict:
    row = {
        "scenario": "1 kHz, no load",
        "realtime": "auto",
        "publisher": publisher,
        "policy": "SCHED_FIFO",
        "sub_p99_us": p99,
        "daemon_miss_fraction": misses,
        "daemon_p99_us": 100.0,
        "control_p99_us": 80.0,
        "gaps": 0,
        "sub_policy": "SCHED_FIFO",
    }
    row.update(extra)
    return row


def test_median_rows_takes_each_number_over_the_runs_and_ignores_nan() -> None:
    report = _report()
    runs = [
        [_row(400.0, 0.001), _row(900.0, math.nan, "bare")],
        [_row(200.0, 0.003), _row(700.0, math.nan, "bare")],
        [_row(300.0, 0.002), _row(800.0, math.nan, "bare")],
    ]
    rows = report.median_rows(runs)
    assert [r["publisher"] for r in rows] == ["thread", "bare"]
    assert rows[0]["sub_p99_us"] == 300.0 and rows[0]["daemon_miss_fraction"] == 0.002
    assert rows[0]["runs"] == 3 and rows[0]["policy"] == "SCHED_FIFO"
    assert rows[1]["sub_p99_us"] == 800.0 and math.isnan(rows[1]["daemon_miss_fraction"])


def test_verdicts_judge_daemon_rows_only() -> None:
    report = _report()
    rows = [_row(250.0, 0.00005), _row(900.0, math.nan, "bare")]
    lines = report.verdicts(rows, {"auto, thread": 0.02})
    assert any(
        line.startswith("  MET") and "1 kHz, no load [SCHED_FIFO, thread]" in line for line in lines
    )
    assert not any("bare" in line for line in lines)
    assert any("recording every setpoint" in line and "MET" in line for line in lines)
