"""Shared fixtures: the paper's task and small helpers."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Integration tests start `python -m tjd` subprocesses: make sure they import
# this checkout's package even when it is not installed.
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tjd.core.taskfile import read_task_file  # noqa: E402

# The daemon fixtures (tmp_module, start_daemon) for every test module that asks for one.
pytest_plugins = ["tests.integration._support"]

# The paper's task as shipped (configs/paper-3dof.yaml), with a roomy budget.
PAPER_TASK = {
    **read_task_file(ROOT / "configs" / "paper-3dof.yaml"),
    "id": "paper",
    "budget_ms": 5000,
}


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto`` (pyproject.toml): one test process per CPU this process may run on, so
    that ``taskset -c 0 pytest`` runs one, as before (psutil, where installed, would count
    the machine's CPUs instead)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@pytest.fixture
def paper_task() -> dict:
    return copy.deepcopy(PAPER_TASK)


def paper(task_id: str, jerk_weight: float | None = None, **extra: object) -> dict:
    """A fresh copy of the paper's task as ``task_id``, with time weight 1 and jerk weight
    ``jerk_weight`` (as shipped when None), and ``extra`` fields replacing its own."""
    task = {**copy.deepcopy(PAPER_TASK), "id": task_id}
    if jerk_weight is not None:
        task["weights"] = {"time": 1.0, "jerk": jerk_weight}
    return {**task, **copy.deepcopy(extra)}


def run_script(args: list[str], timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run ``args`` in the repository (a tool's smoke test); fail the test after ``timeout`` [s]."""
    proc = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"{args} did not finish within {timeout} s")
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


def run_each(
    commands: list[list[str]], cwd: Path | str = ROOT, timeout: float = 60.0
) -> list[subprocess.CompletedProcess[str]]:
    """Run independent ``commands`` side by side (each its own fresh process, as a user runs
    it), no input; their CompletedProcesses in order. Fails the test after ``timeout`` [s]."""
    procs = [
        subprocess.Popen(
            args,
            cwd=cwd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for args in commands
    ]
    done: list[subprocess.CompletedProcess[str]] = []
    try:
        for args, proc in zip(commands, procs, strict=True):
            try:
                out, err = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                pytest.fail(f"{args} did not finish within {timeout} s")
            done.append(subprocess.CompletedProcess(args, proc.returncode, out, err))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    return done


def row(out: str, label: str) -> list[str]:
    """Benchmark output: the cells of the pipe-table row whose first cell is ``label``."""
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == label:
            return cells
    pytest.fail(f"no row {label!r} in:\n{out}")
