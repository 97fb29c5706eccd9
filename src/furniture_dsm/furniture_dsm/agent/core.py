"""The agent's logic without ROS: its configuration, its view of the neighbours, when it answers.

The ROS node (:mod:`furniture_dsm.ros.agent_node`) only wires topics to these pieces:

- :data:`AGENT_PARAMETERS` and :func:`agent_config`: the node's parameters, their meaning, unit
  and range, validated into a frozen :class:`AgentConfig` (a bad value raises
  :class:`~furniture_dsm.errors.ConfigError` ``parameter: FIELD: PROBLEM``).
- :class:`PeerTable`: what the agent knows of every other agent (footprint and priority from its
  description, pose and map-frame twist from its odometry), as a :class:`Bodies` snapshot.
- :class:`Responder`: when the agent answers its own odometry, so that it decides from one
  consistent snapshot (every neighbour's state of the same stamp) and answers each state once.
- :class:`UrgencyTracker`: ``yield-hdsm``'s progress watch of the agent itself, giving the
  priority it uses and publishes (:mod:`furniture_dsm.law.urgency`).
- :class:`WarningThrottle`: at most one warning per kind of bad input per period.
- :func:`decide`: the command, from :func:`furniture_dsm.law.compute_twists`, the same
  call the in-process simulator makes, converted to the body frame and guaranteed finite and
  within the limits.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional

import numpy as np

from ..errors import ConfigError
from ..law import (ALGORITHMS, SHAPES, Bodies, Command, Params, Shape, advance_poses, body_to_map_twist,
                   check_algorithm, clip_twist, compute_twists, law, load_params, map_to_body_twist,
                   shape_from_dict)
from ..law.arrival import arrived_kernel
from ..law.inputs import check_body, check_state
from ..law.shapes import shape_class
from ..law.urgency import effective_priority, initial_progress, update_progress
from ..scenario import agent_node_parameters, load_scenario, resolve_scenario
from ..spec import Spec, check
from .operator import parse_operators

__all__ = [
    "AGENT_PARAMETERS",
    "AgentConfig",
    "agent_config",
    "scenario_defaults",
    "Peer",
    "PeerTable",
    "Responder",
    "UrgencyTracker",
    "WarningThrottle",
    "DESCRIPTION_MIN_PERIOD_S",
    "Decision",
    "LatencyClock",
    "CommandHistory",
    "decide",
    "predict",
    "latency_compensated",
    "too_late",
    "NAME_PATTERN_TEXT",
]

SOURCE = "parameter"
NAME_PATTERN_TEXT = "[A-Za-z][A-Za-z0-9_]*"
#: yield-hdsm: the description is republished at most this often (s of simulated time) when the
#: effective priority changes (it changes every step while it ramps).
DESCRIPTION_MIN_PERIOD_S = 0.2
NS_PER_S = 1_000_000_000


def _shape_dimensions() -> tuple[Spec, ...]:
    """The size parameters of every registered footprint kind (a name shared by kinds appears once)."""
    out: dict[str, Spec] = {}
    for kind in SHAPES:
        for spec in shape_class(kind).DIMENSIONS:
            if spec.name not in out:
                out[spec.name] = dataclasses.replace(spec, doc=f"{kind} {spec.doc} (used by: {kind})")
            else:
                out[spec.name] = dataclasses.replace(out[spec.name], doc=out[spec.name].doc[:-1] + f", {kind})")
    return tuple(out.values())


#: The agent node's parameters, in declaration order: one :class:`~furniture_dsm.spec.Spec` each
#: (declared with these descriptions and ranges by the node, validated by :func:`agent_config`).
AGENT_PARAMETERS: tuple[Spec, ...] = (
    Spec("name", "str", "", "-", f"agent name, {NAME_PATTERN_TEXT}; its topics are /<name>/...; "
         "empty: the last component of the node namespace", read_only=True),
    Spec("scenario", "str", "", "-", "a scenario file or name (ward, three_beds): the agent of this name takes its "
         "body (shape, size, margin, control points), priority, goal, algorithm and rate from it, as run_scenario.sh "
         "gives them; parameters given too override them (and the simulator refuses to start on a body unlike its "
         "own). Empty: the parameters alone", read_only=True),
    Spec("shape", "str", "rectangle", "-", f"footprint shape: {' | '.join(SHAPES)}", choices=SHAPES),
    *_shape_dimensions(),
    Spec("margin", "float", 0.9, "m", "clearance other agents' control points keep from this footprint", ge=0.0),
    Spec("control_points", "floats", None, "m", "body-frame control points as a flat list [x0, y0, x1, y1, ...]; "
         "unset: the shape's default (a rectangle two at +-0.2 length on its long axis, a circle one at its centre)",
         optional=True),
    Spec("priority", "float", 1.0, "-", "priority gamma^s of Eq 7; higher keeps its course, others yield", gt=0.0),
    Spec("algorithm", "str", "", "-", f"control law: {' | '.join(ALGORITHMS)}; empty: the params file's"),
    Spec("goal", "floats", None, "m, m, rad", "goal pose [x, y, yaw] in map; unset: hold the first pose received; "
         "also set at run time on /<name>/goal", optional=True),
    Spec("rate", "float", 20.0, "Hz", "control rate: realtime, the agent answers at most about twice per period "
         "(faster odometry is decimated) and its watchdog runs at this rate", gt=0.0, le=1000.0),
    Spec("params_file", "str", "", "-", "control-law parameter YAML; empty: the shipped config/params.yaml"),
    Spec("lockstep", "bool", False, "-", "answer every odometry stamp exactly once, after every neighbour's "
         "odometry of that stamp arrived (deterministic runs with sim_node mode:=lockstep)", read_only=True),
    Spec("odom_timeout_s", "float", 0.5, "s", "realtime: without own odometry for this long the agent commands zero",
         gt=0.0),
    Spec("discovery_period_s", "float", 0.5, "s", "how often the ROS graph is scanned for agents that appear or "
         "leave", gt=0.0),
    Spec("stale_after_s", "float", 0.2, "s", "a neighbour whose latest odometry is older than this (in stamp time, "
         "against the agent's own) is stale: avoided at its last pose, at rest, its margin grown by the distance it "
         "could have travelled since", gt=0.0),
    Spec("stale_margin_max_m", "float", 1.0, "m", "bound on that growth of a stale neighbour's margin", ge=0.0),
    Spec("latency_compensation", "bool", True, "-", "realtime: decide for the moment the command takes effect: every "
         "body (own and neighbours) is moved forward with its last twist by the own state's age (now minus its "
         "publication) past its stamp (the own one with the commands it sent meanwhile), and neighbours' margins grow "
         "with that horizon (docs/latency.md; the paper assumes no delay). Lockstep has no delay and never predicts"),
    Spec("latency_threshold_s", "float", 0.1, "s", "latency compensation starts when the own state is older than this "
         "(an overloaded machine); below it the agent decides as the paper does", ge=0.0),
    Spec("max_latency_s", "float", 0.25, "s", "realtime: an own state older than this when answered is too old to act "
         "on (the commands of an overloaded machine would reach beds that have moved on): the agent commands zero "
         "and says so", gt=0.0),
    Spec("latency_margin_speed_m_s", "float", 0.5, "m/s", "neighbours' margins grow by this times the prediction "
         "horizon (the error of a constant-twist prediction)", ge=0.0),
    Spec("source_timeout_s", "float", 3.0, "s", "an odometry (own or a neighbour's) is taken from one publisher; "
         "another one replaces it only once it has been silent this long or left the ROS graph (a restarted "
         "simulator), until then its messages are ignored as foreign (longer than the simulator's 2 s lockstep "
         "republish period)", gt=0.0),
    Spec("state_source", "str", "/furniture_sim", "-", "the node (fully qualified) whose odometry the agent acts on, "
         "its own and its neighbours': the simulator, or on real robots the relay of their localisation; odometry "
         "from any other node is ignored, counted and reported"),
    Spec("odom_source", "str", "", "-", "the node (fully qualified) whose /<name>/odom is the agent's own state; "
         "empty: state_source. On robots with their own localisation: the localisation node, with "
         "state_source the ward_relay gathering every robot's odometry into the ward state"),
    Spec("operators", "str", "", "-", "shared control: who may steer this agent on /<name>/operator/cmd_vel "
         "(geometry_msgs/Twist, body frame): empty: nobody (the topic is not subscribed); '*': any node; else fully "
         "qualified node names, comma-separated (e.g. /teleop_twist_keyboard). While an operator's twist is younger "
         "than operator_timeout_s the agent aims at the virtual goal that twist leads to instead of its goal: the "
         "law still avoids every neighbour and keeps the margins (furniture_dsm.agent.operator)", read_only=True),
    Spec("operator_timeout_s", "float", 0.5, "s", "an operator silent this long gives the agent back to its goal",
         gt=0.0),
)
_SPECS = {p.name: p for p in AGENT_PARAMETERS}


@dataclass(frozen=True)
class AgentConfig:
    """Validated agent parameters (see :data:`AGENT_PARAMETERS`)."""

    name: str
    footprint: Shape
    priority: float
    goal: Optional[tuple]
    algorithm: str
    params: Params
    rate_hz: float
    lockstep: bool
    odom_timeout_s: float
    discovery_period_s: float
    params_file: str = ""
    stale_after_s: float = 0.2
    stale_margin_max_m: float = 1.0
    source_timeout_s: float = 3.0
    latency_compensation: bool = True
    latency_threshold_s: float = 0.1
    max_latency_s: float = 0.25
    latency_margin_speed_m_s: float = 0.5
    state_source: str = "/furniture_sim"
    odom_source: str = ""
    operators: tuple = ()
    operator_timeout_s: float = 0.5

    @property
    def urgency(self) -> bool:
        """The agent raises its published priority when it makes no progress (yield-hdsm)."""
        return law(self.algorithm).urgency

    @property
    def own_odom_source(self) -> str:
        """The node whose ``/<name>/odom`` the agent acts on: ``odom_source``, else ``state_source``."""
        return self.odom_source or self.state_source

    @property
    def period_s(self) -> float:
        """1 / rate (s)."""
        return 1.0 / self.rate_hz


def _value(values: Mapping, key: str) -> Any:
    return check(_SPECS[key], values.get(key, _SPECS[key].default), SOURCE, key)


def agent_config(values: Mapping[str, Any], params: Optional[Params] = None) -> AgentConfig:
    """Validate parameter values (missing ones take their defaults) into an :class:`AgentConfig`.

    ``params``: already loaded control-law parameters; None loads ``params_file``.

    Raises
    ------
    ConfigError
        ``parameter: FIELD: PROBLEM`` for the first invalid value (unknown names are rejected too).
    """
    unknown = sorted(set(values) - set(_SPECS))
    if unknown:
        raise ConfigError(SOURCE, unknown[0], f"unknown parameter (expected one of {', '.join(_SPECS)})")
    name = _value(values, "name")
    if not re.fullmatch(NAME_PATTERN_TEXT, name):
        raise ConfigError(SOURCE, "name", f"must match {NAME_PATTERN_TEXT} (a ROS name), got {name!r}")
    kind = _value(values, "shape")
    dims = {spec.name: _value(values, spec.name) for spec in shape_class(kind, SOURCE, "shape").DIMENSIONS}
    flat = _value(values, "control_points")
    cps: Optional[list] = None
    if flat:
        if len(flat) % 2:
            raise ConfigError(SOURCE, "control_points",
                              f"must hold pairs [x0, y0, x1, y1, ...], got {len(flat)} numbers")
        cps = [[flat[i], flat[i + 1]] for i in range(0, len(flat), 2)]
    footprint = shape_from_dict({"shape": kind, **dims, "margin": _value(values, "margin"), "control_points": cps},
                                SOURCE)
    priority = _value(values, "priority")
    goal_list = _value(values, "goal")
    goal = None
    if goal_list:
        if len(goal_list) != 3:
            raise ConfigError(SOURCE, "goal", f"must be [x, y, yaw], got {list(goal_list)!r}")
        goal = tuple(goal_list)
    rate = _value(values, "rate")
    params_file = _value(values, "params_file")
    lockstep = _value(values, "lockstep")
    odom_timeout = _value(values, "odom_timeout_s")
    discovery = _value(values, "discovery_period_s")
    stale_after = _value(values, "stale_after_s")
    stale_margin = _value(values, "stale_margin_max_m")
    source_timeout = _value(values, "source_timeout_s")
    if params is None:
        try:
            params = load_params(params_file or None)
        except ConfigError as exc:
            raise ConfigError(SOURCE, "params_file", str(exc)) from None
    algorithm = _value(values, "algorithm") or params.algorithm
    check_algorithm(algorithm, SOURCE, "algorithm")
    check_body(footprint, priority, params.inputs, SOURCE)  # the law's input bounds: as a neighbour sees it
    if goal is not None:
        check_state(goal, (0.0, 0.0, 0.0), params.inputs, SOURCE, "goal.")
    return AgentConfig(name=name, footprint=footprint, priority=priority, goal=goal, algorithm=algorithm,
                       params=params, rate_hz=rate, lockstep=lockstep, odom_timeout_s=odom_timeout,
                       discovery_period_s=discovery, params_file=params_file, stale_after_s=stale_after,
                       stale_margin_max_m=stale_margin, source_timeout_s=source_timeout,
                       latency_compensation=_value(values, "latency_compensation"),
                       latency_threshold_s=_value(values, "latency_threshold_s"),
                       max_latency_s=_value(values, "max_latency_s"),
                       latency_margin_speed_m_s=_value(values, "latency_margin_speed_m_s"),
                       state_source=_state_source(_value(values, "state_source")),
                       odom_source=_state_source(_value(values, "odom_source"), "odom_source")
                       if _value(values, "odom_source") else "",
                       operators=parse_operators(_value(values, "operators"), SOURCE, "operators"),
                       operator_timeout_s=_value(values, "operator_timeout_s"))


def scenario_defaults(value: str, name: str) -> dict:
    """The parameters agent ``name`` takes from scenario ``value`` (a file, or a name such as ``ward``):
    :func:`furniture_dsm.scenario.agent_node_parameters`. Raises :class:`ConfigError` (one line: the
    file and field of a bad scenario, or ``parameter: scenario: ...`` for an agent it does not have)."""
    path = resolve_scenario(value, SOURCE, "scenario")
    return agent_node_parameters(load_scenario(path), name, f"{SOURCE}: scenario: {path}")


def _state_source(node: str, field: str = "state_source") -> str:
    """``state_source``, ``odom_source``: a fully qualified node name (``/furniture_sim``, ``/ward2/relay``)."""
    if not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", node):
        raise ConfigError(SOURCE, field, f"must be a fully qualified node name such as /furniture_sim, got {node!r}")
    return node


@dataclass
class Peer:
    """What one agent knows of another: description (footprint, priority) and latest odometry."""

    footprint: Optional[Shape] = None
    priority: float = 1.0
    stamp_ns: Optional[int] = None
    pose: Optional[np.ndarray] = None
    twist: Optional[np.ndarray] = None
    #: The ward state holds it (as the agent last looked), or it sent
    #: a state once (in this run or an earlier one: after a restarted simulator it will again): a peer
    #: without a state is waited for only then (a stranger's description alone stalls nobody).
    sends_states: bool = True
    seen_state: bool = False

    @property
    def complete(self) -> bool:
        """Both a description and a state: usable as an obstacle."""
        return self.footprint is not None and self.pose is not None


class PeerTable:
    """The other agents, keyed by name; a snapshot lists them in name order (deterministic).

    An agent counts as an obstacle once both its description and its odometry arrived.

    Parameters
    ----------
    symmetric_rectangles : rectangles are pi-symmetric (see ConvergenceParams).
    stale_after_s : a peer whose state is older than this (stamp time) is *stale* in a snapshot:
        it is placed at its last pose, at rest, and its margin grows by ``age * speed``, bounded
        by ``stale_margin_max_m``, where ``speed`` is the larger of ``stale_speed_m_s`` and the
        peer's last observed speed: the region it can have reached since, to first order.
    """

    def __init__(self, symmetric_rectangles: bool = True, *, stale_after_s: float = math.inf,
                 stale_speed_m_s: float = 1.0, stale_margin_max_m: float = 1.0, rewind_after_s: float = math.inf,
                 wait_for_descriptions: bool = False):
        self._peers: dict[str, Peer] = {}
        #: A body known to send states (in the ward state) but not described yet lags too, so that no
        #: first state is answered (every state, in lockstep) before every neighbour is known: the
        #: in-process run knows them all, and a realtime start must not drive into an unknown shape.
        self.wait_for_descriptions = bool(wait_for_descriptions)
        #: A peer state older than the known one by more than this (s) means its clock went back
        #: (a restarted simulator, a reset /clock): it replaces the known one.
        self.rewind_after_s = float(rewind_after_s)
        #: Peers whose clock went back, with how often.
        self.rewinds: dict[str, int] = {}
        self._symmetric = symmetric_rectangles
        #: (names, peers, footprints snapshot) of the complete peers, in name order; None: to rebuild
        self._static: Optional[tuple[list, list, Bodies]] = None
        self.stale_after_s = float(stale_after_s)
        self.stale_speed_m_s = float(stale_speed_m_s)
        self.stale_margin_max_m = float(stale_margin_max_m)
        #: Peers that were stale in the last snapshot, with their margin growth (m).
        self.stale: dict[str, float] = {}
        # the last lagging() question (stamp_ns, since_ns) and its answer, kept up to date by
        # observe/describe/forget: asked after every neighbour message, answered in O(1)
        self._lag_key: Optional[tuple] = None
        self._lag: set = set()

    def __contains__(self, name: str) -> bool:
        return name in self._peers

    def __len__(self) -> int:
        return len(self._peers)

    def names(self) -> list[str]:
        """Every known peer (described or not), sorted."""
        return sorted(self._peers)

    def get(self, name: str) -> Optional[Peer]:
        return self._peers.get(name)

    def describe(self, name: str, footprint: Shape, priority: float, source: str = "description",
                 replace: bool = False) -> bool:
        """Set a peer's description; True if it changed.

        The priority may change at any time (yield-hdsm raises it while an agent is stalled). The
        footprint may not: a body does not change shape, so a description with another footprint
        than the one known is bad input, unless ``replace`` (the description now comes from another
        publisher, e.g. the body's agent after a stranger's: its footprint replaces the old one).

        Raises
        ------
        ConfigError
            ``source: footprint: changed ...``; the known description is kept.
        """
        peer = self._peers.setdefault(name, Peer())
        if peer.footprint is not None and peer.footprint != footprint and not replace:
            raise ConfigError(source, "footprint", f"changed from {peer.footprint.describe()} to "
                              f"{footprint.describe()}: dropped (a body keeps its shape)")
        changed = peer.footprint != footprint or peer.priority != priority
        peer.footprint, peer.priority = footprint, float(priority)
        if changed:
            self._static = None
        self._update_lag(name, peer)
        return changed

    def stateless(self) -> list[str]:
        """Described peers that have not sent a state yet (sorted)."""
        return sorted(n for n, p in self._peers.items() if p.footprint is not None and p.stamp_ns is None)

    def expect_states(self, name: str, sends: bool) -> None:
        """Whether ``name`` sends states (the ward state holds it; see :attr:`Peer.sends_states`); a peer
        not known yet is added (undescribed: not an obstacle, but waited for under
        ``wait_for_descriptions``)."""
        peer = self._peers.setdefault(name, Peer())
        if peer.sends_states != bool(sends):
            peer.sends_states = bool(sends)
            self._update_lag(name, peer)

    def observe(self, name: str, stamp_ns: int, pose, twist_map) -> bool:
        """Record a peer's odometry: pose [x, y, yaw] and map-frame twist [vx, vy, omega].

        Returns False (and keeps the newer state) for a state older than the one known, unless it
        is older by more than ``rewind_after_s``: then the peer's clock went back, and it is taken.
        """
        peer = self._peers.setdefault(name, Peer())
        if peer.stamp_ns is not None and stamp_ns < peer.stamp_ns:
            if (peer.stamp_ns - stamp_ns) / NS_PER_S <= self.rewind_after_s:
                return False
            self.rewinds[name] = self.rewinds.get(name, 0) + 1
        if peer.pose is None:
            self._static = None
        peer.stamp_ns, peer.pose, peer.twist = int(stamp_ns), np.asarray(pose, float), np.asarray(twist_map, float)
        peer.seen_state = True
        self._update_lag(name, peer)
        return True

    def clear_state(self, name: str) -> None:
        """Forget a peer's odometry (its description stays): e.g. it now comes from another publisher."""
        peer = self._peers.get(name)
        if peer is not None and peer.pose is not None:
            peer.stamp_ns = peer.pose = peer.twist = None
            self._static = None
            self._update_lag(name, peer)

    def rewind(self, stamp_ns: int) -> list[str]:
        """The agent's own clock went back to ``stamp_ns``: forget every peer state stamped later
        (of the old clock; descriptions stay). Returns the peers concerned."""
        out = [n for n, p in self._peers.items() if p.stamp_ns is not None and p.stamp_ns > stamp_ns]
        for n in out:
            self.clear_state(n)
        return out

    def forget(self, name: str) -> bool:
        """Drop a peer that left; True if it was known."""
        self._static = None
        self.stale.pop(name, None)
        self._lag.discard(name)
        return self._peers.pop(name, None) is not None

    def _lags(self, p: Peer, stamp_ns: int, since_ns: Optional[int]) -> bool:
        if p.footprint is None:
            return self.wait_for_descriptions and p.sends_states and since_ns is None
        if p.stamp_ns is None and not (p.sends_states or p.seen_state):
            return False
        if p.stamp_ns is not None and p.stamp_ns >= stamp_ns:
            return False
        return since_ns is None or (p.stamp_ns is not None and p.stamp_ns >= since_ns)

    def _update_lag(self, name: str, peer: Peer) -> None:
        if self._lag_key is None:
            return
        if self._lags(peer, *self._lag_key):
            self._lag.add(name)
        else:
            self._lag.discard(name)

    def any_lagging(self, stamp_ns: int, since_ns: Optional[int] = None) -> bool:
        """``bool(lagging(stamp_ns, since_ns))``, in O(1) when asked the same question again (the
        answer is kept up to date as states arrive)."""
        key = (stamp_ns, since_ns)
        if key != self._lag_key:
            self._lag_key = key
            self._lag = {n for n, p in self._peers.items() if self._lags(p, stamp_ns, since_ns)}
        return bool(self._lag)

    def last_lagging(self, stamp_ns: int) -> Optional[list[str]]:
        """The peers found lagging behind ``stamp_ns`` by the last :meth:`any_lagging` question, as
        kept up to date since (sorted); None if that question was not about ``stamp_ns``."""
        if self._lag_key is None or self._lag_key[0] != stamp_ns:
            return None
        return sorted(self._lag)

    def lagging(self, stamp_ns: int, since_ns: Optional[int] = None) -> list[str]:
        """Described peers whose state is older than ``stamp_ns``.

        With ``since_ns`` (realtime), only those that were current at ``since_ns``
        (stamp >= since_ns): a peer that already lags or never sent a state is not waited for.
        """
        self.any_lagging(stamp_ns, since_ns)
        return [n for n in self._peers if n in self._lag]

    def stamps_ns(self, names) -> np.ndarray:
        """(len(names),) int64: the stamp of each named peer's latest state (ns)."""
        return np.array([self._peers[n].stamp_ns for n in names], np.int64)

    def bodies(self, stamp_ns: Optional[int] = None) -> tuple[list[str], Bodies]:
        """``(names, Bodies)`` of the complete peers, in name order.

        ``stamp_ns``: the time of the snapshot (the agent's own state); peers older than
        ``stale_after_s`` at that time are stale (see the class docstring). None: no staleness.
        """
        if self._static is None:  # the set of complete peers or a footprint/priority changed since
            names = sorted(n for n, p in self._peers.items() if p.complete)
            peers = [self._peers[n] for n in names]
            static = Bodies.from_shapes([p.footprint for p in peers], np.zeros((len(peers), 3)),
                                        priority=[p.priority for p in peers], symmetric_rectangles=self._symmetric)
            static.packed  # noqa: B018 - packed once: each snapshot copies it and writes the states
            self._static = (names, peers, static)
        names, peers, static = self._static
        names = list(names)
        self.stale = {}
        if not names:
            return names, static
        pose = np.array([p.pose for p in peers])
        twist = np.array([p.twist for p in peers])
        if stamp_ns is None:
            return names, static.replace_state(pose=pose, twist=twist)
        age_s = (stamp_ns - np.fromiter((p.stamp_ns for p in peers), np.int64, len(peers))) / NS_PER_S
        old = np.flatnonzero(age_s > self.stale_after_s)
        if len(old) == 0:
            return names, static.replace_state(pose=pose, twist=twist)
        margin = static.margin.copy()
        for i in old.tolist():
            speed = max(self.stale_speed_m_s, math.hypot(twist[i, 0], twist[i, 1]))
            growth = min(float(age_s[i]) * speed, self.stale_margin_max_m)
            margin[i] += growth
            twist[i] = 0.0
            self.stale[names[i]] = growth
        return names, static.replace(pose=pose, twist=twist, margin=margin)


class WarningThrottle:
    """At most one warning per key (e.g. topic and field) per ``period_s``; counts the rest.

    ``throttle(key, now_s)`` returns None when the warning is to be held back, else the number
    of warnings of that key held back since the last one (0 the first time).
    """

    def __init__(self, period_s: float = 5.0):
        self.period_s = float(period_s)
        self._last: dict = {}
        self._held: dict = {}

    def would_say(self, key, now_s: float) -> bool:
        """A warning of ``key`` now would be said (not held back); nothing is counted."""
        last = self._last.get(key)
        return last is None or now_s - last >= self.period_s

    def __call__(self, key, now_s: float) -> Optional[int]:
        last = self._last.get(key)
        if last is not None and now_s - last < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now_s
        return self._held.pop(key, 0)


class UrgencyTracker:
    """yield-hdsm's watch of the agent's own progress (:mod:`furniture_dsm.law.urgency`), for one agent.

    The priority used (and published) when answering state k is ``effective_priority(base, P_k)``,
    where ``P_k`` is the progress state after updating with the goal distances of the states
    answered before k (the in-process simulator's rule); :meth:`update` is called with state k
    after answering it. ``dt`` of an update is the stamp difference to the previous one (0 for the
    first), so skipped states (realtime) count with their time. A new goal resets the state.
    Disabled (another algorithm): the priority stays ``base``.
    """

    def __init__(self, base_priority: float, params: Params, symmetric: bool, enabled: bool):
        self.base = float(base_priority)
        self.params = params
        self.symmetric = bool(symmetric)
        self.enabled = bool(enabled)
        self.reset()

    def reset(self) -> None:
        """A new goal: no progress measured yet."""
        self.state = initial_progress(1)
        self._last_stamp_ns: Optional[int] = None

    @property
    def priority(self) -> float:
        """The effective priority from the current state."""
        if not self.enabled:
            return self.base
        return float(effective_priority([self.base], self.state, self.params.urgency)[0])

    def converged(self, pose, goal) -> bool:
        """At the goal (:func:`furniture_dsm.law.arrival.arrived_kernel`, as everywhere)."""
        c = self.params.convergence
        return bool(arrived_kernel(float(pose[0]), float(pose[1]), float(pose[2]), float(goal[0]), float(goal[1]),
                                   float(goal[2]), bool(self.symmetric), c.position_tolerance, c.yaw_tolerance,
                                   False))

    def update(self, stamp_ns: int, pose, goal) -> None:
        """Count state ``stamp_ns`` (pose, goal: (3,) map) into the progress."""
        if not self.enabled:
            return
        dt = 0.0 if self._last_stamp_ns is None else max(0.0, (stamp_ns - self._last_stamp_ns) / NS_PER_S)
        self._last_stamp_ns = int(stamp_ns)
        dist = math.hypot(pose[0] - goal[0], pose[1] - goal[1])
        self.state = update_progress(self.state, [dist], [self.converged(pose, goal)], dt, self.params.urgency)


class Responder:
    """Decides when the agent answers its own odometry (pure bookkeeping, times passed in).

    Each own state (its stamp) becomes *pending*; it is answered once every neighbour it waits
    for has a state of at least that stamp, so the agent decides from one snapshot.

    - ``lockstep``: waits for every described neighbour; every stamp is answered exactly once.
    - realtime: waits only for neighbours that were current at the previous answer (the first
      answer waits for every described one). A new own state while one is pending, or the
      watchdog (:meth:`overdue`, a state pending for a whole period), forces the answer with what
      is known. Decimation: a state arriving less than ``0.5 / rate`` after the previously answered
      one is *deferred*, not dropped: it is answered from ``0.5 / rate`` on (by the next callback or
      the watchdog), and a newer own state replaces it. So the agent answers at most about twice
      per period, and never leaves its latest state unanswered (a lockstep simulator would stall).
    """

    #: Decimation slack: a state is deferred only if it comes more than this fraction of a period early.
    DECIMATION_FRACTION = 0.5
    #: :meth:`classify` results: a state after the last answered one; an older one (reordered: drop it);
    #: the last answered one again (the simulator republished it: answer it again, with the same
    #: command); a clock that went back (a restarted simulator, a reset /clock, a replayed bag: the
    #: caller resets, :meth:`reset`, and takes the state as the first of a new run).
    NEW, OLD, REPEAT, REWIND = "new", "old", "repeat", "rewind"

    def __init__(self, lockstep: bool, period_s: float):
        self.lockstep = bool(lockstep)
        self.period_s = float(period_s)
        self.reset()

    def reset(self) -> None:
        """Forget every state: the next own state is the first (a new run)."""
        self.pending_ns: Optional[int] = None
        self.pending_pose: Optional[np.ndarray] = None
        self.last_answered_pose: Optional[np.ndarray] = None
        self.pending_since_s: Optional[float] = None
        self.last_answered_ns: Optional[int] = None
        self.last_answer_s: Optional[float] = None
        self.last_answered_arrival_s: Optional[float] = None
        self.last_own_s: Optional[float] = None
        self._force = False
        self._deferred = False

    def _too_early(self, now_s: float) -> bool:
        return (self.last_answered_arrival_s is not None
                and now_s - self.last_answered_arrival_s < self.DECIMATION_FRACTION * self.period_s)

    def classify(self, stamp_ns: int, pose) -> str:
        """What an own state of ``stamp_ns`` at ``pose`` is, against the last answered one (see
        :data:`NEW` ...): older by more than one period, or of the same stamp at another pose, is
        :data:`REWIND`; of the same stamp and pose :data:`REPEAT`; older by at most a period :data:`OLD`."""
        last = self.last_answered_ns
        if last is None or stamp_ns > last:
            return self.NEW
        if stamp_ns == last:
            same = self.last_answered_pose is not None and np.array_equal(np.asarray(pose, float),
                                                                          self.last_answered_pose)
            return self.REPEAT if same else self.REWIND
        return self.REWIND if (last - stamp_ns) / NS_PER_S > self.period_s else self.OLD

    def own_state(self, stamp_ns: int, now_s: float, pose=None) -> bool:
        """A new own odometry; returns True if it became the pending state (False: already answered)."""
        self.last_own_s = now_s
        if self.last_answered_ns is not None and stamp_ns <= self.last_answered_ns:
            return False  # already answered (a duplicate or an old state)
        self.pending_pose = None if pose is None else np.array(pose, float)
        if self.lockstep:
            self.pending_since_s = now_s
        elif self.pending_ns is None:
            self.pending_since_s = now_s
            self._deferred = self._too_early(now_s)
        elif not self._deferred:
            self._force = True  # the previous one waited for its neighbours: do not wait again
        self.pending_ns = int(stamp_ns)
        return True

    def ready(self, peers: PeerTable, now_s: Optional[float] = None) -> bool:
        """The pending state can be answered now (``now_s``: the time, for a deferred state)."""
        if self.pending_ns is None:
            return False
        if self._deferred:
            if now_s is None or self._too_early(now_s):
                return False
            self._deferred = False
        if self._force:
            return True
        if self.lockstep:
            return not peers.any_lagging(self.pending_ns)
        # the first answer waits for every described neighbour (bounded by the watchdog)
        return not peers.any_lagging(self.pending_ns, self.last_answered_ns)

    @property
    def deferred(self) -> bool:
        """The pending state came too early (decimation) and waits for its time."""
        return self._deferred

    def force(self) -> None:
        """Answer the pending state with what is known, without waiting for its neighbours (the
        state is too old to act on: the answer is a stop, whatever they say)."""
        if self.pending_ns is not None:
            self._force = True

    def overdue(self, now_s: float) -> bool:
        """Realtime watchdog: a state pending for a whole period is answered with what is known."""
        if self.lockstep or self.pending_since_s is None:
            return False
        if now_s - self.pending_since_s >= self.period_s:
            self._force = True
            return True
        return False

    def answered(self, now_s: float) -> int:
        """Mark the pending state answered; returns its stamp."""
        stamp = self.pending_ns
        assert stamp is not None, "answered() without a pending state"
        self.last_answered_ns = stamp
        self.last_answered_pose = self.pending_pose
        self.last_answer_s = now_s
        self.last_answered_arrival_s = self.pending_since_s
        self.pending_ns = None
        self.pending_since_s = None
        self._force = False
        self._deferred = False
        return stamp

    def odometry_stale(self, now_s: float, timeout_s: float) -> bool:
        """Realtime: no own odometry for ``timeout_s`` (never in lockstep, where the simulator waits)."""
        if self.lockstep or self.last_own_s is None:
            return False
        return now_s - self.last_own_s > timeout_s


class LatencyClock:
    """How long after its stamp an own state's command takes effect (realtime; docs/latency.md).

    The age of the state in wall time is ``now - source`` (its publication as DDS stamped it, the
    publisher's system clock). Stamps are simulated time, which runs slower than the wall when the
    simulator is overloaded: the age is scaled by the rate at which stamps advanced against
    publication times over the last :data:`WINDOW_S` or more (at most 1; 1 until measured).
    """

    #: s of publication time over which the stamps' rate is measured.
    WINDOW_S = 1.0

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """A new run: forget the rate."""
        self._ref: Optional[tuple[int, int]] = None
        self._last: Optional[tuple[int, int]] = None
        self.rate = 1.0

    def observe(self, stamp_ns: int, source_ns: int) -> None:
        """An own state of ``stamp_ns`` published at ``source_ns`` (ns, system clock)."""
        if self._ref is None or stamp_ns < self._ref[0] or source_ns < self._ref[1]:
            self._ref = self._last = (stamp_ns, source_ns)
            return
        ds, dw = stamp_ns - self._ref[0], source_ns - self._ref[1]
        if dw >= self.WINDOW_S * NS_PER_S:
            self.rate = min(max(ds / dw, 0.0), 1.0)
            self._ref = self._last
        self._last = (stamp_ns, source_ns)

    def horizon_s(self, source_ns: int, now_ns: int) -> float:
        """The state's age in stamp time (s, >= 0)."""
        return max(now_ns - source_ns, 0) / NS_PER_S * self.rate


class CommandHistory:
    """The commands the agent sent lately, to predict where they took it (docs/latency.md).

    Between the publication of its state and the moment it decides, the agent moved with the
    commands it had sent: the last one sent before the publication, then each later one until
    the next (a Smith predictor: the own part of the delay is known exactly, up to the
    simulator's acceleration limit and tick). ``keep_s``: how long a command is remembered.
    """

    def __init__(self, keep_s: float):
        self.keep_ns = int(keep_s * NS_PER_S)
        self._sent: list[tuple[int, np.ndarray]] = []

    def reset(self) -> None:
        self._sent = []

    def sent(self, now_ns: int, twist_body) -> None:
        """A command ``[vx, vy, omega]`` (body frame) went out at ``now_ns`` (system clock)."""
        self._sent.append((int(now_ns), np.asarray(twist_body, float)))
        # keep the newest one older than the window: it was in effect at the window's start
        cut = now_ns - self.keep_ns
        while len(self._sent) > 1 and self._sent[1][0] <= cut:
            self._sent.pop(0)

    def predict(self, pose, from_ns: int, to_ns: int, rate: float = 1.0, max_s: float = math.inf) -> np.ndarray:
        """``pose`` (3,) at ``from_ns`` moved by the commands in effect until ``to_ns`` (s of wall time
        scaled by ``rate``, the simulated-time rate; at most ``max_s`` of it), each rotated to the
        body's yaw as it turns."""
        if rate > 0.0 and math.isfinite(max_s):
            to_ns = min(to_ns, from_ns + int(max_s / rate * NS_PER_S))
        p = np.asarray(pose, float).reshape(1, 3)
        for k, (t, twist) in enumerate(self._sent):
            end = self._sent[k + 1][0] if k + 1 < len(self._sent) else to_ns
            start, end = max(t, from_ns), min(end, to_ns)
            if end <= start:
                continue
            p = advance_poses(p, body_to_map_twist(twist, p[0, 2]).reshape(1, 3), (end - start) / NS_PER_S * rate)
        return p[0]


@dataclass(frozen=True)
class Decision:
    """A command: ``twist_body`` [vx, vy, omega] (body frame, finite, within limits) and the core's output."""

    twist_body: np.ndarray
    command: Command
    neighbours: tuple = field(default=())
    #: The state was too old to act on (``max_latency_s``): the command is zero, the law did not run.
    too_late: bool = False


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
    target_ns = stamp_ns + min(max(float(horizon_s), 0.0), h_max) * NS_PER_S
    h = np.clip((target_ns - np.asarray(obstacle_stamps_ns, np.int64)) / NS_PER_S, 0.0, h_max)
    moved = advance_poses(obstacles.pose, obstacles.twist, h)
    return obstacles.replace(pose=moved, margin=obstacles.margin + config.latency_margin_speed_m_s * h)


def latency_compensated(config: AgentConfig, stamp_ns: Optional[int], horizon_s: float) -> bool:
    """:func:`decide` compensates a latency of ``horizon_s`` (s) for a state of ``stamp_ns``."""
    return (config.latency_compensation and not config.lockstep and stamp_ns is not None
            and config.latency_threshold_s < horizon_s <= config.max_latency_s)


def too_late(config: AgentConfig, horizon_s: float) -> bool:
    """Realtime: a state answered ``horizon_s`` after its stamp is too old to act on (:func:`decide` stops)."""
    return not config.lockstep and horizon_s > config.max_latency_s


def decide(config: AgentConfig, pose, goal, peers: PeerTable, own: Optional[Bodies] = None,
           stamp_ns: Optional[int] = None, horizon_s: float = 0.0, predicted_pose=None) -> Decision:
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
    """
    pose = np.asarray(pose, float)
    names, obstacles = peers.bodies(stamp_ns)
    if too_late(config, horizon_s):
        return Decision(twist_body=np.zeros(3), command=Command.neutral(np.zeros((1, 3))), neighbours=tuple(names),
                        too_late=True)
    if latency_compensated(config, stamp_ns, horizon_s):
        obstacles = predict(config, obstacles, peers.stamps_ns(names), stamp_ns, horizon_s)
        if predicted_pose is not None:
            pose = np.asarray(predicted_pose, float)
    agent = own_bodies(config, pose) if own is None else own.replace_state(pose=pose.reshape(1, 3))
    visible = np.ones((1, len(names)), bool)
    cmd = compute_twists(agent, np.asarray(goal, float).reshape(1, 3), obstacles, visible, config.params,
                         config.algorithm)
    lim = config.params.limits
    body = map_to_body_twist(cmd.twist[0], pose[2])
    body = clip_twist(body, lim.max_linear_speed, lim.max_angular_speed)
    if not np.all(np.isfinite(body)):
        body = np.zeros(3)
    return Decision(twist_body=body, command=cmd, neighbours=tuple(names))
