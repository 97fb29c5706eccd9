"""How the simulator node steps: it publishes every body's state (the ward state, each odometry,
``/clock``, ``/markers``, ``/tf``; all recorded), takes each agent's command from the one publisher
obeyed (or an allowed operator's), and advances the run in ``realtime`` (every dt of wall time,
:meth:`SimStepping._on_tick`) or ``lockstep`` (once every agent answered, :meth:`SimStepping._on_cmd`).

A concern of :class:`~furniture_sim.node.sim_node.SimNode`, split out of it by concept (a mixin: it
reads the state the node sets up); :class:`~furniture_sim.node.core.SimRun` decides.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.serialization import serialize_message

from furniture_dsm.errors import ConfigError
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.cdr import OdometryWriter, tf_cdr, twist_from_cdr
from furniture_dsm.ros.identity import PARTICIPANT_PREFIX, gid_text
from furniture_dsm.ros.ward_state import ward_state_msg

from .config import ANY_OPERATOR
from .recorder import CLOCK_TOPIC, MARKERS_TOPIC, TF_TOPIC

__all__ = ["SimStepping"]


class SimStepping:
    """The simulator's states out and commands in (a mixin of :class:`~furniture_sim.node.sim_node.SimNode`;
    see the module docstring)."""

    #: (the run's names, their odometries' writer), laid out at the first step of those names.
    _odom_writer: Optional[tuple] = None

    def _publish_state(self) -> None:
        stamp, pose, twist = self.run.state()
        # the ward state first: an agent answers once it has its own state and its neighbours' of that
        # stamp, and the neighbours' are in this one message
        names = self.run.names
        ward = serialize_message(ward_state_msg(stamp, self.run.step_index, names, np.full(len(names), stamp),
                                                pose, twist))
        self._state_ward = ward
        if self.config.ward_state:
            self._ward_pub.publish(ward)
            self.published["ward_state"] += 1
        # serialize first, then publish in a tight loop: the spread of these publications adds to every
        # agent's latency
        writer = self._odometry_writer(names)
        odoms = writer(stamp, pose, twist)  # bytes, as rc.odometry_msg serialized
        self._state_odoms = odoms
        sent_s = {}
        for name, data in zip(self.run.names, odoms):
            self._odom_pub[name].publish(data)
            sent_s[name] = time.monotonic()
        self.published["odom"] += len(odoms)
        self.published["clock"] += 1
        if self.config.ward_state:
            self._record(self.names.ward_state, ward, stamp)
        for name, data in zip(self.run.names, odoms):
            self._record(self.names.agent_topic(name, "odom"), data, stamp)
        clock = serialize_message(rc.clock_msg(stamp))
        self._clock_pub.publish(clock)
        self._record(self.names.topic(CLOCK_TOPIC), clock, stamp)
        if self.run.step_index % self.config.marker_every == 0:
            markers = self._markers.update_cdr(pose, self.run.goals, stamp)  # bytes: as update() serialized
            self._markers_pub.publish(markers)
            self.published["markers"] += 1
            self._record(self.names.topic(MARKERS_TOPIC), markers, stamp)
        tf = tf_cdr(stamp, rc.MAP_FRAME, writer.child_frame_ids, pose)  # as rc.tf_msg
        self._tf_pub.publish(tf)
        self.published["tf"] += 1
        self._record(self.names.topic(TF_TOPIC), tf, stamp)
        self.run.published(time.monotonic(), sent_s)

    def _republish_state(self) -> None:
        """Send the current state again (the ward state and every odometry, as published; not recorded)."""
        if self.config.ward_state:
            self._ward_pub.publish(self._state_ward)
        for name, data in zip(self.run.names, self._state_odoms):
            self._odom_pub[name].publish(data)

    def _odometry_writer(self, names) -> OdometryWriter:
        """The odometries' writer of these bodies (``map`` -> ``<name>/base_link``), laid out once per run's names."""
        names = tuple(names)
        if self._odom_writer is None or self._odom_writer[0] != names:
            self._odom_writer = (names, OdometryWriter(rc.MAP_FRAME, [rc.body_frame(n) for n in names]))
        return self._odom_writer[1]

    def _advance(self, now_s: float) -> None:
        reason = self.run.step(now_s)
        self._last_progress_s = now_s
        if reason is not None:
            self._finish(reason)
        else:
            self._publish_state()

    def _ward_subscribers(self) -> int:
        """Subscriptions of the ward state (the relay's when this node does not publish it; 0 if none)."""
        if self.config.ward_state:
            return self._ward_pub.get_subscription_count()
        return self.count_subscribers(self.names.ward_state)

    def _ward_readers(self, names) -> int:
        """How many of the agents ``names`` read the ward state: all of them while its subscriptions are
        at least as many (one per agent, as agents in processes of their own hold them), else those whose
        announced cmd_vel publisher belongs to a DDS participant (a process: the GID's first
        :data:`PARTICIPANT_PREFIX` bytes) that holds a ward-state subscription (a container's agents
        share one, furniture_dsm.ros.peers)."""
        names = list(names)
        if self._ward_subscribers() >= len(names):
            return len(names)
        readers = {bytes(i.endpoint_gid)[:PARTICIPANT_PREFIX]
                   for i in self.get_subscriptions_info_by_topic(self.names.ward_state)}
        gids = (self.cmd_sources.bound(self.names.agent_topic(n, "cmd_vel")) for n in names)
        return sum(g is not None and bytes(g)[:PARTICIPANT_PREFIX] in readers for g in gids)

    def _on_tick(self) -> None:
        now = time.monotonic()
        if self.done is None:
            self._take_commands()
            if self._hold(now):  # the start: the clock waits for every agent's first answer
                return
            self._tick_times.append(now)
            self._advance(now)

    def _take_commands(self) -> int:
        """Realtime: take every command that has arrived before stepping (returns how many).

        The executor hands the simulator its commands one callback at a time, behind the ticks: a
        simulator that falls behind (200 beds on 2 cores) stepped several times on the commands of
        states long past while the new ones waited in its queue, and a bed turned for half a second
        on one answer (docs/scale.md, "An overlap at 200 beds"). Taken here, a command that arrived
        before the step is the one the step applies."""
        return sum(sub.deliver_waiting() for sub in list(self._cmd_subs.values()))

    def _on_cmd(self, name: str, data: bytes, gid: bytes) -> None:
        topic = self.names.agent_topic(name, "cmd_vel")
        now = time.monotonic()
        agent = self.cmd_sources.bound(topic)
        operator = gid != agent and self._operator_allowed(topic, gid)
        if gid != agent and not operator:
            if name in self.descriptions.names() and gid in self._claimed_cmd(name):
                self._held.setdefault(name, {})[gid] = data  # from an agent not taken yet: obeyed once taken
            who = self._node_of(topic, gid)
            self._count(self._ignored, topic, gid)
            if self.started_s is not None:
                self.run.stats[name].ignored += 1
            self._warn(f"{topic}: ignored", f"ignoring a command on {topic} from {who}: only {name}'s agent "
                       f"(cmd_vel publisher {gid_text(agent) if agent else 'not announced yet'}) drives {name}"
                       + ("" if self.config.allow_teleop else " (allow_teleop is empty)"))
            return
        if not operator:
            self.cmd_sources.heard(topic, now)
        try:
            fast = twist_from_cdr(data)  # a Twist's 52 bytes, read at their offsets (N per step)
            twist = np.array(fast) if fast is not None else rc.decode(data, "cmd_vel", Twist, topic, rc.twist_body)
        except ConfigError as exc:
            self._reject(f"{topic}: {exc.field}", f"dropping command: {exc}")
            return
        # a command after the run ended (an agent's stop) is recorded 1 ns after the run's last state, so
        # that replay takes the answer to that state as its twist, not the stop
        self._record(topic, data, None if self.done is None else self.run.stamp_ns + 1)
        if not operator:
            self._cmd_received[(name, gid)] = self._cmd_received.get((name, gid), 0) + 1
        if self.started_s is None or self.done is not None:
            return
        st = self.run.stats[name]
        before = (st.non_finite, st.clipped_speed)
        if operator:
            self.run.operate(name, twist, now)
            answered = False
        else:
            answered = self.run.receive(name, twist, now)
        if st.non_finite > before[0]:
            self._warn(f"{topic}: non_finite", f"{topic}: non-finite command {twist.tolist()}: applied as zero")
        elif st.clipped_speed > before[1]:
            lim = self.config.limits
            self._warn(f"{topic}: clipped", f"{topic}: command {np.round(twist, 3).tolist()} beyond the limits "
                       f"({lim.max_linear_speed:g} m/s, {lim.max_angular_speed:g} rad/s): clipped")
        if answered and self.config.lockstep:
            self._advance(now)

    def _operator_allowed(self, topic: str, gid: bytes) -> bool:
        """``gid`` may drive the body of ``topic`` (``allow_teleop``: any publisher, or its node is named)."""
        allowed = self.config.allow_teleop
        if not allowed:
            return False
        if ANY_OPERATOR in allowed:
            return True
        if self._operators.get(gid) is None:  # the graph may learn of a new publisher after its first message
            self._operators[gid] = self.graph.node_of(topic, gid)
        return self._operators[gid] in allowed

    def _on_goal(self, name: str, data: bytes) -> None:
        topic = self.names.agent_topic(name, "goal")
        try:
            goal = rc.decode(data, "goal", PoseStamped, topic, lambda m: rc.goal_from_pose_stamped(m, topic))
        except ConfigError as exc:
            self._reject(f"{exc.source}: {exc.field}", f"ignoring goal: {exc}")
            return
        self._record(topic, data)
        self.run.set_goal(name, goal)
