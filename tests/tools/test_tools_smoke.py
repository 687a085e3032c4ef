"""Smoke tests of the benchmark scripts: they run, exit 0 and print every table row."""

from __future__ import annotations

import math
import re
import sys

from conftest import row, run_script


def run_tool(*args: str, timeout: float = 120.0) -> str:
    proc = run_script([sys.executable, *args], timeout)
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 0, f"{args} exited {proc.returncode}\nstdout:\n{out}\nstderr:\n{err}"
    return out


def test_bench_planner_quick():
    out = run_tool("tools/bench_planner.py", "--quick")
    sqp, ga = row(out, "paper sqp"), row(out, "paper ga")
    for cells in (sqp, ga):
        assert float(cells[2]) > 0.0  # median ms
        assert cells[4] == "optimal"
    assert float(sqp[5]) <= float(ga[5]) * (1 + 1e-9), "sqp objective must be <= ga objective"
    assert re.search(r"ga/sqp time ratio: [0-9.]+x", out)
    for m in (4, 8):
        cells = row(out, f"scaling N=7 M={m}")
        assert int(cells[1]) == m + 1 and float(cells[3]) > 0.0
    for n in (1, 2):
        assert float(row(out, f"scaling N={n} M=16")[2]) > 0.0
    assert re.search(r"fitted growth exponent in M .*: b = -?[0-9.]+", out)
    for target in (
        "paper task sqp median",
        "N=7, M=50 to optimal",
        "sqp vs ga on paper task",
        "growth exponent in M",
    ):
        verdict = row(out, target)[3]
        assert verdict in ("met", "NOT met", "not measured")
    assert row(out, "N=7, M=50 to optimal")[3] == "not measured"  # --quick skips M = 50
    # every Table 3 ratio with and without the jerk limit, each optimal at the reduced
    # formulation's optimum
    assert row(out, "Table 3 x jerk limit: optimal, objective within 1e-7")[3] == "met"


def test_bench_planner_moving_quick():
    # issue 9's targets 5-6: moving starts, replay, determinism, one-shot (speed not asserted)
    out = run_tool("tools/bench_planner.py", "--only", "moving", "--quick")
    for case in ("moving paper task", "moving N=7 M=8 seed 0"):
        cells = row(out, case)
        assert cells[6] == "optimal" and float(cells[3]) > 0.0
    for case in ("replay paper-w0.02-0", "replay replace-while-moving"):
        cells = row(out, case)
        assert cells[7] == "optimal" and cells[-1] == "identical"
    assert row(out, "replay: answers identical (or better), no regression")[3] == "met"
    for what in ("one process, reordered", "two processes"):
        assert row(out, f"deterministic Solution bytes, {what}")[3] == "met"
    assert float(row(out, "run 1")[1]) > 0.0
    for target in (
        "moving paper task: optimal, median",
        "replay: paper-task re-plans, median",
        "`tjd plan configs/paper-3dof.yaml` one-shot wall",
    ):
        assert row(out, target)[3] in ("met", "NOT met")
    assert row(out, "moving N=7, M=50 to optimal (worst of 0 seeds)")[3] == "not measured"


def test_study_starts_smoke():
    # N = 7 joints, seed 0: the four tasks the small backend plans (M = 2, and M = 3
    # without a jerk weight; each with and without the jerk limit).
    args = ("--seeds", "0", "1", "--min-joints", "7", "--extra", "2")
    out = run_tool("tools/study_starts.py", *args)
    cells = row(out, "7")
    assert int(cells[1]) == 4
    assert "would have helped: 0" in out


def test_profile_paper_parts():
    out = run_tool("tools/profile_paper.py", "--plans", "5")
    assert "optimal, 6 iterations" in out  # the paper task at 0.02 (its settled start)
    calls = {name: float(row(out, name)[1]) for name in ("tjd_sqp_prepare", "tjd_sqp_qp")}
    assert calls == {"tjd_sqp_prepare": 7.0, "tjd_sqp_qp": 6.0}  # one more check than QPs
    for part in (
        "independent verification and the Solution",
        "closed-form start and its evaluation",
    ):
        assert float(row(out, part)[3]) > 0.0
    assert (
        len(re.search(r"QPs by their place in the solve, median us: (.*)", out)[1].split(",")) == 6
    )


def test_bench_paper_quick_markdown():
    out = run_tool("tools/bench_paper.py", "--quick", "--markdown")
    assert out.startswith("### ")
    for ratio in ("0.3", "0.02", "0"):
        rows = [
            [c.strip() for c in line.strip("|").split("|")]
            for line in out.splitlines()
            if line.startswith(f"| {ratio} ") and "[" not in line
        ]
        assert [r[1] for r in rows] == ["sqp", "ga"], rows
        for cells in rows:
            assert cells[7] == "yes"  # verified feasible
            assert float(cells[3]) > 0.0
        assert float(rows[0][2]) <= float(rows[1][2]) * (1 + 1e-9)
    # the paper's own h: infeasible at 0.02 (joint 2 acceleration 96.6 > 75), feasible at 0.3
    lines = [line for line in out.splitlines() if "[0.6017" in line or "[1.0301" in line]
    assert len(lines) == 2
    assert "INFEASIBLE" in lines[0] and "j2 acceleration 96.6 > 75" in lines[0]
    assert "| 29.94 " in lines[0] and "| 50.74 " in lines[0]  # J1, J3 reproduce the paper
    assert "INFEASIBLE" not in lines[1] and "feasible" in lines[1]


def test_bench_paper_plain_text():
    out = run_tool("tools/bench_paper.py", "--quick")
    assert "| " not in out  # plain columns without --markdown
    assert "INFEASIBLE: j2 acceleration 96.6 > 75" in out


def test_bench_free_knots_quick():
    out = run_tool("tools/bench_free_knots.py", "--quick")
    for case in ("Table 3 K_J/K_T = 0.02", "min time, jerk 400", "random N=7 M=8"):
        cells = row(out, case)
        assert cells[6] == "no", f"{case}: free knots made the objective worse"
        assert float(cells[2]) <= float(cells[1]) * (1 + 1e-9)
        assert float(cells[7]) > 0.0
    assert row(out, "never worse than free_knots 0")[3] == "met"
    # the anytime rows: under a budget never worse than k = 0 (verified by the planner)
    cells = row(out, "random N=7 M=8, budget 100 ms")
    assert cells[2] in ("optimal", "feasible") and float(cells[1]) > 0.0
    assert float(cells[4]) <= float(cells[3]) * (1 + 1e-9)
    # minimum time with 2 free knots per gap: issue 10's durations, every limit verified
    assert row(out, "minimum time at jerk 400")[3] == "met"
    assert row(out, "minimum time at jerk 1000")[3] == "met"


def test_fatrop_probe_on_the_paper_task():
    # tools/fatrop_free_knots.py (docs/solver.md, "fatrop on free knots"): every Table 3
    # ratio solved by fatrop (return flag 0) near IPOPT's free-knot refinement (another
    # local optimum at 0.5: +2.5e-3), both better than the paper's model (k0)
    out = run_tool("tools/fatrop_free_knots.py", "--paper")
    lines = [line for line in out.splitlines() if " k0 " in line]
    assert len(lines) == 9, out
    for line in lines:
        k0, ipopt = (float(re.search(p, line)[1]) for p in (r" k0 (\S+)", r"ipopt (\S+)"))
        assert re.search(r"fatrop \S+ \(0, it \d+,", line), line
        assert abs(float(re.search(r"rel (\S+)$", line)[1])) < 1e-2, line
        assert ipopt < k0, line


def test_bench_builds_quick():
    # each shape built in a fresh process; the planner's estimate above the build it decides on
    out = run_tool("tools/bench_builds.py", "--quick")
    for shape, backend in (("N=7 M=16 k=0", "interior"), ("N=7 M=10 k=2", "ipopt")):
        cells = row(out, shape)
        assert cells[1] == backend and int(cells[2]) > 0 and float(cells[3]) > 0.0


def test_study_windows_quick():
    # tools/study_windows.py (docs/solver.md, "Free knots by windows", not kept): every
    # path ends verified and optimal, never worse than k = 0; the windows themselves lower
    # the objective; from the optimum's own primal point fewer iterations than the shipped path
    out = run_tool("tools/study_windows.py", "--quick")
    for m in (8, 12):
        shipped = row(out, f"M={m} seed 0: shipped")
        k0 = float(shipped[7])
        for path in ("shipped", "windows + two stages", "windows + one stage", "optimum, primal"):
            cells = row(out, f"M={m} seed 0: {path}")
            assert cells[3] == "optimal", cells
            assert float(cells[4]) <= k0 * (1 + 1e-9), cells
            assert float(cells[1]) > 0.0 and int(cells[2]) > 0
        for path in ("windows + two stages", "windows + one stage"):
            assert float(row(out, f"M={m} seed 0: {path}")[6]) < k0
        optimum = row(out, f"M={m} seed 0: optimum, primal")
        assert int(optimum[2]) < int(shipped[2])
        assert abs(float(optimum[4]) - float(shipped[4])) <= 1e-6 * float(shipped[4])
        # Under a 100 ms budget both answers are verified and finite; how close they come
        # to k0 depends on the machine's speed (the k = 0 plan itself may be cut short).
        cells = row(out, f"M={m} seed 0, budget 100 ms")
        assert math.isfinite(float(cells[2])) and math.isfinite(float(cells[4]))
        assert int(cells[5]) >= 0


def test_bench_position_limits_quick():
    # both paths reach the same optimum of each binding task (the target: within 1e-7)
    out = run_tool("tools/bench_position_limits.py", "--quick", "--repeats", "1")
    for task_id in ("n3-m10-s0-rest", "n3-m10-s0-moving"):
        cells = row(out, task_id)
        assert cells[1] == "optimal" and float(cells[2]) > 0.0 and float(cells[3]) > 0.0
        assert abs(float(cells[5])) <= 1e-7
    assert "median ratio" in out
