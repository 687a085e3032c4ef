"""`tjd plan` as a user runs it: a real subprocess, exit codes, --json."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_each

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs" / "paper-3dof.yaml"


def tjd(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tjd", *args], capture_output=True, text=True, timeout=timeout
    )


def test_table_shows_peaks_against_limits():
    # a budget the solve cannot run out of (the file's 1000 ms): the numbers must not depend on
    # speed
    out = tjd("plan", str(PAPER), "--budget-ms", "2000")
    assert out.returncode == 0, out.stderr
    assert "optimal" in out.stdout and "duration: 7.2503 s" in out.stdout
    assert "objective: 9.6671" in out.stdout
    assert "j2      acceleration      64.2907      75.0000   14.28%" in out.stdout


def test_json_is_the_solution_message_and_validates():
    jsonschema = pytest.importorskip("jsonschema")
    from tjd.schemas import load_schema

    out = tjd("plan", str(PAPER), "--json", "--set", "weights.jerk=0.3", "--budget-ms", "2000")
    assert out.returncode == 0, out.stderr
    message = json.loads(out.stdout)
    jsonschema.validate(message, load_schema("solution"))
    assert message["status"] == "optimal" and message["task_id"] == "paper-3dof"
    assert message["duration"] == pytest.approx(sum(message["intervals"]))


def test_method_and_budget_overrides(tmp_path):
    out = tjd("plan", str(PAPER), "--json", "--method", "ga")
    assert json.loads(out.stdout)["method"] == "ga"
    out = tjd("plan", str(PAPER), "--json", "--budget-ms", "0.001")
    assert out.returncode == 0 and json.loads(out.stdout)["status"] == "feasible"


def test_invalid_input_exits_2_naming_the_field(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    negative, unparsable, missing = run_each(  # three fresh processes, side by side
        [
            [sys.executable, "-m", "tjd", "plan", *args]
            for args in (
                [str(PAPER), "--set", "limits.velocity.1=-1"],
                [str(bad)],
                [str(tmp_path / "missing.yaml")],
            )
        ]
    )
    assert negative.returncode == 2
    assert "/limits/velocity/1" in negative.stderr and "> 0" in negative.stderr
    assert unparsable.returncode == 2 and "cannot parse" in unparsable.stderr
    assert missing.returncode == 2 and "cannot read" in missing.stderr


def test_infeasible_exits_1(tmp_path):
    out = tjd("plan", str(PAPER), "--set", "start.velocity=[0, 200, 0]")
    assert out.returncode == 1
    assert "infeasible" in out.stdout and "/start/velocity/1" in out.stdout
