"""`tjd plot` writes real PNG images of the requested size."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_demo import png_size

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "configs" / "paper-3dof.yaml"


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "tjd", "plot", *args], capture_output=True, text=True, timeout=120
    )


def test_plot_from_task_file(tmp_path):
    pytest.importorskip("matplotlib")
    out = run(str(PAPER), "--out", str(tmp_path / "p.png"), "--width", "1200", "--height", "900")
    assert out.returncode == 0, out.stderr
    assert png_size(tmp_path / "p.png") == (1200, 900)
    assert (tmp_path / "p.png").stat().st_size > 20_000  # a real figure, not a blank canvas


def test_plot_from_recording_by_task_id(tmp_path):
    pytest.importorskip("matplotlib")
    fixtures = sorted((ROOT / "tests" / "data").glob("*.mcap"))
    if not fixtures:
        pytest.skip("no committed fixture")
    from tjd.recording import read_recording

    rec = read_recording(fixtures[0])
    ok = [
        m["task_id"]
        for t, _, _, m in rec.messages
        if t == "/tjd/solution" and m["status"] in ("optimal", "feasible")
    ]
    out = run(str(fixtures[0]), "--task-id", ok[0], "--out", str(tmp_path / "r.png"))
    assert out.returncode == 0, out.stderr
    assert png_size(tmp_path / "r.png") == (1600, 1000)
    out = run(str(fixtures[0]), "--task-id", "no-such-task", "--out", str(tmp_path / "x.png"))
    assert out.returncode == 2 and "no-such-task" in out.stderr


def test_clear_message_without_matplotlib(tmp_path):
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from tjd.cli import main\n"
        f"sys.exit(main(['plot', {str(PAPER)!r}, '--out', {str(tmp_path / 'n.png')!r}]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "pip install 'tjd[plot]'" in out.stderr
    assert not (tmp_path / "n.png").exists()


def test_figure_reads_without_the_readme():
    plt = pytest.importorskip("matplotlib.pyplot")
    import copy

    from conftest import PAPER_TASK

    from tjd.core.planner import plan
    from tjd.core.task import Task
    from tjd.plotting import _draw_column

    task = Task.from_dict(copy.deepcopy(PAPER_TASK))
    sol = plan(task)
    fig, axes = plt.subplots(4, 1)
    try:
        _draw_column(axes, sol, task, ["r", "g", "b"], 200, "deg")
        assert [ax.get_ylabel() for ax in axes] == [
            "position [deg]",
            "velocity [deg/s]",
            "acceleration [deg/s²]",
            "jerk [deg/s³]",
        ]
        assert "objective" in axes[0].get_title() and "J =" not in axes[0].get_title()
        legend = [t.get_text() for t in axes[0].get_legend().get_texts()]
        assert legend == ["j1", "j2", "j3", "knot (waypoint)", "virtual knot", "limit ±"]
        # The jerk panel is scaled to the jerks (peak 68), not to the ±400 limit, which is written.
        assert max(abs(y) for y in axes[3].get_ylim()) < 100
        assert any("±400" in t.get_text() and "off scale" in t.get_text() for t in axes[3].texts)
        # The acceleration limit (j2 at 64 of 75) is near: drawn, in view.
        assert max(axes[2].get_ylim()) >= 75
    finally:
        plt.close(fig)
