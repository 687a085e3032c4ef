"""Smoke test of tools/bench_worker_restart.py: it runs, exits 0 and prints every row."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import row

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.integration


def test_bench_worker_restart_one_round() -> None:
    proc = subprocess.run(
        [sys.executable, "tools/bench_worker_restart.py", "--rounds", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in ("answered internal", "new process", "new worker ready", "next plan answered"):
        cells = row(proc.stdout, name)
        assert float(cells[-2]) >= 0 and float(cells[-1]) >= float(cells[-2])
    assert "died (killed by signal 9)" in proc.stderr
