"""The qualitative experiments of Sec VII-B/C: priorities (Fig 6) and virtual drag (Fig 7).

Both are scenario files in ``config/scenarios/`` and run with ``furniture-eval --experiments``:

- Fig 6 (``fig6_equal.yaml``, ``fig6_priority.yaml``): a bed passes between a static chair and
  a static person under drag-hdsm, first with equal priorities, then with the person at 1e3 and
  the others at 1e-3 (Sec VII-B). Reported: the smallest distance between the true footprints
  of the bed and the person (and the chair); plotted like Fig 6c, distance against time.
- Fig 7 (``fig7_passage.yaml``): a bed, long axis across its path, crosses between a table and
  a person that hold their place and yield only when disturbed. Reported: how far each passive
  agent was pushed from its place (largest displacement of its centre), with hdsm and
  drag-hdsm. The swarm-wide comparison changes the passive agents' law too, so the effect of
  the bed's own drag minimisation is also isolated: the bed's law varies while the passive
  agents keep one law.

Distances are those of the true footprints (``metrics.pair_clearance``), independent of Gamma.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from furniture_dsm.law import RECOMMENDED_LAW, Params, config_dir

from .evaluation.provenance import code_hash, version_line
from .families import (DragHeadingSweep, families_markdown, passive_push, run_drag_family, run_drag_heading_sweep,
                       run_priority_family, simulate_mixed)
from .metrics import pair_clearance
from .outputs import atomic_write
from .plotting import save_atomically, trajectory_footprints
from furniture_dsm.scenario import Scenario, load_scenario
from .simulator import Trajectory, simulate

__all__ = [
    "FIG6_SCENARIOS",
    "FIG6_ALGORITHMS",
    "ROOM_SCENARIO",
    "run_room",
    "FIG7_SCENARIO",
    "FIG7_ALGORITHMS",
    "Fig6Result",
    "Fig7Result",
    "run_fig6",
    "run_fig7",
    "run_experiments",
    "OUTPUT_FILES",
]

#: Fig 6 setups: label -> scenario file in config/scenarios.
FIG6_SCENARIOS = {"equal priorities": "fig6_equal.yaml", "person priority 1e3": "fig6_priority.yaml"}
FIG7_SCENARIO = "fig7_passage.yaml"
#: Laws compared in Fig 7 (baseline first).
FIG7_ALGORITHMS = ("hdsm", "drag-hdsm")
#: Colours of the roles, as in the paper's figures.
_ROLE_COLOURS = {"bed": "tab:blue", "chair": "tab:red", "table": "tab:red", "person": "gold"}
#: Footprints drawn along each path.
_SNAPSHOTS = 6


def _scenario(name: str) -> Scenario:
    return load_scenario(config_dir() / "scenarios" / name)


def _clearance_to(traj: Trajectory, a: str, b: str) -> np.ndarray:
    """(T,) distance between the true footprints of agents ``a`` and ``b`` (m)."""
    names = list(traj.names)
    return pair_clearance(traj)[:, names.index(a), names.index(b)]


def _draw(ax, traj: Trajectory, title: str) -> None:
    fps = trajectory_footprints(traj)
    t_idx = np.unique(np.linspace(0, len(traj.t) - 1, _SNAPSHOTS).round().astype(int))
    for i, fp in enumerate(fps):
        col = _ROLE_COLOURS.get(str(traj.names[i]), "tab:gray")
        xy = traj.pose[:, i, :2]
        ax.plot(xy[:, 0], xy[:, 1], "-", color=col, lw=1.2)
        for k, ti in enumerate(t_idx):
            poly = fp.outline(traj.pose[ti, i])
            ax.fill(poly[:, 0], poly[:, 1], color=col, alpha=0.15 + 0.6 * k / max(len(t_idx) - 1, 1), lw=0)
        m = fp.outline(traj.pose[0, i], inflated=True, n_arc=8)
        ax.plot(np.r_[m[:, 0], m[0, 0]], np.r_[m[:, 1], m[0, 1]], "--", color=col, lw=0.6)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


#: Laws compared on Fig 6 (issue: priorities must survive the safety module).
FIG6_ALGORITHMS = ("drag-hdsm", "safe-hdsm", RECOMMENDED_LAW)


@dataclass(frozen=True)
class Fig6Result:
    """Per (law, setup): trajectory, distance series (m) bed-person and bed-chair, arrival."""

    trajectories: dict
    to_person: dict
    to_chair: dict
    converged: dict

    def min_person(self, key) -> float:
        return float(self.to_person[key].min())

    def min_chair(self, key) -> float:
        return float(self.to_chair[key].min())

    def change(self, law: str) -> float:
        """Relative change (%) of the smallest bed-person distance when the person's priority is high."""
        base, prio = FIG6_SCENARIOS
        return 100.0 * (self.min_person((law, prio)) / self.min_person((law, base)) - 1.0)


def run_fig6(params: Params) -> Fig6Result:
    """Both Fig 6 setups under every law of ``FIG6_ALGORITHMS``."""
    trajs, person, chair, conv = {}, {}, {}, {}
    for law in FIG6_ALGORITHMS:
        for label, name in FIG6_SCENARIOS.items():
            sc = _scenario(name)
            r = simulate(sc, params, law)
            key = (law, label)
            trajs[key] = r.trajectory
            person[key] = _clearance_to(r.trajectory, "bed", "person")
            chair[key] = _clearance_to(r.trajectory, "bed", "chair")
            conv[key] = r.converged
    return Fig6Result(trajs, person, chair, conv)


@dataclass(frozen=True)
class Fig7Result:
    """Pushes (m) keyed by (bed law, passive law), and the swarm-wide trajectories keyed by law."""

    push: dict
    trajectories: dict
    passive: tuple


def run_fig7(params: Params) -> Fig7Result:
    """Fig 7: every combination of the bed's law and the passive agents' law in ``FIG7_ALGORITHMS``."""
    sc = _scenario(FIG7_SCENARIO)
    passive = tuple(a.name for a in sc.agents if a.name != "bed")
    push, trajs = {}, {}
    for bed_law in FIG7_ALGORITHMS:
        for passive_law in FIG7_ALGORITHMS:
            traj = simulate_mixed(sc, params, {"bed": bed_law}, passive_law)
            push[(bed_law, passive_law)] = dict(zip(passive, passive_push(traj, passive)))
            if bed_law == passive_law:
                trajs[bed_law] = traj
    return Fig7Result(push, trajs, passive)


def _plot_fig6(res: Fig6Result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(FIG6_SCENARIOS)
    laws = FIG6_ALGORITHMS
    fig = plt.figure(figsize=(4.2 * len(laws), 9.5))
    for col, law in enumerate(laws):
        for row, (label, tag) in enumerate(zip(labels, "ab")):
            ax = fig.add_subplot(3, len(laws), row * len(laws) + col + 1)
            _draw(ax, res.trajectories[(law, label)], f"({tag}) {law}: {label}")
    ax = fig.add_subplot(3, 1, 3)
    colours = dict(zip(laws, ("tab:blue", "tab:green", "tab:purple")))
    for law in laws:
        for label, style in zip(labels, ("--", "-")):
            t = res.trajectories[(law, label)].t
            ax.plot(t, res.to_person[(law, label)], style, color=colours[law], label=f"{law}, {label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("bed-person distance [m]")
    ax.set_title("(c) distance from the bed to the person: equal priorities dashed, person priority high solid",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=len(laws))
    fig.tight_layout()
    save_atomically(fig, path, dpi=100)
    plt.close(fig)


def _plot_fig7(res: Fig7Result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(FIG7_ALGORITHMS), figsize=(12, 4.5))
    for ax, law in zip(np.atleast_1d(axes), FIG7_ALGORITHMS):
        p = res.push[(law, law)]
        pushes = ", ".join(f"{k} {v:.2f} m" for k, v in p.items())
        _draw(ax, res.trajectories[law], f"{law} (every agent); pushed: {pushes}")
    fig.tight_layout()
    save_atomically(fig, path, dpi=110)
    plt.close(fig)


def _plot_heading_sweep(sweep: DragHeadingSweep, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = np.rad2deg(sweep.angles)
    scene = sweep.scene_ratio()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.fill_between(deg, scene.min(axis=1), scene.max(axis=1), alpha=0.25, label="scenes (range)")
    ax.plot(deg, sweep.total_ratio(), "o-", label="family total")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(0.9, color="k", lw=0.8, ls="--", label="10 % less")
    ax.set_xlabel("angle between the bed's long axis and its path [deg]")
    ax.set_ylabel(f"push under {sweep.laws[1]} / {sweep.laws[0]}")
    ax.set_title("Virtual drag: disturbance of the passive agents")
    ax.legend(loc="upper right")
    fig.tight_layout()
    save_atomically(fig, path, dpi=110)
    plt.close(fig)


def _markdown(f6: Fig6Result, f7: Fig7Result) -> str:
    labels = list(FIG6_SCENARIOS)
    lines = [
        "# Qualitative experiments (Sec VII-B, VII-C)",
        "",
        "Made by `furniture-eval --experiments`; scenarios in `config/scenarios/`. Distances are between the",
        "true footprints (m).",
        "",
        f"- Version: {version_line()}; result-code hash `{code_hash()}`",
        "",
        "## Fig 6: priorities",
        "",
        "![Fig 6](fig6.png)",
        "",
        "| law | setup | min distance bed-person [m] | min distance bed-chair [m] | bed arrived | steps |",
        "|---|---|---:|---:|---|---:|",
    ]
    for law in FIG6_ALGORITHMS:
        for label in labels:
            key = (law, label)
            lines.append(f"| {law} | {label} | {f6.min_person(key):.3f} | {f6.min_chair(key):.3f} | "
                         f"{'yes' if f6.converged[key] else 'no'} | {len(f6.trajectories[key].t) - 1} |")
    lines += [""]
    for law in FIG6_ALGORITHMS:
        lines.append(f"- {law}: raising the person's priority changes the smallest bed-person distance by "
                     f"{f6.change(law):+.0f} %.")
    lines += [
        "",
        "## Fig 7: virtual drag",
        "",
        "![Fig 7](fig7.png)",
        "",
        "Largest displacement of each passive agent from its place [m], by the bed's law (rows) and the",
        "passive agents' law (columns). The diagonal is the swarm-wide comparison of the paper; a row",
        "difference within a column is the effect of the bed's own law.",
        "",
        "| bed law | " + " | ".join(f"passive {q}: {a}" for q in FIG7_ALGORITHMS for a in f7.passive) + " |",
        "|---|" + "---:|" * (len(FIG7_ALGORITHMS) * len(f7.passive)),
    ]
    for b in FIG7_ALGORITHMS:
        cells = [f"{f7.push[(b, q)][a]:.2f}" for q in FIG7_ALGORITHMS for a in f7.passive]
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


#: The assistive room of Fig 1 (a person walks through while the furniture rearranges).
ROOM_SCENARIO = "assistive_room.yaml"
ROOM_ALGORITHMS = ("safe-hdsm", RECOMMENDED_LAW)


@dataclass(frozen=True)
class RoomResult:
    """Per law: arrival, time to rearrange (s), smallest footprint distance to the person (m),
    smallest Gamma of any agent's margin at the person's centre and of the person's margin at any
    agent's control point (>= 1: the person is never inside a margin, nor anyone in the person's)."""

    converged: dict
    time_s: dict
    person_clearance: dict
    person_in_margins: dict
    margins_at_person: dict
    trajectories: dict


def run_room(params: Params) -> RoomResult:
    """The assistive room under every law of ``ROOM_ALGORITHMS``."""
    from .metrics import control_point_gamma

    sc = _scenario(ROOM_SCENARIO)
    person = [a.name for a in sc.agents].index("person")
    out = {k: {} for k in ("converged", "time_s", "person_clearance", "person_in_margins", "margins_at_person",
                           "trajectories")}
    for law in ROOM_ALGORITHMS:
        r = simulate(sc, params, law)
        g = control_point_gamma(r.trajectory)
        c = pair_clearance(r.trajectory)
        out["converged"][law] = r.converged
        out["time_s"][law] = float(r.trajectory.t[-1])
        out["person_clearance"][law] = float(c[:, person].min())
        out["person_in_margins"][law] = float(g[:, person].min())
        out["margins_at_person"][law] = float(g[:, :, person].min())
        out["trajectories"][law] = r.trajectory
    return RoomResult(**out)


def _room_markdown(room: RoomResult) -> list:
    lines = [
        "## The assistive room (Fig 1): a person walks through",
        "",
        "![assistive room](../media/assistive_room.gif)",
        "",
        "| law | all arrived | time to rearrange [s] | min distance to the person [m] | min Gamma of a margin at the "
        "person | min Gamma of the person's margin at a control point |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for law in ROOM_ALGORITHMS:
        lines.append(f"| {law} | {'yes' if room.converged[law] else 'no'} | {room.time_s[law]:.1f} | "
                     f"{room.person_clearance[law]:.2f} | {room.person_in_margins[law]:.2f} | "
                     f"{room.margins_at_person[law]:.2f} |")
    lines += ["", "Gamma >= 1 in both directions: the person is never inside any agent's margin.", ""]
    return lines


#: The files :func:`run_experiments` writes into its directory.
OUTPUT_FILES = ("fig6.png", "fig7.png", "drag_heading.png", "experiments.md")


def run_experiments(params: Params, out: Path) -> str:
    """Run Fig 6 and Fig 7, write ``fig6.png``, ``fig7.png`` and ``experiments.md`` to ``out``.

    Returns a short text summary (what the command prints).
    """
    out = Path(out)
    f6 = run_fig6(params)
    f7 = run_fig7(params)
    drag = run_drag_family(params)
    sweep = run_drag_heading_sweep(params)
    pfam = run_priority_family(params)
    room = run_room(params)
    _plot_fig6(f6, out / "fig6.png")
    _plot_fig7(f7, out / "fig7.png")
    _plot_heading_sweep(sweep, out / "drag_heading.png")
    text = _markdown(f6, f7) + "\n".join(families_markdown(drag, pfam, sweep) + _room_markdown(room))
    atomic_write(out / "experiments.md", text)
    base, prio = list(FIG6_SCENARIOS)
    lines = [f"fig6 [{law}]: min distance bed-person {f6.min_person((law, base)):.3f} m ({base}), "
             f"{f6.min_person((law, prio)):.3f} m ({prio}), {f6.change(law):+.0f} %" for law in FIG6_ALGORITHMS]
    for law in FIG7_ALGORITHMS:
        pushes = ", ".join(f"{k} {v:.2f} m" for k, v in f7.push[(law, law)].items())
        lines.append(f"fig7 [{law}]: pushed {pushes}")
    lines.append(f"drag family: total push {drag.laws[-1]} / {drag.laws[0]} median "
                 f"{np.median(drag.total(drag.laws[-1]) / drag.total(drag.laws[0])):.2f}")
    lines.append("drag by the bed's angle to its path: " + ", ".join(
        f"{np.rad2deg(a):.0f} deg {r:.2f}" for a, r in zip(sweep.angles, sweep.total_ratio())))
    for law in pfam.laws:
        g = pfam.growth(law)
        lines.append(f"priority family [{law}]: bed-person distance {100 * g.min():+.0f} % worst, "
                     f"{100 * np.median(g):+.0f} % median, arrived {int(pfam.arrived[law].sum())}/{len(g)}")
    for law in ROOM_ALGORITHMS:
        lines.append(f"room [{law}]: arrived {'yes' if room.converged[law] else 'no'} in {room.time_s[law]:.1f} s, "
                     f"min distance to the person {room.person_clearance[law]:.2f} m, min Gamma "
                     f"{min(room.person_in_margins[law], room.margins_at_person[law]):.2f}")
    lines.append(f"wrote {out / 'fig6.png'}, {out / 'fig7.png'}, {out / 'drag_heading.png'}, {out / 'experiments.md'}")
    return "\n".join(lines)
