"""Soak with an independent checker: tools/soak.py, CI-sized, and the checker's own teeth."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from typing import Any

import pytest

from tests.integration._support import ROOT

pytestmark = pytest.mark.integration

SOAK = ROOT / "tools" / "soak.py"


def _load_soak() -> Any:
    spec = importlib.util.spec_from_file_location("tjd_tools_soak", SOAK)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_soak_every_setpoint_checked() -> None:
    proc = subprocess.run(
        [sys.executable, str(SOAK), "--seconds", "8", "--json", "--seed", "7"],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=120,
    )
    out = proc.stdout
    assert proc.returncode == 0, out[-4000:] + proc.stderr[-4000:]
    summary = json.loads(out.strip().splitlines()[-1])
    print("\n".join(out.strip().splitlines()[:-1]))
    assert summary["ok"] and summary["daemon_exit_code"] == 0, summary
    assert summary["seq_gaps"] == 0 and summary["violations"] == {}, summary
    assert summary["setpoints_checked"] >= 0.9 * 500 * 8, summary
    assert summary["tasks_executed"] == summary["tasks_sent"] >= 3, summary
    assert summary["task_boundaries"] >= summary["tasks_sent"], summary
    ok = summary["verdicts"].get("optimal", 0) + summary["verdicts"].get("feasible", 0)
    assert ok == summary["tasks_sent"], summary
    st = summary["daemon_status"]
    assert st["tasks_received"] == summary["tasks_sent"] and st["tasks_rejected"] == 0, st


# --------------------------------------------------------------------------- the checker can fail

PERIOD_NS = 2_000_000
AMP, DUR = 30.0, 1.0  # minimum-jerk moves of 30 units in 1 s: peaks v 56.25, a 173.2, j 1800


def _task(task_id: str, start: float, end: float) -> dict[str, Any]:
    return {
        "id": task_id,
        "joints": ["j1"],
        "waypoints": [[start], [end]],
        "limits": {
            "velocity": [50.0],
            "acceleration": [150.0],
            "jerk": [500.0],
            "position_min": [-100.0],
            "position_max": [100.0],
        },
    }


def _smooth_stream() -> list[dict[str, Any]]:
    """Two minimum-jerk moves back to back (0 -> 30 -> 0), then a hold: a valid stream (rest to
    rest)."""
    dt = PERIOD_NS / 1e9
    n = round(DUR / dt)
    out: list[dict[str, Any]] = []
    seq = 0
    for tid, q0, q1 in (("a", 0.0, AMP), ("b", AMP, 0.0)):
        d = q1 - q0
        for k in range(n + 1):
            x = k / n
            q = q0 + d * (10 * x**3 - 15 * x**4 + 6 * x**5)
            v = d * (30 * x**2 - 60 * x**3 + 30 * x**4) / DUR
            a = d * (60 * x - 180 * x**2 + 120 * x**3) / DUR**2
            out.append(
                {
                    "seq": seq,
                    "stamp_ns": seq * PERIOD_NS,
                    "task_id": tid,
                    "t": k * dt,
                    "joints": ["j1"],
                    "position": [q],
                    "velocity": [v],
                    "acceleration": [a],
                }
            )
            seq += 1
    for _ in range(5):
        out.append(
            {
                "seq": seq,
                "stamp_ns": seq * PERIOD_NS,
                "task_id": None,
                "t": None,
                "joints": ["j1"],
                "position": [0.0],
                "velocity": [0.0],
                "acceleration": [0.0],
            }
        )
        seq += 1
    return out


def _smooth_check(stream: list[dict[str, Any]], jerk: float = 2000.0) -> Any:
    soak = _load_soak()
    c = soak.SetpointChecker(PERIOD_NS)
    for tid, q0, q1 in (("a", 0.0, AMP), ("b", AMP, 0.0)):
        t = _task(tid, q0, q1)
        t["limits"].update(velocity=[60.0], acceleration=[180.0], jerk=[jerk])
        c.add_task(t)
    for sp in stream:
        c.feed(sp)
    return c


def test_checker_passes_a_smooth_stream() -> None:
    c = _smooth_check(_smooth_stream())
    assert c.ok, c.examples
    assert c.boundaries == 2 and c.moving_samples == 2 * 501


@pytest.mark.parametrize(
    "fault, kind",
    [
        ("seq_gap", "seq_gap"),
        ("position_jump", "fd_velocity"),
        ("velocity_over", "reported_velocity"),
        ("velocity_lies", "velocity_vs_positions"),
        ("boundary_jump", "start_not_first_waypoint"),
        ("hold_moving", "hold_not_at_rest"),
        ("jerk_limit_lower", "fd_jerk"),
        ("stamp", "stamp_period"),
    ],
)
def test_checker_catches(fault: str, kind: str) -> None:
    s = _smooth_stream()
    jerk = 2000.0
    if fault == "seq_gap":
        del s[300]
    elif fault == "position_jump":
        for sp in s[300:501]:
            sp["position"] = [sp["position"][0] + 0.5]
    elif fault == "velocity_over":
        s[250]["velocity"] = [61.0]
    elif fault == "velocity_lies":
        s[250]["velocity"] = [s[250]["velocity"][0] * 0.9]
    elif fault == "boundary_jump":
        for sp in s[501:1002]:
            sp["position"] = [sp["position"][0] + 1e-3]
    elif fault == "hold_moving":
        s[-2]["velocity"] = [1e-3]
    elif fault == "jerk_limit_lower":
        jerk = 1500.0  # the stream's peak jerk is 1800
    elif fault == "stamp":
        s[400]["stamp_ns"] += 1000
    c = _smooth_check(s, jerk=jerk)
    assert not c.ok and c.violations[kind] >= 1, (dict(c.violations), c.examples[:3])
