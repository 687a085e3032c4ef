"""Smoke tests of tools/bench_peers.py (tjd against Ruckig and TOPP-RA).

The peers are benchmark-only dependencies: without them these tests skip,
except the one that checks the script says so and exits 2.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from conftest import row, run_script

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "bench_peers.py"


def _peers_importable() -> bool:
    try:
        import ruckig  # noqa: F401
        import toppra  # noqa: F401
    except ImportError:
        return False
    return True


needs_peers = pytest.mark.skipif(
    not _peers_importable(),
    reason="ruckig and toppra (the bench extra) are not installed: pip install ruckig toppra",
)


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_peers", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_peers"] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def quick_output() -> str:
    proc = run_script([sys.executable, str(SCRIPT), "--quick", "--markdown"])
    assert proc.returncode == 0, (
        f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    )
    return proc.stdout


@needs_peers
def test_quick_ruckig_tables(quick_output: str, bench: ModuleType) -> None:
    assert quick_output.startswith("### ")
    for jerk in bench.QUICK_JERKS:
        cells = row(quick_output, f"paper jerk {jerk:g}")
        t_tjd, t_ruckig, ratio = float(cells[1]), float(cells[2]), float(cells[3])
        assert t_tjd > 0.0 and t_ruckig > 0.0
        assert ratio == pytest.approx(
            t_tjd / t_ruckig, abs=1.5e-3
        )  # printed side by side, same run
        assert cells[4] == ("tjd" if t_tjd < t_ruckig else "ruckig")
        assert cells[5] == "optimal" and cells[6] == "yes" and cells[7] == "yes"
        assert float(cells[8]) > 0.0 and float(cells[9]) > 0.0
        cells = row(quick_output, f"random jerk {jerk:g}")
        assert cells[1] == "2"
        lo, med, hi = float(cells[3]), float(cells[2]), float(cells[4])
        assert 0.0 < lo <= med <= hi
        assert (
            cells[6] == "2/2" and cells[7] == "2/2"
        )  # every tjd plan verified, every ruckig one checked


@needs_peers
def test_quick_toppra_and_timing_tables(quick_output: str) -> None:
    toppra = row(quick_output, "TOPP-RA")
    assert float(toppra[1]) > 0.0 and toppra[2] == "1.000"
    for label in (
        "tjd min-time jerk 400",
        "tjd trade-off 0.02 jerk 400",
        "tjd min-time no jerk limit",
    ):
        cells = row(quick_output, label)
        assert float(cells[2]) == pytest.approx(float(cells[1]) / float(toppra[1]), abs=1.5e-3)
        assert cells[8] == "yes"
        assert cells[7] == "0.0"  # tjd starts and ends at rest in acceleration too
    # The jerk-limited rows hold the jerk limit, exactly and when sampled.
    for col in (3, 4):
        peaks = [float(v) for v in row(quick_output, "tjd min-time jerk 400")[col].split(" / ")]
        assert max(peaks) <= 400.0 + 0.5
    assert "grid points" in quick_output
    for label in (
        "tjd sqp, min-time jerk 400",
        "tjd sqp, trade-off 0.02 jerk 400",
        "tjd sqp, min-time no jerk limit",
        "ruckig, rest-to-rest jerk 400",
        "toppra, TOPPRA",
    ):
        cells = row(quick_output, label)  # paper median ms, x tjd min-time, random median ms
        assert float(cells[1]) > 0.0 and float(cells[2]) > 0.0 and float(cells[3]) > 0.0
    assert float(row(quick_output, "tjd sqp, min-time jerk 400")[2]) == 1.0


@needs_peers
def test_one_case_feasible_and_positive(bench: ModuleType) -> None:
    from tjd.core.verify import dense_check, verify_trajectory

    case = bench.paper_case()
    task = bench.tjd_task(case, jerk=100.0, weight_jerk=0.0)
    sol = bench.plan_tjd(task)
    assert sol.status == "optimal"
    traj = sol.trajectory()
    verify_trajectory(traj, task)  # raises VerificationError on any violation
    dense_check(traj, task)
    assert bench.check_tjd(sol, task) == "yes"
    assert max(sol.peak["jerk"]) <= 100.0 * (1 + 1e-9)

    rk = bench.ruckig_rest_to_rest(case, 100.0)
    assert rk.duration > 0.0 and len(rk.segments) == case.n_waypoints - 1
    assert rk.duration == pytest.approx(sum(rk.segments))
    # No segment can beat moving its slowest joint at full speed all the way.
    steps = np.abs(np.diff(case.waypoints, axis=0)) / case.velocity
    assert all(d >= lb for d, lb in zip(rk.segments, steps.max(axis=1), strict=True))
    assert bench.check_ruckig(case, 100.0, rk) == "yes"

    tp = bench.toppra_time_optimal(case)
    assert tp.duration > float(
        np.max(np.abs(case.waypoints[-1] - case.waypoints[0]) / case.velocity)
    )
    assert tp.gridpoints >= 2 and np.all(tp.peak_jerk > 0.0)


@needs_peers
def test_checks_can_fail(bench: ModuleType) -> None:
    """The checkers are not rubber stamps: a plan for a looser jerk limit fails a tighter one."""
    case = bench.paper_case()
    loose = bench.tjd_task(case, jerk=1000.0, weight_jerk=0.0)
    tight = bench.tjd_task(case, jerk=50.0, weight_jerk=0.0)
    assert bench.check_tjd(bench.plan_tjd(loose), tight).startswith("NO: ")
    verdict = bench.check_ruckig(case, 50.0, bench.ruckig_rest_to_rest(case, 1000.0))
    assert verdict.startswith("NO: ") and "jerk" in verdict


def test_missing_peer_exits_2() -> None:
    # sys.modules[name] = None makes `import ruckig` fail as if it were not installed.
    code = (
        "import runpy, sys; sys.modules['ruckig'] = None; "
        f"sys.argv = [{str(SCRIPT)!r}, '--quick']; "
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')"
    )
    proc = run_script([sys.executable, "-c", code], timeout=60.0)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "ruckig" in proc.stderr and "pip install" in proc.stderr
