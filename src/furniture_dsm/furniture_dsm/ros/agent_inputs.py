"""What an agent node hears: its own odometry, the ward state, its goal, an operator's twist and the
end of the run.

A concern of :class:`~furniture_dsm.ros.agent_node.AgentNode`, split out of it by concept (a mixin:
it reads the state the node sets up). Every message is checked at the door (size, fields, the law's
input bounds: a bad one is dropped, counted and warned) and, where it matters, taken from its one
publisher (:class:`~furniture_dsm.ros.agent_trust.AgentTrust`):

- the own odometry (:meth:`AgentInputs._on_own_odom`) is the state answered; a clock that goes back
  or a new publisher is a new run (:meth:`AgentInputs._restart`);
- the ward state (:meth:`AgentInputs._ward_state`) holds the neighbours' states: a described
  neighbour's is recorded in the peer table;
- ``/<name>/goal``, ``/<name>/operator/cmd_vel`` (shared control, from the allowed operators) and
  ``/furniture_sim/run`` (the simulator says the run ended: the agent stops on purpose).
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from std_msgs.msg import String

from ..agent.operator import ANY_OPERATOR
from ..agent.responder import Responder
from ..errors import ConfigError
from ..law.inputs import check_state
from ..sources import REBOUND
from . import convert as rc
from .identity import gid_text
from .odometry import OdometryReader
from .run_status import parse_run
from .ward_state import shared_ward_state

__all__ = ["AgentInputs", "OPERATOR_TOPIC"]

#: Where an operator steers the agent (shared control, parameter ``operators``): ``/<name>/operator/cmd_vel``.
OPERATOR_TOPIC = "operator/cmd_vel"


class AgentInputs:
    """The agent's subscriptions' callbacks (a mixin of :class:`~furniture_dsm.ros.agent_node.AgentNode`;
    see the module docstring)."""

    def _odometry(self, name: str, data: bytes, gid: bytes) -> Optional[tuple]:
        """The agent's own odometry, checked and from its one publisher: ``(stamp, pose, twist, rebound)``,
        or None (dropped: too large, bad, or from a foreign publisher)."""
        topic = self.names.agent_topic(name, "odom")
        try:
            rc.check_size(data, "odom", topic)
            if self._odom_reader is None:
                self._odom_reader = OdometryReader(name, topic)
            stamp, pose, twist = self._odom_reader(data)
            check_state(pose, twist, self.config.params.inputs, topic)  # the law's bounds, at the door
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"dropping odometry: {exc}")
            return None
        verdict = self._from_state_source(topic, gid, "odometry", self.config.own_odom_source)
        if verdict is None:
            return None
        return stamp, pose, twist, verdict == REBOUND

    def _on_own_odom(self, data: bytes, gid: bytes, source_ns: int) -> None:
        got = self._odometry(self.agent_name, data, gid)
        if got is None:
            return
        stamp, pose, _, rebound = got
        self.stats["odom"] += 1
        kind = self.responder.classify(stamp, pose)
        if rebound:
            self._restart(stamp, f"its odometry now comes from another publisher ({gid_text(gid)}): "
                                 "a restarted simulator")
        elif kind == Responder.REWIND:
            last = self.responder.last_answered_ns
            self._restart(stamp, f"its clock went back from {last / 1e9:.3f} s to {stamp / 1e9:.3f} s")
        elif kind == Responder.REPEAT:
            self.responder.repeated(self._now_s())
            self._repeat_answer()
            return
        elif kind == Responder.OLD:
            self.stats["duplicates"] += 1  # an older state than the one answered: keep the pose
            return
        elif self._run_ended is not None:
            return  # a state of the run that ended, taken after the simulator said so: not answered
        self.stats["last_stamp_ns"] = max(self.stats["last_stamp_ns"], stamp)
        self._pose, self._own_source_ns = pose, source_ns
        self.latency.observe(stamp, source_ns)
        if self._stopped:
            self.get_logger().info("odometry is back: resuming")
        self._stopped = False
        if self._goal is None:
            self._set_goal(pose.copy())  # no goal given: hold this place (and yield)
        if self.responder.own_state(stamp, self._now_s(), pose):
            self._try_answer()
            if self.responder.deferred:
                self.stats["deferred"] += 1
        else:
            self.stats["duplicates"] += 1

    def _restart(self, stamp_ns: int, why: str) -> None:
        """A new run (the simulator restarted, the clock went back): forget the old one's states,
        progress and answers, and take this state as its first."""
        self.stats["restarts"] += 1
        forgotten = self.peers.rewind(stamp_ns)
        self.responder.reset()
        self.urgency.reset()
        self.latency.reset()
        self.sent.reset()
        self._last_twist = None
        self._drained_for_ns = None
        self._last_ward = None
        self._run_ended = None
        self._forget_walls_answer()
        self.stats["run_commands"] = 0
        self.stats["last_stamp_ns"] = stamp_ns
        if self._goal_held:
            self._goal = None  # hold the first pose of the new run
        self.get_logger().warning(
            f"restart: {why}; starting over from {stamp_ns / 1e9:.3f} s (answers, urgency and "
            f"{len(forgotten)} neighbour states of the old run forgotten)")

    def _on_ward_state(self, data: bytes, gid: bytes) -> None:
        """Lockstep: a ward state, one callback per message."""
        if self._ward_state(data, gid) and self.responder.pending_ns is not None:
            self._try_answer()

    def _ward_state(self, data: bytes, gid: bytes) -> bool:
        """Read a ward state (every body's state at one tick) and record the described neighbours' states;
        False if it was dropped (too large, malformed, foreign). A body outside the law's input bounds is
        dropped alone, with its name and field."""
        topic = self.names.ward_state
        # who sent it first (a GID lookup): a foreign publisher's ward states are not even parsed
        verdict = self._from_state_source(topic, gid, "the ward state")
        if verdict is None:
            return False
        try:
            ward = shared_ward_state(data, self.config.params.inputs, topic)  # parsed once per container
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"dropping the ward state: {exc}")
            return False
        self.stats["ward_states"] += 1
        for name, exc in ward.dropped:
            if name != self.agent_name:
                self._warn(f"{topic}: {exc.field}", f"dropping {name}'s state: {exc}")
        if verdict == REBOUND:
            self.get_logger().info(f"the ward state now comes from another publisher ({gid_text(gid)})")
        self._last_ward = ward
        if ward.names is not self._ward_names_seen:  # a ward's names tuple is shared from tick to tick
            self._ward_names_seen = ward.names
            names = frozenset(ward.names)
            if names != self._ward_names:
                self._ward_names = names
                for other in sorted(set(self.peers.names()) | (names - {self.agent_name})):
                    self._expect_states(other)
        if verdict == REBOUND:  # the states of the old publisher go: the new one's are taken whatever their stamps
            for name in ward.names:
                self.peers.clear_state(name)
        # the own state comes from the own odometry; an undescribed body is not a neighbour yet
        taken, older = self.peers.observe_ward(ward.names, ward.stamps_ns, ward.pose, ward.twist,
                                               exclude=self.agent_name)
        self.stats["peer_odom"] += taken
        self.stats["out_of_order"] += older
        return True

    def _observe(self, name: str, ward, i: int, rebound: bool = False) -> None:
        """Record body ``i`` of ward state ``ward`` as neighbour ``name``'s state."""
        if rebound:
            self.peers.clear_state(name)
        if self.peers.observe(name, int(ward.stamps_ns[i]), ward.pose[i], ward.twist[i]):
            self.stats["peer_odom"] += 1
        elif not rebound:
            self.stats["out_of_order"] += 1

    def _set_goal(self, goal: np.ndarray) -> None:
        self._goal = goal
        self.urgency.reset()

    def _on_goal(self, data: bytes) -> None:
        topic = self.names.agent_topic(self.agent_name, "goal")
        try:
            goal = rc.decode(data, "goal", PoseStamped, topic, lambda m: rc.goal_from_pose_stamped(m, topic))
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"ignoring goal: {exc}")
            return
        self._goal_held = False
        self._set_goal(goal)
        self.get_logger().info(f"new goal {np.round(self._goal, 3).tolist()}")

    def _on_operator(self, data: bytes, gid: bytes) -> None:
        """Shared control (:mod:`furniture_dsm.agent.operator`): a twist of an allowed operator steers."""
        topic = self.names.agent_topic(self.agent_name, OPERATOR_TOPIC)
        node = self.graph.node_of(topic, gid)
        if node is None and ANY_OPERATOR not in self.config.operators:
            self.stats["unverified"] += 1  # the graph names a new publisher a little after its first message
            return
        if ANY_OPERATOR not in self.config.operators and node not in self.config.operators:
            self._foreign(topic, gid, "an operator's twist", f"operators are {', '.join(self.config.operators)}")
            return
        try:
            twist = rc.decode(data, "cmd_vel", Twist, topic, rc.twist_body)
            if not np.all(np.isfinite(twist)):
                raise ConfigError(topic, "twist", f"must be finite, got {twist.tolist()}")
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"ignoring operator command: {exc}")
            return
        self.stats["operator_commands"] += 1
        if self.operator.command(twist, node or "an operator", self._now_s()):
            self.get_logger().info(f"shared control: operator {node or gid_text(gid)} steers {self.agent_name} "
                                   f"(the law keeps the margins; back to the goal after "
                                   f"{self.config.operator_timeout_s:g} s of silence)")

    def _on_run(self, data: bytes, gid: bytes) -> None:
        """/furniture_sim/run from the simulator (the node publishing this agent's odometry): once it
        says the run ended, stop on purpose: one zero command, nothing answered any more, and the count
        of this run's commands in /diagnostics at once (the simulator waits for them before it closes
        its bag; :mod:`.run_status`)."""
        odom_topic = self.names.agent_topic(self.agent_name, "odom")
        odom = self.odom_sources.bound(odom_topic)
        node = self.graph.node_of(self.names.run, gid)
        if odom is None or node is None or node != self.graph.node_of(odom_topic, odom):
            return  # not this agent's simulator (or no run of it yet): nothing to stop
        try:
            ended = rc.decode(data, "run", String, self.names.run, lambda m: parse_run(m.data))
        except (ConfigError, ValueError) as exc:
            self._warn(f"{self.names.run}: data", f"ignoring {self.names.run}: {exc}")
            return
        if ended is None or self._run_ended is not None:
            return
        self._run_ended = ended
        self._publish_command(np.zeros(3))
        self.sent.sent(time.time_ns(), np.zeros(3))
        self._last_twist = np.zeros(3)
        self._stopped = True
        self.get_logger().info(f"the run ended ({ended}): stopped after {self.stats['run_commands']} commands")
        self._publish_diagnostics()
