"""The paper's qualitative claims on generated families of scenes, not on one scene each.

- Virtual drag (Sec V, Fig 7): a bed, its long axis across its path, crosses between two passive
  agents (people, a child, a table, a cart, a chair) that hold their place and yield only when
  disturbed. The family varies the gap, the passive kinds, their margins, the bed's heading and
  its offset. Claim (swarm-wide, every agent on the same law): under drag-hdsm no passive agent is
  pushed further than under hdsm, and all of them together at least 10 % less; and a passive
  single-point body (a circle with its control point at its centre) behaves the same under both
  laws (the bed's law fixed, only that body's law changed: the same trajectory).
- Priorities (Sec III, Fig 6): a bed passes between a static chair and a static person with the
  room to do so (3.2-3.8 m between their edges; margins 0.5-0.6 m); the family varies the gap, the
  margins, which side the person stands and the bed's offset. Claim, with the person's priority
  1e3 and the others 1e-3 (Sec VII-B), against equal priorities, under safe-hdsm and yield-hdsm:
  the smallest bed-person distance grows by at least 20 % in every scene and 30 % at the median,
  the bed arrives, no margin is entered, and the bed passes on the chair's (low-priority) side.

Distances are those of the true footprints (``metrics.pair_clearance``). ``furniture-eval
--experiments`` writes the families' tables into ``docs/experiments``; ``tests/test_families.py``
checks the claims.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from furniture_dsm.law import Params

from .metrics import compute_metrics, pair_clearance
from furniture_dsm.scenario import Scenario, scenario_from_dict
from .simulator import Simulation, Trajectory, run, simulate

__all__ = ["PASSIVE_KINDS", "drag_family", "priority_family", "DragFamily", "DragHeadingSweep", "PriorityFamily",
           "run_drag_family", "run_drag_heading_sweep",
           "run_priority_family", "simulate_mixed", "passive_push", "families_markdown", "heading_sweep_markdown"]

#: Passive agents of the drag family: name -> footprint fields.
PASSIVE_KINDS = {
    "person": dict(shape="circle", radius=0.3),
    "child": dict(shape="circle", radius=0.22),
    "table": dict(shape="rectangle", length=1.2, width=0.6),
    "cart": dict(shape="rectangle", length=0.8, width=0.5),
    "chair": dict(shape="rectangle", length=0.6, width=0.6),
}
_PAIRS = (("table", "person"), ("cart", "person"), ("person", "child"), ("chair", "person"), ("table", "child"),
          ("cart", "chair"))
#: Step budget of a family scene (the campaign's: 50 s).
MAX_STEPS = 1000
BED = dict(shape="rectangle", length=2.0, width=1.0, margin=0.9)


def _half_width(kind: str) -> float:
    d = PASSIVE_KINDS[kind]
    return float(d["radius"] if "radius" in d else d["width"] / 2.0)


def drag_family(n: int = 36, seed: int = 0, heading: Optional[float] = None) -> list[Scenario]:
    """Fig-7-like scenes: the bed from x = -5 to +5 m across the passive agents at x = 0.

    Gap between the passive footprints' edges 2.6-4.0 m, margins 0.5-0.7 m, the bed's heading
    pi/2 +- 0.35 rad (its long axis across its path), its offset +-0.3 m; passive kinds cycle
    through six pairs, which side each stands on is drawn. With ``heading`` (rad, the angle
    between the bed's long axis and its path) every bed starts and ends at +-``heading``, the
    other draws unchanged (:func:`run_drag_heading_sweep`).
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        a, b = _PAIRS[i % len(_PAIRS)]
        gap = rng.uniform(2.6, 4.0)
        ma, mb = rng.uniform(0.5, 0.7, 2)
        heading_i = np.pi / 2 + rng.uniform(-0.35, 0.35)
        if heading is not None:
            heading_i = heading if heading_i >= np.pi / 2 else -heading
        offset = rng.uniform(-0.3, 0.3)
        ya, yb = -(gap / 2 + _half_width(a)), gap / 2 + _half_width(b)
        if rng.random() < 0.5:
            a, b, ya, yb = b, a, -yb, -ya
        agents = [dict(name="bed", **BED, start=[-5.0, offset, heading_i], goal=[5.0, offset, heading_i]),
                  dict(name="p1", **PASSIVE_KINDS[a], margin=float(ma), start=[0.0, float(ya), 0.0]),
                  dict(name="p2", **PASSIVE_KINDS[b], margin=float(mb), start=[0.0, float(yb), 0.0])]
        out.append(scenario_from_dict(dict(dt=0.05, max_steps=MAX_STEPS, agents=agents), f"drag_family[{i}]"))
    return out


def priority_family(n: int = 36, seed: int = 1, priority: bool = True) -> list[Scenario]:
    """Fig-6-like scenes: the bed from x = -5 to +5 m between a chair and a person at x = 0.

    3.2-3.8 m between the chair's and the person's edges, margins 0.5-0.6 m, the person on
    alternating sides, the bed's offset +-0.3 m. With ``priority`` the person has 1e3 and the others
    1e-3 (Sec VII-B), else all 1. The same draws either way, so scene i differs only in priorities.
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gap = rng.uniform(3.2, 3.8)
        mc, mp = rng.uniform(0.5, 0.6, 2)
        side = 1.0 if i % 2 == 0 else -1.0
        offset = rng.uniform(-0.3, 0.3)
        low, high = (1e-3, 1e3) if priority else (1.0, 1.0)
        agents = [dict(name="bed", **BED, priority=low, start=[-5.0, offset, 0.0], goal=[5.0, offset, 0.0]),
                  dict(name="chair", shape="rectangle", length=0.6, width=0.6, margin=float(mc), priority=low,
                       start=[0.0, -side * (gap / 2 + 0.3), 0.0], controlled=False),
                  dict(name="person", shape="circle", radius=0.3, margin=float(mp), priority=high,
                       start=[0.0, side * (gap / 2 + 0.3), 0.0], controlled=False)]
        out.append(scenario_from_dict(dict(dt=0.05, max_steps=MAX_STEPS, agents=agents), f"priority_family[{i}]"))
    return out


def simulate_mixed(scenario: Scenario, params: Params, laws: dict, default: str) -> Trajectory:
    """Run ``scenario`` with a law per agent (``laws``: name -> law; others ``default``).

    The same two-phase step as :func:`~furniture_sim.simulator.simulate` (every agent decides from one
    snapshot, then all move; :func:`~furniture_sim.simulator.run` of a :class:`Simulation` given the laws);
    it ends when every controlled agent has converged or at ``scenario.max_steps``.
    """
    per_body = [laws.get(a.name, default) for a in scenario.agents]
    return run(Simulation(scenario, params, default, laws=per_body), scenario, stop_when_still=False).trajectory


def passive_push(traj: Trajectory, names: Sequence[str]) -> np.ndarray:
    """(len(names),) largest displacement (m) of each named agent's centre from its start."""
    out = []
    for name in names:
        i = list(traj.names).index(name)
        out.append(float(np.max(np.hypot(*(traj.pose[:, i, :2] - traj.pose[0, i, :2]).T))))
    return np.array(out)


@dataclass(frozen=True)
class DragFamily:
    """The drag family's results.

    ``push[law]`` (S, 2) m: each passive agent's largest displacement, every agent on ``law``.
    ``kinds`` (S, 2): the passive kinds. ``single_point_difference`` m: the largest difference, over
    the family, of a circle's trajectory when only its own law changes from hdsm to drag-hdsm (the bed
    on drag-hdsm, the other passive on hdsm). ``bed_arrived[law]`` (S,) bool.
    """

    laws: tuple
    push: dict
    kinds: np.ndarray
    single_point_difference: float
    bed_arrived: dict

    def total(self, law: str) -> np.ndarray:
        return self.push[law].sum(axis=1)


def run_drag_family(params: Params, n: int = 36, seed: int = 0, laws=("hdsm", "drag-hdsm")) -> DragFamily:
    """Every scene of :func:`drag_family` under every law in ``laws`` (swarm-wide), and the single-point check."""
    scenes = drag_family(n, seed)
    push = {law: [] for law in laws}
    arrived = {law: [] for law in laws}
    kinds, diffs = [], []
    for sc in scenes:
        kinds.append([a.footprint.kind for a in sc.agents[1:]])
        for law in laws:
            r = simulate(sc, params, law, stop_when_still=False)
            push[law].append(passive_push(r.trajectory, ("p1", "p2")))
            arrived[law].append(bool(r.converged))
        for a in sc.agents[1:]:
            if len(a.footprint.control_points) == 1 and not np.any(a.footprint.control_points_array):
                base = {"bed": "drag-hdsm"}
                ta = simulate_mixed(sc, params, {**base, a.name: "hdsm"}, "hdsm")
                tb = simulate_mixed(sc, params, {**base, a.name: "drag-hdsm"}, "hdsm")
                i = [b.name for b in sc.agents].index(a.name)
                k = min(len(ta.t), len(tb.t))
                diffs.append(float(np.abs(ta.pose[:k, i, :2] - tb.pose[:k, i, :2]).max()))
    return DragFamily(tuple(laws), {k: np.array(v) for k, v in push.items()}, np.array(kinds),
                      max(diffs, default=0.0), {k: np.array(v) for k, v in arrived.items()})


@dataclass(frozen=True)
class DragHeadingSweep:
    """The drag family's claim against the angle between the bed's long axis and its path.

    ``angles`` (A,) rad; ``push[law]`` (A, S, 2) m: each passive agent's largest displacement, every
    agent on ``law``.
    """

    laws: tuple
    angles: np.ndarray
    push: dict

    def total_ratio(self) -> np.ndarray:
        """(A,) the family's total push under the second law over the first."""
        a, b = (self.push[k].sum(axis=(1, 2)) for k in self.laws)
        return b / a

    def scene_ratio(self) -> np.ndarray:
        """(A, S) each scene's total push under the second law over the first."""
        a, b = (self.push[k].sum(axis=2) for k in self.laws)
        return b / a

    def pushed_further(self, tol: float = 1e-3) -> np.ndarray:
        """(A,) how many passive agents the second law pushes further than the first (by > ``tol`` m)."""
        a, b = (self.push[k] for k in self.laws)
        return (b > a + tol).sum(axis=(1, 2))


def run_drag_heading_sweep(params: Params, angles_deg: Sequence[float] = (0, 15, 30, 45, 60, 75, 90), n: int = 12,
                           seed: int = 5, laws=("hdsm", "drag-hdsm")) -> DragHeadingSweep:
    """:func:`drag_family` (``n`` scenes, ``seed``) with the bed at each angle of ``angles_deg`` to its path."""
    push = {law: [] for law in laws}
    for deg in angles_deg:
        scenes = drag_family(n, seed, heading=float(np.deg2rad(deg)))
        for law in laws:
            push[law].append([passive_push(simulate(sc, params, law, stop_when_still=False).trajectory, ("p1", "p2"))
                              for sc in scenes])
    return DragHeadingSweep(tuple(laws), np.deg2rad(np.asarray(angles_deg, dtype=float)),
                            {k: np.array(v) for k, v in push.items()})


@dataclass(frozen=True)
class PriorityFamily:
    """The priority family's results, per law: (S,) arrays.

    ``clearance_equal``, ``clearance_priority`` m: smallest bed-person distance with equal priorities
    and with the person's high; ``arrived``, ``min_gamma`` (smallest Gamma of any margin at any control
    point, both runs), ``chair_side`` (the bed passed the person on the chair's side).
    """

    laws: tuple
    clearance_equal: dict
    clearance_priority: dict
    arrived: dict
    min_gamma: dict
    chair_side: dict

    def growth(self, law: str) -> np.ndarray:
        """(S,) relative growth of the smallest bed-person distance."""
        return self.clearance_priority[law] / self.clearance_equal[law] - 1.0


def _passes_on_chair_side(traj: Trajectory) -> bool:
    names = list(traj.names)
    bed, chair, person = (names.index(k) for k in ("bed", "chair", "person"))
    x = traj.pose[:, bed, 0] - traj.pose[0, person, 0]
    k = int(np.argmax(x >= 0.0))
    if x[k] < 0.0:
        return False  # never passed the person
    side = np.sign(traj.pose[0, chair, 1] - traj.pose[0, person, 1])
    return bool(np.sign(traj.pose[k, bed, 1] - traj.pose[0, person, 1]) == side)


def run_priority_family(params: Params, n: int = 36, seed: int = 1,
                        laws=("safe-hdsm", "yield-hdsm")) -> PriorityFamily:
    """Every scene of :func:`priority_family` with equal and with high person priority, per law."""
    equal, high = priority_family(n, seed, priority=False), priority_family(n, seed, priority=True)
    out = {k: {law: [] for law in laws} for k in ("ce", "cp", "arr", "g", "side")}
    for law in laws:
        for sc_e, sc_p in zip(equal, high):
            re, rp = simulate(sc_e, params, law), simulate(sc_p, params, law)
            out["ce"][law].append(float(pair_clearance(re.trajectory)[:, 0, 2].min()))
            out["cp"][law].append(float(pair_clearance(rp.trajectory)[:, 0, 2].min()))
            out["arr"][law].append(bool(rp.converged))
            out["g"][law].append(min(compute_metrics(re.trajectory, params).min_gamma,
                                     compute_metrics(rp.trajectory, params).min_gamma))
            out["side"][law].append(_passes_on_chair_side(rp.trajectory))
    arr = {k: {law: np.array(v) for law, v in d.items()} for k, d in out.items()}
    return PriorityFamily(tuple(laws), arr["ce"], arr["cp"], arr["arr"], arr["g"], arr["side"])


def heading_sweep_markdown(sweep: DragHeadingSweep) -> list[str]:
    """The drag claim against the bed's angle to its path (docs/experiments/experiments.md)."""
    base, law = sweep.laws
    scene = sweep.scene_ratio()
    lines = [
        "### Where the drag claim holds: the bed's angle to its path",
        "",
        f"{scene.shape[1]} scenes of the drag family (same draws at every angle), the bed's long axis at a fixed "
        "angle to its path, start and goal. Every agent on the same law.",
        "",
        "![drag by heading](drag_heading.png)",
        "",
        f"| angle | total push {law} / {base} | median scene | worst scene | passive agents pushed further |",
        "|---:|---:|---:|---:|---:|",
    ]
    for k, a in enumerate(sweep.angles):
        lines.append(f"| {np.rad2deg(a):.0f} deg | {sweep.total_ratio()[k]:.2f} | {np.median(scene[k]):.2f} | "
                     f"{scene[k].max():.2f} | {int(sweep.pushed_further()[k])}/{2 * scene.shape[1]} |")
    lines += [
        "",
        "Virtual drag has work to do only when the bed would cross the passage broadside: from about 60 deg "
        "off its path drag-hdsm disturbs every passive agent less. A bed already within about 30 deg of its "
        "path has no drag to minimise, and drag-hdsm then pushes the passive agents somewhat *more* than hdsm: "
        "not the bed's drag heading but the soft decoupling (Eq 9-10) of the passive rectangles, whose way "
        "back to their place is modulated at the centre and again at the control points, so they hold their "
        "place less firmly than under hdsm (docs/interpretation.md #31).",
        "",
    ]
    return lines


def families_markdown(drag: DragFamily, prio: PriorityFamily, sweep: Optional[DragHeadingSweep] = None) -> list[str]:
    """The two families' tables (docs/experiments/experiments.md), and the drag heading sweep if given."""
    base, law = drag.laws[0], drag.laws[-1]
    ratio = drag.total(law) / drag.total(base)
    more = np.any(drag.push[law] > drag.push[base] + 1e-3, axis=1)
    lines = [
        "## Virtual drag on a family of Fig-7-like scenes",
        "",
        f"{len(ratio)} scenes (`furniture_sim.families.drag_family`): two passive agents among "
        f"{', '.join(PASSIVE_KINDS)}, 2.6-4.0 m apart, margins 0.5-0.7 m, the bed's heading pi/2 +- 0.35 rad "
        "and offset +- 0.3 m. Every agent on the same law (the paper's comparison).",
        "",
        "| law | total push, mean [m] | vs " + base + ": median | worst scene | scenes where a passive agent is "
        "pushed further | bed arrived |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in drag.laws:
        r = drag.total(name) / drag.total(base)
        worse = np.any(drag.push[name] > drag.push[base] + 1e-3, axis=1)
        lines.append(f"| {name} | {drag.total(name).mean():.3f} | {np.median(r):.2f} | {r.max():.2f} | "
                     f"{int(worse.sum())}/{len(r)} | {int(drag.bed_arrived[name].sum())}/{len(r)} |")
    lines += [
        "",
        f"- {law} pushes the passive agents {100 * (1 - np.median(ratio)):.0f} % less than {base} at the median "
        f"({100 * (1 - ratio.max()):.0f} % less in the worst scene); {int(more.sum())} scenes push any passive "
        "agent further.",
        f"- A passive single-point body (a person) under hdsm or drag-hdsm, the rest unchanged: its trajectory "
        f"differs by at most {drag.single_point_difference:.1e} m.",
        "",
        *(heading_sweep_markdown(sweep) if sweep is not None else []),
        "## Priorities on a family of Fig-6-like scenes",
        "",
        f"{len(prio.growth(prio.laws[0]))} scenes (`furniture_sim.families.priority_family`): a chair and a person "
        "3.2-3.8 m apart (edges), margins 0.5-0.6 m, the person on either side, the bed's offset +- 0.3 m; "
        "the person's priority 1e3 and the others 1e-3 against all equal.",
        "",
        "| law | growth of the smallest bed-person distance: worst | median | best | bed arrived | min Gamma | "
        "passed on the chair's side |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in prio.laws:
        g = prio.growth(name)
        lines.append(f"| {name} | {100 * g.min():+.0f} % | {100 * np.median(g):+.0f} % | {100 * g.max():+.0f} % | "
                     f"{int(prio.arrived[name].sum())}/{len(g)} | {prio.min_gamma[name].min():.2f} | "
                     f"{int(prio.chair_side[name].sum())}/{len(g)} |")
    lines.append("")
    return lines
