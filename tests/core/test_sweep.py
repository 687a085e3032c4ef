"""``tjd sweep``: the trade-off curve, every point verified, knee suggested, figure drawn."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from tjd import Task
from tjd.core.sweep import sweep
from tjd.core.taskfile import read_task_file
from tjd.resources import config_path

PAPER = Task.from_dict(read_task_file(config_path("paper-3dof.yaml")))


def test_sweep_is_a_monotone_trade_off_and_free_knots_never_lose():
    result = sweep(PAPER, ratios=(0.5, 0.1, 0.02, 0.0), free_knots=(0, 2))
    assert len(result.points) == 8 and all(p.solution.status == "optimal" for p in result.points)
    for k in (0, 2):
        curve = [p for p in result.points if p.free_knots == k]
        assert [p.ratio for p in curve] == [0.5, 0.1, 0.02, 0.0]
        # more jerk weight: longer and smoother
        assert all(
            a.duration > b.duration and a.jerk_sum < b.jerk_sum
            for a, b in itertools.pairwise(curve)
        )
    by = {(p.free_knots, p.ratio): p.solution.objective for p in result.points}
    assert all(by[(2, r)] <= by[(0, r)] * (1 + 1e-12) for r in (0.5, 0.1, 0.02, 0.0))
    assert result.knee is not None and result.points[result.knee].free_knots == 2
    assert result.points[result.knee].ratio not in (0.5, 0.0)  # never an end of the curve


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tjd", "sweep", *args], capture_output=True, text=True, timeout=300
    )


def test_cli_prints_the_table_and_draws_the_figure(tmp_path: Path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "sweep.png"
    res = run(
        str(config_path("paper-3dof.yaml")), "--ratios", "0.3", "0.05", "0.02", "--out", str(out)
    )
    assert res.returncode == 0, res.stderr
    rows = [line for line in res.stdout.splitlines() if line.strip().startswith("0 ")]
    assert len(rows) == 3 and all("optimal" in r and "paper Table 3" in r for r in rows)
    assert "suggested knee" in res.stdout and "<- knee" in res.stdout
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, text", [(["--ratios", "-1"], ">= 0"), (["--free-knots", "-2"], ">= 0")]
)
def test_cli_bad_arguments_exit_2_in_one_line(args, text):
    res = run(str(config_path("paper-3dof.yaml")), *args)
    assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr
