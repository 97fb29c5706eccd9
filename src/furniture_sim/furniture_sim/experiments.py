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
from typing import Sequence

import numpy as np

from furniture_dsm.controller import compute_twists
from furniture_dsm.params import Params, config_dir

from .campaign import code_hash, version_line
from .metrics import pair_clearance
from .plotting import save_atomically, trajectory_footprints
from .scenario import Scenario, load_scenario
from .simulator import Simulation, Trajectory, simulate

__all__ = [
    "FIG6_SCENARIOS",
    "FIG7_SCENARIO",
    "FIG7_ALGORITHMS",
    "simulate_mixed",
    "passive_push",
    "Fig6Result",
    "Fig7Result",
    "run_fig6",
    "run_fig7",
    "run_experiments",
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


def simulate_mixed(scenario: Scenario, params: Params, algorithms: dict[str, str], default: str) -> Trajectory:
    """Run ``scenario`` with a law per agent (``algorithms``: name -> law; others ``default``).

    The same two-phase step as :func:`~furniture_sim.simulator.simulate` (every agent decides
    from one snapshot, then all move); it ends when every controlled agent has converged or at
    ``scenario.max_steps``. Returns the trajectory.
    """
    sim = Simulation(scenario, params, default)
    ctrl = np.flatnonzero(sim.controlled)
    laws = np.array([algorithms.get(scenario.agents[i].name, default) for i in ctrl])
    visible = ~np.eye(len(scenario.agents), dtype=bool)
    times, poses, twists = [], [], []
    for step in range(scenario.max_steps + 1):
        snapshot = sim.bodies.replace_state(pose=sim.pose, twist=sim.twist)
        twist = np.zeros_like(sim.twist)
        for law in np.unique(laws):
            idx = ctrl[laws == law]
            cmd = compute_twists(snapshot.take(idx), sim.goals[idx], snapshot, visible[idx], params, str(law))
            twist[idx] = cmd.twist
        for i in sim.scripted:
            twist[i] = scenario.agents[i].scripted_velocity(sim.t)
        times.append(sim.t)
        poses.append(sim.pose.copy())
        twists.append(twist)
        if sim.converged() or step == scenario.max_steps:
            break
        sim.advance(twist)
    return Trajectory.from_arrays(scenario, times, poses, twists)


def passive_push(traj: Trajectory, names: Sequence[str]) -> dict[str, float]:
    """Largest displacement (m) of each named agent's centre from its start over the run."""
    out = {}
    for name in names:
        i = list(traj.names).index(name)
        out[name] = float(np.max(np.hypot(*(traj.pose[:, i, :2] - traj.pose[0, i, :2]).T)))
    return out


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
            poly = fp.polygon(traj.pose[ti, i])
            ax.fill(poly[:, 0], poly[:, 1], color=col, alpha=0.15 + 0.6 * k / max(len(t_idx) - 1, 1), lw=0)
        m = fp.margin_polygon(traj.pose[0, i])
        ax.plot(np.r_[m[:, 0], m[0, 0]], np.r_[m[:, 1], m[0, 1]], "--", color=col, lw=0.6)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


@dataclass(frozen=True)
class Fig6Result:
    """Per setup: trajectory, distance series (m) bed-person and bed-chair, and their minima."""

    trajectories: dict
    to_person: dict
    to_chair: dict

    def min_person(self, label: str) -> float:
        return float(self.to_person[label].min())

    def min_chair(self, label: str) -> float:
        return float(self.to_chair[label].min())


def run_fig6(params: Params) -> Fig6Result:
    """Both Fig 6 setups with their scenario's law (drag-hdsm)."""
    trajs, person, chair = {}, {}, {}
    for label, name in FIG6_SCENARIOS.items():
        sc = _scenario(name)
        trajs[label] = simulate(sc, params, sc.algorithm).trajectory
        person[label] = _clearance_to(trajs[label], "bed", "person")
        chair[label] = _clearance_to(trajs[label], "bed", "chair")
    return Fig6Result(trajs, person, chair)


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
            push[(bed_law, passive_law)] = passive_push(traj, passive)
            if bed_law == passive_law:
                trajs[bed_law] = traj
    return Fig7Result(push, trajs, passive)


def _plot_fig6(res: Fig6Result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(FIG6_SCENARIOS)
    fig = plt.figure(figsize=(11, 7.5))
    axes = [fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2), fig.add_subplot(2, 1, 2)]
    for ax, label, tag in zip(axes, labels, "ab"):
        _draw(ax, res.trajectories[label], f"({tag}) {label}")
    ax = axes[2]
    for label, style in zip(labels, ("--", "-")):
        t = res.trajectories[label].t
        ax.plot(t, res.to_person[label], style, color="gold", label=f"to person, {label}")
        ax.plot(t, res.to_chair[label], style, color="tab:red", label=f"to chair, {label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance between footprints [m]")
    ax.set_title("(c) distance from the bed to the person (yellow) and the chair (red)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_atomically(fig, path, dpi=110)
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


def _markdown(f6: Fig6Result, f7: Fig7Result) -> str:
    labels = list(FIG6_SCENARIOS)
    base, prio = labels
    change = 100.0 * (f6.min_person(prio) / f6.min_person(base) - 1.0)
    lines = [
        "# Qualitative experiments (Sec VII-B, VII-C)",
        "",
        "Made by `furniture-eval --experiments`; scenarios in `config/scenarios/`. Distances are between the",
        "true footprints (m).",
        "",
        f"- Version: {version_line()}; result-code hash `{code_hash()}`",
        "",
        "## Fig 6: priorities (drag-hdsm)",
        "",
        "![Fig 6](fig6.png)",
        "",
        "| setup | min distance bed-person [m] | min distance bed-chair [m] | steps |",
        "|---|---:|---:|---:|",
    ]
    for label in labels:
        lines.append(f"| {label} | {f6.min_person(label):.3f} | {f6.min_chair(label):.3f} | "
                     f"{len(f6.trajectories[label].t) - 1} |")
    lines += [
        "",
        f"Raising the person's priority changes the smallest bed-person distance by {change:+.0f} %.",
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


def run_experiments(params: Params, out: Path) -> str:
    """Run Fig 6 and Fig 7, write ``fig6.png``, ``fig7.png`` and ``experiments.md`` to ``out``.

    Returns a short text summary (what the command prints).
    """
    out = Path(out)
    f6 = run_fig6(params)
    f7 = run_fig7(params)
    _plot_fig6(f6, out / "fig6.png")
    _plot_fig7(f7, out / "fig7.png")
    text = _markdown(f6, f7)
    tmp = out / ".experiments.md.tmp"
    tmp.write_text(text)
    tmp.replace(out / "experiments.md")
    base, prio = list(FIG6_SCENARIOS)
    lines = [f"fig6: min distance bed-person {f6.min_person(base):.3f} m ({base}), "
             f"{f6.min_person(prio):.3f} m ({prio})"]
    for law in FIG7_ALGORITHMS:
        pushes = ", ".join(f"{k} {v:.2f} m" for k, v in f7.push[(law, law)].items())
        lines.append(f"fig7 [{law}]: pushed {pushes}")
    lines.append(f"wrote {out / 'fig6.png'}, {out / 'fig7.png'}, {out / 'experiments.md'}")
    return "\n".join(lines)
