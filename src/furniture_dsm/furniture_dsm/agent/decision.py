"""The agent's command: :func:`decide`, the control law's :func:`~furniture_dsm.law.controller.agent_twist`
on one snapshot.

The law the in-process simulator runs (:func:`furniture_dsm.law.compute_twists`), on the agent
itself (:func:`own_bodies`) and its neighbours (:class:`~furniture_dsm.agent.neighbours.PeerTable`),
converted to the body frame and guaranteed finite and within the limits (:class:`Decision`).
Realtime, a late state is decided for the moment the command takes effect
(:func:`latency_compensated`, :func:`predict`) or, too late to act on (:func:`too_late`), answered
with zero (docs/latency.md).

Every control period takes the common path, one compiled call (:func:`_decision_kernel`: the
snapshot written into the table's packed rows, moved to the moment the command takes effect when
latency is compensated, the law, the body frame and the limits) when no neighbour is stale and no
sensing range is set; otherwise the general path (:func:`decide_general`), the same steps one numpy
call at a time. Both give the same command to the last bit (tests/test_decision.py).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np

from ..law import Bodies, Command, advance_poses, clip_twist, compute_twists, law_of, map_to_body_twist
from ..law.controller import _packed_params, agent_twist, warm_up as warm_law
from ..law.frames import wrap
from ..law.jit import njit
from ..law.kinematics import clip_kernel
from ..law.layout import MARGIN, VX, X, Y, YAW
from ..law.route import route_aims
from ..law.walls import pack_walls
from .config import NS_PER_S, AgentConfig
from .latency import CommandHistory
from .neighbours import PeerTable

__all__ = ["Decision", "own_bodies", "predict", "latency_compensated", "too_late", "decide", "decide_general",
           "warm_up"]


class Decision(NamedTuple):
    """A command: ``twist_body`` [vx, vy, omega] (body frame, finite, within limits) and what the law
    said of it (one agent's row of :class:`~furniture_dsm.law.Command`, as scalars: a tuple is what
    every control period can afford to build; :attr:`command` gives the Command)."""

    twist_body: np.ndarray
    #: (3,) the law's twist, map frame (Command.twist).
    twist_map: np.ndarray
    emergency_stop: bool
    safety_active: bool
    min_gamma: float
    bad_input: bool
    neighbours: tuple = ()
    #: The state was too old to act on (``max_latency_s``): the command is zero, the law did not run.
    too_late: bool = False

    @property
    def command(self) -> Command:
        """The law's output for this agent, a one-row :class:`~furniture_dsm.law.Command`."""
        return Command(twist=self.twist_map.reshape(1, 3), emergency_stop=np.array([self.emergency_stop]),
                       safety_active=np.array([self.safety_active]), min_gamma=np.array([self.min_gamma]),
                       bad_input=np.array([self.bad_input]))

    @classmethod
    def of(cls, twist_body, command: Command, neighbours: tuple = (), too_late: bool = False) -> "Decision":
        """The decision of a one-agent :class:`~furniture_dsm.law.Command`."""
        return cls(twist_body, command.twist[0], bool(command.emergency_stop[0]), bool(command.safety_active[0]),
                   float(command.min_gamma[0]), bool(command.bad_input[0]), tuple(neighbours), too_late)


def own_bodies(config: AgentConfig, pose, priority: Optional[float] = None) -> Bodies:
    """The agent itself as a one-body snapshot at ``pose`` (``priority``: default the configured one)."""
    return Bodies.from_shapes([config.footprint], np.asarray(pose, float).reshape(1, 3),
                                  priority=[config.priority if priority is None else priority],
                                  symmetric_rectangles=config.params.convergence.symmetric_rectangle_heading)


def predict(config: AgentConfig, obstacles: Bodies, obstacle_stamps_ns, stamp_ns: int, horizon_s: float) -> Bodies:
    """Latency compensation of the neighbours (docs/latency.md; not in the paper, which assumes no
    delay): every neighbour moved to ``stamp_ns + horizon_s``, the moment the command takes effect.

    Each moves with its last map-frame twist (:func:`~furniture_dsm.law.advance_poses`, the
    simulator's own step) from its own stamp (``obstacle_stamps_ns``, (m,) ns; a newer one is not
    moved back), every horizon bounded by ``config.max_latency_s``. Each neighbour's margin
    grows by ``latency_margin_speed_m_s`` times its horizon: a constant-twist prediction is first
    order, and a neighbour's own reaction in that time is unknown.
    """
    if len(obstacles) == 0:
        return obstacles
    h_max = config.max_latency_s
    h = np.clip((_target_ns(config, stamp_ns, horizon_s) - np.asarray(obstacle_stamps_ns, np.int64)) / NS_PER_S,
                0.0, h_max)
    moved = advance_poses(obstacles.pose, obstacles.twist, h)
    return obstacles.replace(pose=moved, margin=obstacles.margin + config.latency_margin_speed_m_s * h)


def _target_ns(config: AgentConfig, stamp_ns: int, horizon_s: float) -> float:
    """The moment (ns, float) :func:`predict` moves the neighbours to: ``horizon_s`` after ``stamp_ns``,
    the horizon within ``[0, max_latency_s]``."""
    return stamp_ns + min(max(float(horizon_s), 0.0), config.max_latency_s) * NS_PER_S


def latency_compensated(config: AgentConfig, stamp_ns: Optional[int], horizon_s: float) -> bool:
    """:func:`decide` compensates a latency of ``horizon_s`` (s) for a state of ``stamp_ns``."""
    return (config.latency_compensation and not config.lockstep and stamp_ns is not None
            and config.latency_threshold_s < horizon_s <= config.max_latency_s)


def too_late(config: AgentConfig, horizon_s: float) -> bool:
    """Realtime: a state answered ``horizon_s`` after its stamp is too old to act on (:func:`decide` stops)."""
    return not config.lockstep and horizon_s > config.max_latency_s


def decide(config: AgentConfig, pose, goal, peers: PeerTable, own: Optional[Bodies] = None,
           stamp_ns: Optional[int] = None, horizon_s: float = 0.0, predicted_pose=None, walls=None) -> Decision:
    """The agent's command from its pose, goal and neighbours (parameters: :func:`decide_general`).

    One compiled call (:func:`_decision_kernel`) on the common path: the state not too late (a
    compensated latency included: :func:`predict` in the kernel), no neighbour stale, no sensing
    range. Otherwise, or if the kernel finds a stale neighbour, :func:`decide_general`: the same
    command either way.
    """
    if own is None or too_late(config, horizon_s):
        return decide_general(config, pose, goal, peers, own, stamp_ns, horizon_s, predicted_pose, walls)
    law = _law_inputs(config, walls)
    if law is None:  # a sensing range: the general path's in_range
        return decide_general(config, pose, goal, peers, own, stamp_ns, horizon_s, predicted_pose, walls)
    names, slots, static = peers.complete()
    stamps, poses, twists = peers.states()
    compensate = latency_compensated(config, stamp_ns, horizon_s)
    target_ns = 0.0
    at = pose
    if compensate:
        target_ns = _target_ns(config, stamp_ns, horizon_s)  # predict's, the same float
        if predicted_pose is not None:
            at = predicted_pose
    at = np.asarray(at, float)
    goal = np.asarray(goal, float)
    packed_walls, routing, prm, flags, max_linear, max_angular = law
    if len(packed_walls):  # law.route, as compute_twists does
        aims = route_aims(packed_walls, at.reshape(1, 3), goal.reshape(1, 3), routing)
        aim = goal if aims is None else aims[0]
    else:
        aim = goal
    out = np.empty(6)  # the law's twist (map frame), then the command (body frame)
    status, stop, active, min_gamma, bad = _decision_kernel(
        -1 if stamp_ns is None else stamp_ns, stamp_ns is not None, peers.stale_after_s, stamps, poses, twists,
        slots, static.packed, own.packed, at, goal, aim, packed_walls.segments, packed_walls.start, prm, flags,
        max_linear, max_angular, compensate, target_ns, float(config.max_latency_s),
        float(config.latency_margin_speed_m_s), out)
    if status != 0:  # a stale neighbour: its margin grows (PeerTable.bodies), the general path
        return decide_general(config, pose, goal, peers, own, stamp_ns, horizon_s, predicted_pose, walls)
    peers.stale = {}
    return Decision(out[3:], out[:3], stop, active, min_gamma, bad, names)


_LAW_INPUTS: dict = {}


def _law_inputs(config: AgentConfig, walls):
    """What :func:`_decision_kernel` reads of ``config`` and ``walls`` (both frozen), made once per pair:
    ``(packed walls, routing, packed params, law flags (5,) int64, max linear, max angular speed)``;
    None with a sensing range (the general path)."""
    key = (id(config), id(walls))
    entry = _LAW_INPUTS.get(key)
    if entry is None or entry[0] is not config or entry[1] is not walls:
        params = config.params
        inputs = None
        if params.perception.range_m <= 0.0:
            lim = params.limits
            inputs = (pack_walls(walls), params.routing, _packed_params(params),
                      np.array(law_of(config.law).flags, np.int64), float(lim.max_linear_speed),
                      float(lim.max_angular_speed))
        if len(_LAW_INPUTS) > 64:
            _LAW_INPUTS.clear()
        entry = _LAW_INPUTS[key] = (config, walls, inputs)
    return entry[2]


@njit
def _decision_kernel(stamp_ns, check_stale, stale_after_s, stamps, poses, twists, slots, static, own, pose, goal, aim,
                     segments, wall_start, prm, flags, max_linear, max_angular, compensate, target_ns, max_latency_s,
                     margin_speed, out):
    """:func:`decide_general`'s steps in one call, for a snapshot without stale neighbours.

    ``stamps``, ``poses``, ``twists``: the table's states ((S,) ns, (S, 3), (S, 3), map frame),
    ``slots`` (M,) the complete peers' rows, ``static`` (M, F) their packed footprints
    (:meth:`PeerTable.complete`), ``own`` (1, F') the agent's packed body, ``pose`` (3,) where the
    agent decides (predicted if compensated) and ``goal`` (3,), ``aim`` (>= 2,) the attractor's
    point, ``flags`` the law's stages (Law.flags). ``compensate``: every neighbour moved to
    ``target_ns`` (float ns) as :func:`predict` does (its horizon within ``max_latency_s``, its margin
    grown by ``margin_speed`` times it). Writes ``out[:3]``, the law's twist (map frame,
    :func:`~furniture_dsm.law.controller.agent_twist`), and ``out[3:]``, the command in the body
    frame within the limits (zero if not finite). Returns ``(status, stop, safety_active, min_gamma,
    bad_input)``; status 1: a neighbour is stale at ``stamp_ns`` (``check_stale``), nothing written.
    """
    m = slots.shape[0]
    if check_stale:
        for j in range(m):
            if (stamp_ns - stamps[slots[j]]) / NS_PER_S > stale_after_s:
                return 1, False, False, np.nan, False
    obstacles = static.copy()  # Bodies.replace_state: the footprints' rows with the states written
    for j in range(m):
        for k in range(3):
            obstacles[j, X + k] = poses[slots[j], k]
            obstacles[j, VX + k] = twists[slots[j], k]
        if compensate:  # predict: advance_poses (the simulator's step) and the grown margin
            h = min(max((target_ns - stamps[slots[j]]) / NS_PER_S, 0.0), max_latency_s)
            for k in range(3):
                obstacles[j, X + k] = poses[slots[j], k] + twists[slots[j], k] * h
            obstacles[j, YAW] = wrap(obstacles[j, YAW])
            obstacles[j, MARGIN] = obstacles[j, MARGIN] + margin_speed * h
    me = own[0].copy()
    me[X], me[Y], me[YAW] = pose[0], pose[1], pose[2]
    twist = out[:3]
    stop, active, min_gamma, bad = agent_twist(me, goal, aim, obstacles, np.ones(m, np.bool_), segments, wall_start,
                                               prm, flags[0], flags[1], flags[2], flags[3], flags[4], twist)
    c, s = math.cos(pose[2]), math.sin(pose[2])  # map_to_body_twist
    bx, by, bw = clip_kernel(c * twist[0] + s * twist[1], -s * twist[0] + c * twist[1], twist[2], max_linear,
                             max_angular)
    if not (math.isfinite(bx) and math.isfinite(by) and math.isfinite(bw)):
        bx = by = bw = 0.0
    out[3], out[4], out[5] = bx, by, bw
    return 0, stop, active, min_gamma, bad


def decide_general(config: AgentConfig, pose, goal, peers: PeerTable, own: Optional[Bodies] = None,
                   stamp_ns: Optional[int] = None, horizon_s: float = 0.0, predicted_pose=None,
                   walls=None) -> Decision:
    """The agent's command from its pose, goal and neighbours: one call of :func:`~furniture_dsm.law.compute_twists`.

    Parameters
    ----------
    pose, goal : (3,) [x, y, yaw], map frame. peers : the neighbours (complete ones are obstacles).
    own : the agent's one-body snapshot at ``pose`` (built if None).
    stamp_ns : the stamp of the own state answered: neighbours older than the table's
        ``stale_after_s`` are stale (see :class:`PeerTable`); None: none is.
    horizon_s : how long after ``stamp_ns`` the command takes effect (realtime: the own state's
        age). With ``config.latency_compensation``, ``stamp_ns`` and a horizon beyond
        ``latency_threshold_s`` (and up to ``max_latency_s``; beyond it the command is zero,
        ``too_late``), the agent decides at ``predicted_pose`` ((3,), where its commands
        took it meanwhile, :class:`CommandHistory`; None: ``pose``) among neighbours moved there
        too (:func:`predict`).
    walls : the static walls (:class:`~furniture_dsm.law.walls.PackedWalls` or Walls; None: none), as the
        simulator gives them to the law.
    """
    pose = np.asarray(pose, float)
    names, obstacles = peers.bodies(stamp_ns)
    if too_late(config, horizon_s):
        return Decision.of(np.zeros(3), Command.neutral(np.zeros((1, 3))), names, too_late=True)
    if latency_compensated(config, stamp_ns, horizon_s):
        obstacles = predict(config, obstacles, peers.stamps_ns(names), stamp_ns, horizon_s)
        if predicted_pose is not None:
            pose = np.asarray(predicted_pose, float)
    agent = own_bodies(config, pose) if own is None else own.replace_state(pose=pose.reshape(1, 3))
    visible = np.ones((1, len(names)), bool)
    cmd = compute_twists(agent, np.asarray(goal, float).reshape(1, 3), obstacles, visible, config.params,
                         config.law, walls=walls)
    lim = config.params.limits
    body = map_to_body_twist(cmd.twist[0], pose[2])
    body = clip_twist(body, lim.max_linear_speed, lim.max_angular_speed)
    if not np.all(np.isfinite(body)):
        body = np.zeros(3)
    return Decision.of(body, cmd, names)


def warm_up() -> None:
    """The law's kernels (:func:`~furniture_dsm.law.controller.warm_up`), :func:`decide`'s, the neighbour
    table's and the command history's, compiled (cold cache) or loaded (warm), so that a node's first
    control period is not the one that pays."""
    from ..law import Rectangle
    from ..law.walls import Wall
    from .config import agent_config

    warm_law()
    config = agent_config({"name": "warm", "goal": [4.0, 0.0, 0.0]})
    peers = PeerTable()
    peers.describe("other", Rectangle(2.0, 1.0, 0.9), 1.0)
    for writeable in (False, True):  # a ward state's arrays are read-only (shared by a container's agents)
        ward = (np.zeros(2, np.int64), np.zeros((2, 3)), np.zeros((2, 3)))
        for a in ward:
            a.flags.writeable = writeable
        peers.observe_ward(("other", "warm"), *ward, exclude="warm")
    peers.observe("other", 0, [3.0, 0.5, 1.0], [0.1, 0.0, 0.0])  # beside the agent, not on it
    peers.any_lagging(1, None)
    peers.any_lagging(1, 0)
    own = own_bodies(config, np.zeros(3))
    history = CommandHistory(1.0)
    history.sent(0, np.zeros(3))
    history.predict(np.zeros(3), 0, 1)
    room = [Wall(((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0), (-6.0, -4.0)), 0.2, 0.9)]
    for walls in (None, room):
        decide(config, np.zeros(3), config.goal, peers, own, 0, 0.0, walls=walls)
