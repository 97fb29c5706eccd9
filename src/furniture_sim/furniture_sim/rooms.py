"""The ``rooms`` scene family (issue 26): hospital beds between walls, in three kinds of scene.

Scene ``index`` of the family is of kind ``ROOM_KINDS[index % 3]``; ``j = index // 3`` sets its size, and
every other quantity is drawn from the scene's stream (:func:`furniture_sim.generator.scenario_rng`
``(seed, n_agents, index)``), so a scene is a pure function of ``(seed, index)`` (its ``n_agents`` is
a function of ``index``: :meth:`RoomsConfig.size`; ``--agents`` does not apply to the family). Beds
are 2.1 m x 1.0 m with margin 0.9 m and the default control points (+-0.42 m), as the scenes of
config/scenarios; walls are 0.2 m thick.

- ``corridor``: two straight walls ``corridor_width`` apart (between their surfaces, uniform in
  [3.6, 5.0] m, margin 0.9 m), open at both ends; ``2 + j % 3`` beds (2, 3, 4) meet head-on: one
  group drives along +x, the other along -x (1+1, 2+1 or 1+2, 2+2), each group a column 3.0-3.5 m
  apart (centre to centre), each bed on its own lane (uniform across the free band) and keeping it;
  a column keeps its order, so beds of one group never need to pass each other.
- ``door``: a room 8-10 m x 7.2-9.2 m (inside its walls, margin 0.9 m) split across by a wall with a
  door 1.8-2.4 m wide (between the surfaces of its jambs) somewhere along it; one bed starts
  anywhere on one side (any heading) and has its goal anywhere on the other; a person (a circle of
  radius 0.3 m, margin 0.6 m, priority 1000, not controlled: it stands still) waits beside the
  door, 0.6-1.2 m from a jamb and 0.1-0.5 m off the wall, on either side. The straight line from
  the bed's start to its goal crosses the wall within the door (its centre at least half a bed's
  width inside each jamb): a goal straight behind the wall is a rest point of the modulation on
  the wall's margin (the attractor normal to the wall leaves no tangent speed; measured before
  the law's routing: 2 of 10 such scenes stalled there under yield-hdsm). The condition predates
  the routing (law.route) and is kept, so that the family's scenes stay those of its first results.
- ``ward``: a closed rectangular ward with ``2 k`` bays, ``k`` along each long wall (heads at the
  wall, 0.95-1.1 m from its surface; bays 2.2-2.6 m apart, centre to centre; an aisle of
  3.5-4.5 m between the feet of the two rows; the end bays 1.0-1.5 m from the end walls);
  ``4 + j % 7`` beds (4..10) stand in a random choice of the bays and are shuffled: each has its
  goal in a bay drawn at random from all of them (``ward_spare_bays`` = 2 more bays than beds, so
  some move into an empty bay, some into a bay another bed leaves; a bed may keep its own).

Why these sizes (the scenes must be feasible for the control points, not only for the footprints;
Gamma of a wall = 1 + the distance to its surface minus its margin, Gamma_stop = 1.1):

- Corridors from 3.6 m: two beds pass side by side when their axes are at least 0.5 + 0.9 = 1.4 m
  apart (a control point on one axis stays out of the other bed's margin), and each axis stays
  the wall's margin 0.9 m from its surface: ``W >= 2 * 0.9 + 1.4 = 3.2`` m with every Gamma at 1,
  3.5 m with every Gamma above Gamma_stop. A 3.0 m corridor (the issue's lower end) cannot be
  passed by two beds head-on without a virtual collision; it would measure the scene, not the law.
- Doors: a bed crosses a door on its axis, its control points ``W / 2`` from each jamb's surface,
  at Gamma ``1 + W / 2 - m``: with the walls' 0.9 m a door narrower than 1.8 m is closed to every
  control point and 1.8-2.0 m leaves Gamma <= 1.1 (the stop). The door's wall therefore takes
  margin ``min(0.8, W / 2 - 0.2)`` (0.7 m at 1.8 m; 0.8 m from 2.0 m, as config/scenarios/doorway.yaml),
  Gamma >= 1.2 on the door's axis. Below 0.8 m the margin is less than a bed's reach beyond its
  control points (0.80 m: a corner could touch a jamb with both points outside the margin); the
  footprint clearance of the campaign (results.csv ``min_wall_clearance_m``) shows whether it does.
- The person stands at least ``W / 2 + 0.6`` m from the door's axis: a bed on the axis has its side
  0.5 m off it, so its footprint keeps the person's centre out of the bed's margin (0.9 m) and the
  person's margin (0.6 + 0.3 m) off its control points.
- Wards: two beds pass in the aisle with their axes 1.4 m apart and 0.9 m from the parked beds' feet
  (3.2 m; 3.5 m with the stop's slack); bays 2.2 m apart leave 1.2 m between neighbours' sides.

Every scene is checked before it is returned: the scenario validator
(:func:`furniture_dsm.scenario.scenario_from_dict`: footprints apart, every bed at least the walls'
margins from them at its start and its goal) and, as the ``ours`` family's 0.8 m clearance does,
no control point of any agent at Gamma below ``min_gamma`` (1.4) of another agent's margin at the
starts or at the goals (the goal set is a rest point at the convergence tolerance). A draw that
fails is drawn again from the same stream (deterministic); the door kind's poses are drawn by
rejection, one candidate batch at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Iterator, Optional

import numpy as np

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Bodies, wrap_angle
from furniture_dsm.law.walls import Wall, footprint_wall_distance
from furniture_dsm.scenario import Scenario, scenario_from_dict
from furniture_dsm.spec import check_number

from .generator import SceneConfig
from .metrics import GammaProbe

__all__ = ["ROOM_KINDS", "RoomsConfig", "room_kind", "room_size", "min_gamma"]

#: The kinds of scene, in the order of the index (scene ``index`` is of kind ``ROOM_KINDS[index % 3]``).
ROOM_KINDS = ("corridor", "door", "ward")
#: Candidate poses drawn at once for the door kind's bed.
_BATCH = 64


def room_kind(index: int) -> str:
    """The kind of scene ``index`` of the family (``corridor``, ``door``, ``ward``)."""
    return ROOM_KINDS[int(index) % len(ROOM_KINDS)]


def room_size(index: int) -> int:
    """The number of agents of scene ``index``: corridors 2-4 beds, a door 1 bed and the person, wards 4-10 beds."""
    kind, j = room_kind(index), int(index) // len(ROOM_KINDS)
    return {"corridor": 2 + j % 3, "door": 2, "ward": 4 + j % 7}[kind]


@dataclass(frozen=True)
class RoomsConfig(SceneConfig):
    """Family ``rooms``: corridors, doors and wards (see the module for the scenes and why these sizes).

    Attributes
    ----------
    wall_thickness_m, wall_margin_m : m. Every wall's thickness (0.2) and margin (0.9; the door's wall:
        ``min(door_margin_m, door_width / 2 - door_slack_m)``).
    corridor_width_min_m, corridor_width_max_m : m. Corridor width between the walls' surfaces (3.6-5.0).
    door_width_min_m, door_width_max_m : m. Door width between its jambs' surfaces (1.8-2.4).
    door_margin_m : m. Margin of the door's wall when the door is wide enough (0.8).
    door_slack_m : m. Distance beyond its margin a control point on the door's axis keeps from a jamb (0.2:
        Gamma 1.2 there, above Gamma_stop 1.1).
    person_radius_m, person_margin_m, person_priority : the person beside the door (0.3 m, 0.6 m, 1000).
    ward_spare_bays : int >= 0. Bays of a ward beyond its beds (2; rounded up to an even count).
    min_gamma : >= 1. Smallest Gamma of any agent's margin at another agent's control point at the starts
        and at the goals (1.4).
    max_steps : the step budget written into the scenarios (1500, 75 s: a ward's last bed may wait for
        the others to clear its way).
    (length_m 2.1, width_m 1.0, margin_m 0.9: the beds; area_x_m, area_y_m are not used.)
    """

    family: ClassVar[str] = "rooms"
    plain: ClassVar[bool] = False

    length_m: float = 2.1
    max_steps: int = 1500
    wall_thickness_m: float = 0.2
    wall_margin_m: float = 0.9
    corridor_width_min_m: float = 3.6
    corridor_width_max_m: float = 5.0
    door_width_min_m: float = 1.8
    door_width_max_m: float = 2.4
    door_margin_m: float = 0.8
    door_slack_m: float = 0.2
    person_radius_m: float = 0.3
    person_margin_m: float = 0.6
    person_priority: float = 1000.0
    ward_spare_bays: int = 2
    min_gamma: float = 1.4

    def __post_init__(self):
        super().__post_init__()
        name = type(self).__name__
        for f in ("wall_thickness_m", "corridor_width_min_m", "door_width_min_m", "person_radius_m",
                  "person_priority"):
            check_number(getattr(self, f), name, f, gt=0.0)
        for f in ("wall_margin_m", "door_margin_m", "door_slack_m", "person_margin_m"):
            check_number(getattr(self, f), name, f, ge=0.0)
        check_number(self.corridor_width_max_m, name, "corridor_width_max_m", ge=self.corridor_width_min_m)
        check_number(self.door_width_max_m, name, "door_width_max_m", ge=self.door_width_min_m)
        check_number(self.ward_spare_bays, name, "ward_spare_bays", ge=0, integer=True)
        check_number(self.min_gamma, name, "min_gamma", ge=1.0)

    # -- the family's interface (furniture_sim.generator.SceneConfig) ----------------------------------------

    def keys(self, agents, scenarios: int) -> Iterator[tuple[int, int]]:
        """Scenes ``0 .. scenarios - 1``, each of its own size (``agents`` does not apply)."""
        return ((room_size(i), i) for i in range(scenarios))

    def kind(self, index: int) -> str:
        return room_kind(index)

    def scenario_dict(self, rng: np.random.Generator, n_agents: int, index: int, law: str) -> dict:
        """The scenario mapping of scene ``index`` from its stream ``rng``; ``n_agents`` must be
        :func:`room_size` ``(index)`` (``ValueError`` otherwise: a key of another family's shape)."""
        if n_agents != room_size(index):
            raise ValueError(f"rooms: scene {index} has {room_size(index)} agents, not {n_agents}")
        build = {"corridor": self._corridor, "door": self._door, "ward": self._ward}[room_kind(index)]
        j = int(index) // len(ROOM_KINDS)
        for _ in range(self.max_restarts):
            data = build(rng, n_agents, j)
            if data is not None:
                data = {"dt": self.dt_s, "max_steps": int(self.max_steps), "law": law, **data}
                if self._valid(data):
                    return data
        raise RuntimeError(f"rooms: no valid {room_kind(index)} scene {index} after {self.max_restarts} draws")

    def describe(self) -> str:
        return (f"rooms: corridors {self.corridor_width_min_m:g}-{self.corridor_width_max_m:g} m wide with 2-4 beds "
                f"head-on, doors {self.door_width_min_m:g}-{self.door_width_max_m:g} m wide with one bed and a "
                f"person beside the door, closed wards of 4-10 beds shuffled between bays (kind = index mod 3; "
                f"beds {self.length_m:g} x {self.width_m:g} m, margin {self.margin_m:g} m; walls "
                f"{self.wall_thickness_m:g} m thick, margin {self.wall_margin_m:g} m)")

    # -- pieces ----------------------------------------------------------------------------------------------

    def _bed(self, i: int, start, goal) -> dict:
        return {"name": f"bed{i}", "shape": "rectangle", "length": self.length_m, "width": self.width_m,
                "margin": self.margin_m, "start": [float(v) for v in start], "goal": [float(v) for v in goal]}

    def _wall(self, points, margin: Optional[float] = None) -> dict:
        return {"points": [[float(x), float(y)] for x, y in points], "thickness": self.wall_thickness_m,
                "margin": self.wall_margin_m if margin is None else float(margin)}

    def _box(self, hx: float, hy: float) -> dict:
        """A closed wall whose inner surface is the rectangle |x| <= hx, |y| <= hy (m)."""
        cx, cy = hx + self.wall_thickness_m / 2, hy + self.wall_thickness_m / 2
        return self._wall([(-cx, -cy), (cx, -cy), (cx, cy), (-cx, cy), (-cx, -cy)])

    def _valid(self, data: dict) -> bool:
        """The scenario validator passes and no control point is below ``min_gamma`` of another's margin
        at the starts or at the goals (an uncontrolled agent rests at its start)."""
        try:
            scenario = scenario_from_dict(data, "rooms")
        except ConfigError:
            return False
        return min_gamma(scenario) >= self.min_gamma

    # -- the kinds -------------------------------------------------------------------------------------------

    def _corridor(self, rng: np.random.Generator, n: int, j: int) -> dict:
        width = rng.uniform(self.corridor_width_min_m, self.corridor_width_max_m)
        left = n // 2 if n % 2 == 0 else n // 2 + int(rng.integers(0, 2))  # 3 beds: 2+1 or 1+2
        groups = (left, n - left)
        pitch = rng.uniform(3.0, 3.5)
        front = rng.uniform(3.5, 5.0)  # |x| of each column's first bed
        band = width / 2 - self.wall_margin_m - self.width_m / 2 - 0.05  # |y| of a bed's axis, off the margins
        beds, k = [], 0
        for side, count in zip((-1.0, 1.0), groups):  # side -1 starts on the left and drives along +x
            yaw = 0.0 if side < 0 else math.pi
            for q in range(count):
                y = rng.uniform(-band, band)
                start = (side * (front + q * pitch), y, yaw)
                goal = (-side * (front + (count - 1 - q) * pitch), y, yaw)  # a column keeps its order
                beds.append(self._bed(k, start, goal))
                k += 1
        end = front + (max(groups) - 1) * pitch + self.length_m / 2 + 1.5
        off = width / 2 + self.wall_thickness_m / 2
        return {"agents": beds, "walls": [self._wall([(-end, -off), (end, -off)]),
                                          self._wall([(-end, off), (end, off)])]}

    def _door(self, rng: np.random.Generator, n: int, j: int) -> Optional[dict]:
        hx = rng.uniform(4.0, 5.0)  # half the room's length (to the end walls' surfaces)
        depth = rng.uniform(3.5, 4.5)  # each side's depth, from the door's wall's surface to the outer wall's
        t = self.wall_thickness_m
        width = rng.uniform(self.door_width_min_m, self.door_width_max_m)
        door_margin = min(self.door_margin_m, width / 2 - self.door_slack_m)
        centre = rng.uniform(-hx + width / 2 + 2.0, hx - width / 2 - 2.0)  # room for the person beside the door
        hy = depth + t / 2
        walls = [self._box(hx, hy),
                 self._wall([(-hx - t / 2, 0.0), (centre - width / 2 - t / 2, 0.0)], door_margin),
                 self._wall([(centre + width / 2 + t / 2, 0.0), (hx + t / 2, 0.0)], door_margin)]
        start_side = 1.0 if rng.random() < 0.5 else -1.0  # the bed's start: above (+1) or below the wall
        person_side = 1.0 if rng.random() < 0.5 else -1.0  # the person: on the start's side or the goal's
        jamb = 1.0 if rng.random() < 0.5 else -1.0  # beside which jamb
        px = centre + jamb * (width / 2 + rng.uniform(0.6, 1.2))
        py = start_side * person_side * (t / 2 + self.person_radius_m + rng.uniform(0.1, 0.5))
        person = {"name": "person", "shape": "circle", "radius": self.person_radius_m, "margin": self.person_margin_m,
                  "priority": self.person_priority, "controlled": False, "start": [float(px), float(py), 0.0]}
        packed = [Wall(tuple(map(tuple, w["points"])), w["thickness"], w["margin"]) for w in walls]
        start = self._pose_in(rng, hx, (start_side * t / 2, start_side * hy), packed)
        if start is None:
            return None

        def through_door(cand: np.ndarray) -> np.ndarray:  # the straight line start-goal crosses the door
            cross = start[0] + (cand[:, 0] - start[0]) * start[1] / (start[1] - cand[:, 1])
            return np.abs(cross - centre) <= width / 2 - self.width_m / 2

        goal = self._pose_in(rng, hx, (-start_side * t / 2, -start_side * hy), packed, through_door)
        if goal is None:
            return None
        return {"agents": [self._bed(0, start, goal), person], "walls": walls}

    def _pose_in(self, rng: np.random.Generator, hx: float, ys: tuple, walls,
                 accept=None) -> Optional[np.ndarray]:
        """A bed pose with x in [-hx, hx], y between ``ys``, any yaw, its footprint at least each wall's
        margin (+ 0.05 m) from its surface and ``accept`` ((B, 3) poses -> (B,) bool) true of it; None
        after ``max_attempts`` candidates."""
        lo, hi = min(ys), max(ys)
        bed = self.footprint
        need = np.array([w.margin for w in walls]) + 0.05
        for _ in range(-(-self.max_attempts // _BATCH)):
            cand = np.column_stack([rng.uniform(-hx, hx, _BATCH), rng.uniform(lo, hi, _BATCH),
                                    wrap_angle(rng.uniform(-math.pi, math.pi, _BATCH))])
            d = footprint_wall_distance(cand, np.tile(bed.half_extents, (_BATCH, 1)),
                                        np.full(_BATCH, bed.body_rounding), walls)
            good = (d >= need).all(axis=1)
            ok = np.flatnonzero(good & accept(cand) if accept is not None else good)
            if ok.size:
                return cand[ok[0]]
        return None

    def _ward(self, rng: np.random.Generator, n: int, j: int) -> dict:
        per_row = -(-(n + self.ward_spare_bays) // 2)
        pitch = rng.uniform(2.2, 2.6)
        head = rng.uniform(0.95, 1.1)  # head to the long wall's surface
        aisle = rng.uniform(3.5, 4.5)  # between the feet of the two rows
        end = rng.uniform(1.0, 1.5)  # end bay's side to the end wall's surface
        hx = end + ((per_row - 1) * pitch + self.width_m) / 2
        hy = head + self.length_m + aisle / 2
        xs = -hx + end + self.width_m / 2 + pitch * np.arange(per_row)
        yc = hy - head - self.length_m / 2
        bays = [(x, -yc, -math.pi / 2) for x in xs] + [(x, yc, math.pi / 2) for x in xs]  # heads at the walls
        starts = rng.permutation(len(bays))[:n]
        goals = rng.permutation(len(bays))[:n]
        beds = [self._bed(i, bays[s], bays[g]) for i, (s, g) in enumerate(zip(starts, goals))]
        return {"agents": beds, "walls": [self._box(hx, hy)]}


def min_gamma(scenario: Scenario) -> float:
    """Smallest Gamma of any agent's margin at another agent's control point, at the starts and at the
    resting poses (goals; an uncontrolled agent's start or the end of its path); inf with one agent."""
    shapes = [a.footprint for a in scenario.agents]
    probe = GammaProbe(Bodies.from_shapes(shapes, np.array([a.start for a in scenario.agents], float)))
    rest = [a.goal if a.controlled else ((a.path[-1][0], a.path[-1][1], a.start[2]) if a.path else a.start)
            for a in scenario.agents]
    return min(probe(np.array([a.start for a in scenario.agents], float)), probe(np.array(rest, float)))
