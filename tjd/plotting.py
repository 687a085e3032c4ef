"""Figures like the paper's Fig. 2: position, velocity, acceleration and jerk per joint.

Needs matplotlib (the ``plot`` extra); imported lazily so that the planner
and the daemon never depend on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import TjdError
from .solution import Solution
from .task import Task

__all__ = ["plot_solution", "require_matplotlib", "PlotUnavailable"]


class PlotUnavailable(TjdError):
    """matplotlib is not installed."""


def require_matplotlib():
    """The ``matplotlib.pyplot`` module with a non-interactive backend, or PlotUnavailable."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PlotUnavailable(
            "tjd plot needs matplotlib: install the plot extra, e.g. pip install 'tjd[plot]'"
        ) from None
    return plt


def plot_solution(
    solutions: Sequence[tuple[Solution, Task]],
    out: str | Path,
    *,
    width_px: int = 1600,
    height_px: int = 1000,
    dpi: int = 100,
    samples: int = 2000,
) -> Path:
    """Draw one column per solution (4 rows: q, dq, d2q, d3q) and save a PNG.

    Knots are circles, the two virtual knots crosses; limits are dashed.
    Returns the written path. The image is ``width_px`` x ``height_px``.
    """
    plt = require_matplotlib()
    cols = len(solutions)
    fig, axes = plt.subplots(4, cols, figsize=(width_px / dpi, height_px / dpi), dpi=dpi, sharex="col", squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = ("position", "velocity", "acceleration", "jerk")
    for c, (sol, task) in enumerate(solutions):
        traj = sol.trajectory()
        t = np.linspace(0.0, traj.duration, samples)
        t = np.union1d(t, traj.knot_times)
        pos, vel, acc = traj.evaluate(t)
        # Jerk is piecewise constant: draw it as steps.
        jerk_t = np.repeat(traj.knot_times, 2)[1:-1]
        jerk_v = np.repeat(traj.jerks, 2, axis=0)
        lim = task.limits
        limits = (None, lim.velocity, lim.acceleration, lim.jerk)
        for j, name in enumerate(task.joints):
            colour = colours[j % len(colours)]
            axes[0, c].plot(t, pos[:, j], color=colour, label=name)
            real = np.r_[0, np.arange(2, traj.knot_times.size - 2), traj.knot_times.size - 1]
            axes[0, c].plot(traj.knot_times[real], traj.positions[real, j], "o", color=colour, ms=5)
            virtual = [1, traj.knot_times.size - 2]
            axes[0, c].plot(traj.knot_times[virtual], traj.positions[virtual, j], "x", color=colour, ms=7, mew=2)
            axes[1, c].plot(t, vel[:, j], color=colour)
            axes[2, c].plot(t, acc[:, j], color=colour)
            axes[3, c].plot(jerk_t, jerk_v[:, j], color=colour)
            for row, limit in enumerate(limits):
                if limit is not None:
                    for sign in (1, -1):
                        axes[row, c].axhline(sign * limit[j], color=colour, ls="--", lw=0.8, alpha=0.7)
            for bound in (lim.position_min, lim.position_max):
                if bound is not None:
                    axes[0, c].axhline(bound[j], color=colour, ls="--", lw=0.8, alpha=0.7)
        w = task.weights
        axes[0, c].set_title(
            f"{sol.task_id}: w_jerk/w_time = {w.jerk / w.time:g}, T = {traj.duration:.3f} s, J = {sol.objective:.3f}"
        )
        for row, label in enumerate(labels):
            axes[row, c].set_ylabel(label)
            axes[row, c].grid(True, alpha=0.3)
        axes[3, c].set_xlabel("time [s]")
        axes[0, c].legend(loc="best", fontsize="small")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
