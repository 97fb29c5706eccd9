"""Pictures of runs: trajectories with footprints, margins and goals (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from .outputs import atomic_output
from .simulator import Trajectory

__all__ = ["trajectory_footprints", "plot_trajectory", "draw_walls", "save_atomically"]


def trajectory_footprints(traj: Trajectory) -> list:
    """The footprints stored in a trajectory file (Shapes)."""
    return list(traj.footprints)


def _figure(figsize=(8, 6.5)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=figsize)
    return fig, ax, plt


def save_atomically(fig, path, **kwargs) -> Path:
    """Save a figure through a temporary file, so a crash never leaves a half-written image (nor the
    temporary file: :func:`furniture_sim.outputs.atomic_output`). The format is ``format`` if given,
    else ``path``'s suffix, else matplotlib's default (PNG)."""
    import matplotlib

    path = Path(path)
    # the format given, else the suffix's, else matplotlib's default: never inferred from the temporary
    # name, and with a format given matplotlib appends no extension to a name without one
    fmt = kwargs.pop("format", None) or path.suffix[1:].lower() or matplotlib.rcParams["savefig.format"]
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)
    return path


def draw_walls(ax, walls) -> None:
    """The walls on ``ax`` (map frame, m): each segment's body filled grey, its margin dotted; the same in
    every picture (the PNG plots, the replay's GIF)."""
    for wall in walls:
        for poly in wall.outline():
            ax.fill(poly[:, 0], poly[:, 1], color="0.45", lw=0)
        for poly in wall.outline(inflated=True):
            ax.plot(np.r_[poly[:, 0], poly[0, 0]], np.r_[poly[:, 1], poly[0, 1]], ":", color="0.6", lw=0.6)


def plot_trajectory(traj: Trajectory, path, title: Optional[str] = None, snapshots: int = 5) -> Path:
    """Draw every agent's path, footprints at a few instants, its margin at the end, and its goal, over
    the walls (grey, their margins dotted).

    Footprints fade from light (start) to dark (end); the dashed outline is the margin at the
    last step; a cross marks each goal. Saved as PNG at ``path``.
    """
    fig, ax, plt = _figure()
    cmap = plt.get_cmap("tab10")
    draw_walls(ax, traj.walls)
    fps = trajectory_footprints(traj)
    t_idx = np.unique(np.linspace(0, len(traj.t) - 1, max(snapshots, 2)).round().astype(int))
    for i, fp in enumerate(fps):
        col = cmap(i % 10)
        xy = traj.pose[:, i, :2]
        ax.plot(xy[:, 0], xy[:, 1], "-", color=col, lw=1.2)
        for k, ti in enumerate(t_idx):
            poly = fp.outline(traj.pose[ti, i])
            alpha = 0.15 + 0.6 * k / max(len(t_idx) - 1, 1)
            ax.fill(poly[:, 0], poly[:, 1], color=col, alpha=alpha, lw=0)
        m = fp.outline(inflated=True, n_arc=8, pose=traj.pose[-1, i])
        ax.plot(np.r_[m[:, 0], m[0, 0]], np.r_[m[:, 1], m[0, 1]], "--", color=col, lw=0.7)
        if traj.controlled[i]:
            g = fp.outline(traj.goal[i])
            ax.plot(np.r_[g[:, 0], g[0, 0]], np.r_[g[:, 1], g[0, 1]], ":", color=col, lw=1.0)
            ax.plot(traj.goal[i, 0], traj.goal[i, 1], "x", color=col)
        ax.annotate(str(traj.names[i]), traj.pose[-1, i, :2], fontsize=8, ha="center", va="center")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (map)")
    ax.set_ylabel("y [m] (map)")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    try:
        return save_atomically(fig, path, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
