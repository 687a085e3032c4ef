"""Figures like the paper's Fig. 2: position, velocity, acceleration and jerk per joint.

Needs matplotlib (the ``plot`` extra); imported lazily so that the planner
and the daemon never depend on it. A figure reads without the README: axes
carry units, a legend names the joints, the knot markers and the dashed
limits, and a limit far outside the motion is written, not drawn (it would
squash the curve flat).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .core.knots import KnotKind, knot_layout
from .core.solution import Solution
from .core.sweep import PAPER_RATIOS
from .core.task import Task
from .errors import TjdError

__all__ = ["PlotUnavailable", "plot_solution", "plot_sweep", "require_matplotlib", "unit_label"]

#: Rows of the figure: (quantity, power of 1/s in its unit).
ROWS = (("position", 0), ("velocity", 1), ("acceleration", 2), ("jerk", 3))
# A limit drawn only when it is within this factor of the curve's peak.
_LIMIT_IN_VIEW = 2.0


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


def unit_of(power: int, unit: str) -> str:
    """``deg/s²``: position unit ``unit`` per second to the ``power``."""
    return unit + {0: "", 1: "/s", 2: "/s²", 3: "/s³"}[power]


def unit_label(quantity: str, power: int, unit: str) -> str:
    """``velocity [deg/s]``: the axis label of ``quantity`` in position unit ``unit``."""
    return f"{quantity} [{unit_of(power, unit)}]"


def plot_solution(
    solutions: Sequence[tuple[Solution, Task]],
    out: str | Path,
    *,
    width_px: int = 1600,
    height_px: int = 1000,
    dpi: int = 100,
    samples: int = 2000,
    unit: str = "u",
) -> Path:
    """Draw one column per solution (4 rows: q, dq, d2q, d3q) and save a PNG.

    ``unit`` is the task's position unit (``deg``, ``rad``; ``u`` when unknown).
    Waypoint knots are circles, the two virtual knots crosses, free knots
    open triangles; limits are dashed.
    Returns the written path. The image is ``width_px`` x ``height_px``.
    """
    plt = require_matplotlib()
    cols = len(solutions)
    fig, axes = plt.subplots(
        4, cols, figsize=(width_px / dpi, height_px / dpi), dpi=dpi, sharex="col", squeeze=False
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (sol, task) in enumerate(solutions):
        _draw_column(axes[:, c], sol, task, colours, samples, unit)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _draw_column(
    axes: Any, sol: Solution, task: Task, colours: list[str], samples: int, unit: str
) -> None:
    """One solution: curves per joint, knots, limits, labels, legend and title;
    ``axes`` shape (4,)."""
    from matplotlib.lines import Line2D

    traj = sol.trajectory()
    t = np.union1d(np.linspace(0.0, traj.duration, samples), traj.knot_times)
    pos, vel, acc = traj.evaluate(t)  # each shape (T, N)
    # Jerk is piecewise constant: draw it as steps.
    jerk_t = np.repeat(traj.knot_times, 2)[1:-1]
    jerk_v = np.repeat(traj.jerks, 2, axis=0)
    curves = ((t, pos), (t, vel), (t, acc), (jerk_t, jerk_v))
    lim = task.limits
    limits = (None, lim.velocity, lim.acceleration, lim.jerk)
    kinds = np.array(sol.knot_kinds or knot_layout(task.n_waypoints, task.free_knots).names())
    real, virtual, free = (np.flatnonzero(kinds == kind.value) for kind in KnotKind)
    for j, name in enumerate(task.joints):
        colour = colours[j % len(colours)]
        for row, (x, y) in enumerate(curves):
            axes[row].plot(x, y[:, j], color=colour, label=name if row == 0 else None)
        axes[0].plot(traj.knot_times[real], traj.positions[real, j], "o", color=colour, ms=5)
        axes[0].plot(
            traj.knot_times[virtual], traj.positions[virtual, j], "x", color=colour, ms=7, mew=2
        )
        if free.size:
            axes[0].plot(
                traj.knot_times[free], traj.positions[free, j], "^", color=colour, ms=5, mfc="none"
            )
        for bound in (lim.position_min, lim.position_max):
            if bound is not None:
                axes[0].axhline(bound[j], color=colour, ls="--", lw=0.8, alpha=0.7)
    for row in range(1, 4):
        _draw_limits(axes[row], curves[row][1], limits[row], colours, ROWS[row], unit)
    w = task.weights
    free_note = f", {task.free_knots} free knots per gap" if task.free_knots else ""
    axes[0].set_title(
        f"{sol.task_id}: w_jerk/w_time = {w.jerk / w.time:g}{free_note}, "
        f"duration {traj.duration:.3f} s, objective {sol.objective:.3f}"
    )
    for row, (quantity, power) in enumerate(ROWS):
        axes[row].set_ylabel(unit_label(quantity, power, unit))
        axes[row].grid(True, alpha=0.3)
    axes[3].set_xlabel("time [s]")
    grey = "0.35"
    extra = [
        Line2D([], [], color=grey, marker="o", ls="", label="knot (waypoint)"),
        Line2D([], [], color=grey, marker="x", mew=2, ls="", label="virtual knot"),
        Line2D([], [], color=grey, ls="--", lw=0.8, label="limit ±"),
    ]
    if free.size:
        extra.insert(
            2, Line2D([], [], color=grey, marker="^", mfc="none", ls="", label="free knot")
        )
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + extra, loc="best", fontsize="small", ncol=2)


def _draw_limits(
    ax: Any,
    values: np.ndarray,
    limit: np.ndarray | None,
    colours: list[str],
    row: tuple[str, int],
    unit: str,
) -> None:
    """Dashed ±limit per joint where it is near the curve (``values`` shape (T, N));
    the rest as text."""
    if limit is None:
        return
    peak = float(np.max(np.abs(values))) or 1.0
    off_scale = []
    for j, value in enumerate(limit):
        if value <= _LIMIT_IN_VIEW * peak:
            for sign in (1, -1):
                ax.axhline(
                    sign * value, color=colours[j % len(colours)], ls="--", lw=0.8, alpha=0.7
                )
        else:
            off_scale.append(value)
    if off_scale:
        shown = sorted({f"{v:g}" for v in off_scale})
        ax.text(
            0.99,
            0.97,
            f"limit ±{' / ±'.join(shown)} {unit_of(row[1], unit)} off scale (peak {peak:.3g})",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize="small",
            color="0.3",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
        )


def plot_sweep(
    result: Any,
    out: str | Path,
    *,
    unit: str = "u",
    width_px: int = 1000,
    height_px: int = 700,
    dpi: int = 100,
) -> Path:
    """The trade-off curve of a :class:`tjd.core.sweep.Sweep`: duration against the
    sum of peak jerks.

    One curve per free-knot count; the paper's Table 3 ratios are filled
    markers, the others open; the suggested knee is ringed. Returns the path.
    """
    plt = require_matplotlib()
    fig, ax = plt.subplots(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    for k in sorted({p.free_knots for p in result.points}):
        curve = [p for p in result.points if p.free_knots == k and p.solution.ok]
        (line,) = ax.plot(
            [p.duration for p in curve],
            [p.jerk_sum for p in curve],
            "-",
            label=f"{k} free knots per gap",
        )
        for p in curve:
            paper = p.ratio in PAPER_RATIOS
            ax.plot(
                p.duration,
                p.jerk_sum,
                "o",
                color=line.get_color(),
                mfc=line.get_color() if paper else "none",
            )
            ax.annotate(
                f"{p.ratio:g}",
                (p.duration, p.jerk_sum),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize="x-small",
            )
    if result.knee is not None:
        knee = result.points[result.knee]
        ax.plot(
            knee.duration,
            knee.jerk_sum,
            "o",
            ms=16,
            mfc="none",
            mec="k",
            label=f"suggested knee (w_jerk/w_time = {knee.ratio:g})",
        )
    ax.plot([], [], "o", color="0.35", label="paper's Table 3 ratio (labels: w_jerk/w_time)")
    ax.plot([], [], "o", color="0.35", mfc="none", label="other ratio")
    ax.set_xlabel("duration [s]")
    ax.set_ylabel(f"sum of per-joint peak |jerk| [{unit_of(3, unit)}]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("time-jerk trade-off: every point a verified plan")
    ax.legend(fontsize="small")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
