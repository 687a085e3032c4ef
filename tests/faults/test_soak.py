"""Soak with an independent checker: tools/soak.py, CI-sized, and the checker's own teeth."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.integration._support import ROOT

pytestmark = pytest.mark.integration

SOAK = ROOT / "tools" / "soak.py"
#: A loaded CI machine can keep Zenoh's sender from its socket past the stream's drop deadline
#: (congestion control DROP): a subscriber then misses a setpoint the daemon published. Up to
#: 0.1 % of them (the issue's miss budget), each found in the daemon's recording, passes.
WIRE_LOSS = ("--max-wire-loss", "0.001")


def _load_soak() -> Any:
    spec = importlib.util.spec_from_file_location("tjd_tools_soak", SOAK)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_soak_every_setpoint_checked() -> None:
    proc = subprocess.run(
        [sys.executable, str(SOAK), "--seconds", "8", "--json", "--seed", "7", *WIRE_LOSS],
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
    assert set(summary["violations"]) <= {"seq_gap"}, summary
    rec = summary["recording_check"]
    assert rec["ok"] and rec["seq_gaps"] == 0 and rec["violations"] == {}, rec
    assert rec["setpoints"] >= summary["setpoints_checked"], rec
    missed = sum(last - first + 1 for first, last in summary["missing_seqs"])
    assert rec["never_published"] == 0 and rec["wire_lost"] == missed, summary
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


# --------------------------------------------------------------------------- the recording witness


def _recorded(tmp_path: Path, stream: list[dict[str, Any]]) -> Path:
    """``stream`` and its two tasks recorded by tjd's Recorder, as the daemon records them."""
    from tjd.recording.writer import Recorder

    recdir = tmp_path / "recordings"
    with Recorder(recdir) as rec:
        for tid, q0, q1 in (("a", 0.0, AMP), ("b", AMP, 0.0)):
            t = _task(tid, q0, q1)
            t["limits"].update(velocity=[60.0], acceleration=[180.0], jerk=[2000.0])
            rec.record("/tjd/task", t, log_time_ns=0)
        for sp in stream:
            rec.record_setpoint(sp, log_time_ns=sp["stamp_ns"] + 1)
    return recdir


def _judged(recdir: Path, received: list[dict[str, Any]], max_wire_loss: float) -> dict:
    soak = _load_soak()
    c = _smooth_check(received)
    summary = {
        "rate_hz": round(1e9 / PERIOD_NS),
        "violations": dict(c.violations),
        "seq_gaps": c.seq_gaps,
        "missing_seqs": [list(r) for r in c.missing],
        "setpoints_checked": c.samples,
        "moving_setpoints": c.moving_samples,
        "unexpected": [],
    }
    soak.judge_with_recording(summary, recdir, max_wire_loss)
    return summary


def test_gaps_lost_on_the_wire_are_found_in_the_recording(tmp_path: Path) -> None:
    stream = _smooth_stream()
    recdir = _recorded(tmp_path, stream)
    received = stream[:300] + stream[302:]  # the subscriber missed seqs 300 and 301
    s = _judged(recdir, received, max_wire_loss=0.01)
    rec = s["recording_check"]
    assert s["missing_seqs"] == [[300, 301]]
    assert rec["setpoints"] == len(stream) and rec["seq_gaps"] == 0 and rec["violations"] == {}
    assert (rec["wire_lost"], rec["never_published"]) == (2, 0)
    assert s["ok"], s
    # the same loss over the allowance (0 by default) fails the soak
    assert not _judged(recdir, received, max_wire_loss=0.0)["ok"]


def test_a_gap_the_daemon_made_fails_whatever_the_allowance(tmp_path: Path) -> None:
    stream = _smooth_stream()
    published = stream[:300] + stream[301:]  # seq 300 never published, nor recorded
    recdir = _recorded(tmp_path, published)
    s = _judged(recdir, published, max_wire_loss=1.0)
    rec = s["recording_check"]
    assert (rec["wire_lost"], rec["never_published"], rec["seq_gaps"]) == (0, 1, 1)
    assert not rec["ok"] and not s["ok"]


def test_a_recorded_violation_fails_the_soak(tmp_path: Path) -> None:
    stream = _smooth_stream()
    bad = [dict(sp) for sp in stream]
    bad[250]["velocity"] = [61.0]  # over the 60 limit, in the recording only
    s = _judged(_recorded(tmp_path, bad), stream, max_wire_loss=0.0)
    assert s["recording_check"]["violations"].get("reported_velocity", 0) >= 1
    assert not s["ok"]
