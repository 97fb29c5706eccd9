"""The picture of :mod:`furniture_sim.field` (matplotlib, Agg backend: no display needed).

Drawn from :class:`~furniture_sim.field.FieldArrays` alone (every number on it comes from the law's
functions there): streamlines of the velocity field coloured by speed (masked inside the
neighbours' inflated footprints, where Gamma < 1), each neighbour's footprint, velocity and Gamma
level sets in its colour, the agent's footprint, control points, goal and commanded twist.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from furniture_dsm.law import points_to_map

from .plotting import save_atomically

__all__ = ["draw_field", "FIGSIZE_IN", "DPI", "FIELD_CAPTIONS"]

#: Figure size (inches) and resolution (dots per inch): the PNG is 880 x 770 pixels, whatever it shows.
FIGSIZE_IN = (8.0, 7.0)
DPI = 110
#: matplotlib's streamplot density (1: the axes cut into 30 x 30 cells, one streamline each at most).
STREAM_DENSITY = 1.4
STREAM_CMAP = "viridis"
#: The agent's colour and its neighbours' (in scene order, cycled), none of them the agent's.
AGENT_COLOUR = "tab:red"
NEIGHBOUR_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                     "tab:cyan", "tab:gray")
#: The walls' colour (their margins dotted in it).
WALL_COLOUR = "0.45"
#: A velocity arrow is the displacement over this time (s): 1 m of arrow per m/s.
ARROW_TIME_S = 1.0
#: Line widths (points) of the Gamma = 1 set (the inflated boundary) and of the other level sets.
BOUNDARY_WIDTH, LEVEL_WIDTH = 1.6, 0.7
#: Opacity of a true footprint's fill.
FOOTPRINT_ALPHA = 0.35
#: Font size (points) of labels and of the text box.
SMALL_FONT = 7
#: What the streamlines show, per field (the title's second line).
FIELD_CAPTIONS = {
    "point": "streamlines: modulated velocity of a point toward the goal (Eq 1-7, modulate_point)",
    "agent": "streamlines: the agent's commanded (vx, vy) with its centre there, its heading kept (compute_twists)",
}


def _closed(outline: np.ndarray) -> tuple:
    return np.r_[outline[:, 0], outline[0, 0]], np.r_[outline[:, 1], outline[0, 1]]


def _arrow(ax, start, velocity, colour, width: float, style: str = "-") -> None:
    """A velocity arrow from ``start`` (2,) m: ``velocity`` (2,) m/s over :data:`ARROW_TIME_S`."""
    if np.hypot(*velocity) > 0.0:
        end = np.asarray(start) + ARROW_TIME_S * np.asarray(velocity)
        ax.annotate("", xy=end, xytext=start, arrowprops=dict(arrowstyle="->", color=colour, lw=width, ls=style))


def _streamlines(fig, ax, arrays, inside, speed_floor: float) -> None:
    """The field's streamlines coloured by speed, masked where ``inside`` (G, G) bool, with a colour bar."""
    from matplotlib.colors import Normalize

    u = np.ma.array(arrays.velocity[..., 0], mask=inside)
    v = np.ma.array(arrays.velocity[..., 1], mask=inside)
    speed = np.ma.array(np.hypot(arrays.velocity[..., 0], arrays.velocity[..., 1]), mask=inside)
    top = max(float(speed.max()) if speed.count() else 0.0, speed_floor)
    stream = ax.streamplot(arrays.xs, arrays.ys, u, v, color=speed, cmap=STREAM_CMAP, norm=Normalize(0.0, top),
                           density=STREAM_DENSITY, linewidth=0.8, arrowsize=0.8, zorder=1)
    fig.colorbar(stream.lines, ax=ax, shrink=0.8, label="speed of the field [m/s]")


def _neighbours(ax, scene, arrays) -> None:
    """Each visible neighbour: true footprint, Gamma level sets (labelled), velocity arrow, name."""
    from .field import GAMMA_LEVELS

    for q, j in enumerate(scene.neighbours):
        colour = NEIGHBOUR_COLOURS[q % len(NEIGHBOUR_COLOURS)]
        pose = scene.snapshot.pose[j]
        body = scene.footprints[j].outline(pose)
        ax.fill(body[:, 0], body[:, 1], color=colour, alpha=FOOTPRINT_ALPHA, lw=0, zorder=2)
        g = arrays.gamma[..., q]
        levels = [lv for lv in GAMMA_LEVELS if g.min() < lv < g.max()]
        if levels:
            widths = [BOUNDARY_WIDTH if lv == 1.0 else LEVEL_WIDTH for lv in levels]
            styles = ["solid" if lv == 1.0 else "dashed" for lv in levels]
            cs = ax.contour(arrays.xs, arrays.ys, g, levels=levels, colors=[colour], linewidths=widths,
                            linestyles=styles, zorder=3)
            ax.clabel(cs, fmt=lambda lv: f"Γ={lv:g}", fontsize=SMALL_FONT - 1)
        _arrow(ax, pose[:2], scene.snapshot.twist[j, :2], colour, 1.2)
        ax.annotate(scene.names[j], pose[:2], fontsize=SMALL_FONT, ha="center", va="center", zorder=5)


def _walls(ax, scene, arrays) -> None:
    """Each wall: grey, its margin (Gamma = 1) as a dotted contour."""
    for w, wall in enumerate(scene.walls):
        for poly in wall.outline():
            ax.fill(poly[:, 0], poly[:, 1], color=WALL_COLOUR, lw=0, zorder=2)
        g = arrays.wall_gamma[..., w]
        if g.min() < 1.0 < g.max():
            ax.contour(arrays.xs, arrays.ys, g, levels=[1.0], colors=[WALL_COLOUR], linewidths=LEVEL_WIDTH,
                       linestyles="dotted", zorder=3)


def _agent(ax, scene, arrays) -> None:
    """The agent: footprint, control points, goal (cross and dotted footprint), commanded twist (arrow)."""
    i = scene.agent
    fp, pose = scene.footprints[i], scene.snapshot.pose[i]
    body = fp.outline(pose)
    ax.fill(body[:, 0], body[:, 1], color=AGENT_COLOUR, alpha=FOOTPRINT_ALPHA + 0.2, lw=0, zorder=2)
    ax.plot(*_closed(fp.outline(scene.goal)), ":", color=AGENT_COLOUR, lw=1.0, zorder=3)
    ax.plot(scene.goal[0], scene.goal[1], "x", color=AGENT_COLOUR, ms=8, mew=2, zorder=4, label="goal")
    points = points_to_map(pose[None], fp.control_points_array[None])[0]
    ax.plot(points[:, 0], points[:, 1], "o", color="black", ms=4, zorder=6, label="control points")
    _arrow(ax, pose[:2], arrays.command.twist[0, :2], AGENT_COLOUR, 2.2)
    if scene.recorded_twist is not None:
        _arrow(ax, pose[:2], scene.recorded_twist[:2], "black", 1.0, "--")
    ax.annotate(scene.names[i], pose[:2], xytext=(0, -12), textcoords="offset points", fontsize=SMALL_FONT + 1,
                ha="center", color=AGENT_COLOUR, weight="bold", zorder=6)


def _twist_text(scene, arrays) -> str:
    """The text box: the commanded twist and what the law reported, the recorded one if any."""
    cmd = arrays.command
    v = cmd.twist[0]
    flags = [name for name, on in (("safety push", cmd.safety_active[0]), ("EMERGENCY STOP", cmd.emergency_stop[0]),
                                   ("BAD INPUT", cmd.bad_input[0])) if on]
    lines = [f"command (red arrow, {ARROW_TIME_S:g} s): v = ({v[0]:.3f}, {v[1]:.3f}) m/s",
             f"  |v| = {np.hypot(v[0], v[1]):.3f} m/s, omega = {v[2]:+.3f} rad/s"]
    if flags:
        lines.append(f"  {', '.join(flags)}")
    lines.append(f"  smallest Gamma at its control points: {cmd.min_gamma[0]:.3f}")
    if scene.recorded_twist is not None:
        r = scene.recorded_twist
        lines += [f"recorded (dashed): v = ({r[0]:.3f}, {r[1]:.3f}) m/s", f"  omega = {r[2]:+.3f} rad/s"]
    return "\n".join(lines)


def draw_field(scene, arrays, path, scenario_name: str) -> Path:
    """Draw the field picture of ``scene`` from ``arrays`` into the PNG ``path`` (written atomically:
    :func:`furniture_sim.plotting.save_atomically`); :data:`FIGSIZE_IN` at :data:`DPI`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    try:
        inside = (arrays.gamma < 1.0).any(axis=-1)
        if arrays.wall_gamma is not None and arrays.wall_gamma.shape[-1]:
            inside |= (arrays.wall_gamma < 1.0).any(axis=-1)
        _streamlines(fig, ax, arrays, inside, scene.params.limits.max_linear_speed)
        _walls(ax, scene, arrays)
        _neighbours(ax, scene, arrays)
        _agent(ax, scene, arrays)
        ax.text(0.01, 0.01, _twist_text(scene, arrays), transform=ax.transAxes, fontsize=SMALL_FONT, va="bottom",
                bbox=dict(facecolor="white", alpha=0.85, lw=0), zorder=7)
        ax.set_xlim(arrays.xs[0], arrays.xs[-1])
        ax.set_ylim(arrays.ys[0], arrays.ys[-1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m] (map)")
        ax.set_ylabel("y [m] (map)")
        ax.legend(loc="upper right", fontsize=SMALL_FONT)
        ax.set_title(f"{scenario_name}: {scene.names[scene.agent]} at t = {scene.t_s:.2f} s ({scene.origin}), "
                     f"{scene.law}\n{FIELD_CAPTIONS[arrays.kind]}\ncontours: Gamma of each neighbour (its "
                     "footprint inflated by its margin), as the law sees it", fontsize=SMALL_FONT + 1)
        return save_atomically(fig, path, dpi=DPI)
    finally:
        plt.close(fig)
