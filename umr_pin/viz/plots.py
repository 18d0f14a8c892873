"""Plots with matplotlib's Agg backend (no display): metrics over time, comparison curves and bars.

Every function writes one PNG atomically and returns its path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from umr_pin.io.atomic import write_with

#: Series of a :class:`umr_pin.evaluate.report.ClipReport` shown by :func:`plot_report_series`, with units.
REPORT_SERIES: tuple[tuple[str, str], ...] = (
    ("lowest_height", "lowest point (m)"),
    ("left_foot_height", "left foot (m)"),
    ("right_foot_height", "right foot (m)"),
    ("left_foot_slide", "left slide in contact (m/s)"),
    ("right_foot_slide", "right slide in contact (m/s)"),
    ("self_penetration", "self-penetration (m)"),
    ("limit_violation", "limit violation (rad)"),
    ("max_joint_speed", "max joint speed (rad/s)"),
)


def figure(width: float = 8.0, height: float = 4.0):
    """A matplotlib Figure on an Agg canvas (no pyplot state, no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically."""
    write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    return Path(path)


def plot_report_series(series: dict[str, np.ndarray], fps: float, path: str | Path, title: str = "") -> Path:
    """One panel per available series of a clip report, against time (s)."""
    keys = [(k, label) for k, label in REPORT_SERIES if k in series and len(series[k])]
    fig = figure(8.0, 1.6 * max(len(keys), 1) + 0.6)
    axes = fig.subplots(max(len(keys), 1), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (k, label) in zip(axes, keys):
        y = np.asarray(series[k], dtype=float)
        ax.plot(np.arange(len(y)) / fps, y, lw=1.0)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_joint_curves(joints_a: np.ndarray, joints_b: np.ndarray, joint_names: Sequence[str], selected: Sequence[str],
                      fps: float, path: str | Path, labels: tuple[str, str] = ("A", "B")) -> Path:
    """Curves of the ``selected`` joints of A (solid) and B (dashed) against time."""
    idx = [list(joint_names).index(n) for n in selected]
    fig = figure(8.0, 1.7 * max(len(idx), 1) + 0.6)
    axes = fig.subplots(max(len(idx), 1), 1, sharex=True, squeeze=False)[:, 0]
    t = np.arange(len(joints_a)) / fps
    for ax, k in zip(axes, idx):
        ax.plot(t, joints_a[:, k], lw=1.0, label=labels[0])
        ax.plot(t, joints_b[:, k], lw=1.0, ls="--", label=labels[1])
        ax.set_ylabel(f"{joint_names[k]}\n(rad)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_metric_bars(side_by_side: dict[str, list], path: str | Path, labels: tuple[str, str] = ("A", "B")) -> Path:
    """One small bar pair per metric (A, B); missing values are left empty."""
    cols = list(side_by_side)
    n = max(len(cols), 1)
    ncol = min(4, n)
    nrow = (n + ncol - 1) // ncol
    fig = figure(2.2 * ncol, 2.0 * nrow)
    axes = fig.subplots(nrow, ncol, squeeze=False).reshape(-1)
    for ax, col in zip(axes, cols):
        vals = [np.nan if v is None else float(v) for v in side_by_side[col]]
        ax.bar([0, 1], vals, color=["tab:blue", "tab:orange"])
        ax.set_xticks([0, 1], ["A", "B"], fontsize=7)
        ax.set_title(col, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(cols):]:
        ax.set_visible(False)
    fig.suptitle(f"A: {labels[0]}    B: {labels[1]}", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
