"""Whom an agent node believes: the graph's agents, the publishers it takes each topic from, and the
neighbours' descriptions it accepts.

A concern of :class:`~furniture_dsm.ros.agent_node.AgentNode`, split out of it by concept (a mixin:
it reads the state the node sets up):

- the graph (:meth:`AgentTrust._discover`, every discovery period): the neighbours followed are the
  agents the ROS graph shows (a ``/<x>/description`` with a publisher) or that the ward state still
  holds; more than one publisher on the own cmd_vel, odometry or the ward state is reported
  (:meth:`AgentTrust._check_publishers`);
- the state source (:meth:`AgentTrust._from_state_source`): the own odometry and the ward state are
  taken from the publisher of the node ``state_source`` (``odom_source``) names, one publisher at a
  time (:mod:`furniture_dsm.sources`); any other's messages are foreign: ignored, counted, warned;
- the descriptions (:meth:`AgentTrust._on_shared_description`, :meth:`AgentTrust._settle`): each
  neighbour's is taken from one verified publisher (:meth:`AgentTrust._verified`: its agent node
  ``/<name>/agent`` announcing a cmd_vel publisher the graph shows for it, the state source, or the
  one node publishing its odometry).
"""

from __future__ import annotations

from typing import Optional

from ..errors import ConfigError
from ..sources import FOREIGN
from .identity import gid_text
from .peers import shared_description

__all__ = ["AgentTrust", "NEIGHBOUR_LOG_PERIOD_S"]

#: At most one "neighbour X: ..." line per this many seconds (s); the others are counted in it.
NEIGHBOUR_LOG_PERIOD_S = 1.0


class AgentTrust:
    """The agent's view of the graph and of who may say what (a mixin of
    :class:`~furniture_dsm.ros.agent_node.AgentNode`; see the module docstring)."""

    def _foreign(self, topic: str, gid: bytes, what: str, why: Optional[str] = None,
                 count_as: Optional[str] = None) -> None:
        """A message of ``topic`` from another publisher than the one it is taken from: ignored, counted (under
        ``count_as``, default the topic), warned (``why``: the reason, default: the topic is taken from another
        publisher)."""
        foreign = self.stats["foreign"]
        counted = count_as or topic
        foreign[counted] = foreign.get(counted, 0) + 1
        key = f"{counted}: foreign"
        if self._throttle.would_say(key, self._now_s()):
            node = self.graph.node_of(topic, gid) or "a node the graph does not know yet"
            bound = self.odom_sources.bound(topic) or self.descriptions.table.bound(topic)
            why = why or f"it is taken from {self.graph.node_of(topic, bound) or 'its first publisher'}"
            self._say(key, f"ignoring {what} on {topic} from {node} (publisher {gid_text(gid)}): {why}")

    def _from_state_source(self, topic: str, gid: bytes, what: str, source: Optional[str] = None) -> Optional[str]:
        """Whether a message of ``topic`` (the own odometry, the ward state) comes from the publisher of
        node ``source`` (default: the state source): the :mod:`furniture_dsm.sources` verdict, or None
        (dropped: foreign, or from a publisher the graph has not named yet)."""
        source = source or self.config.state_source
        if gid != self.odom_sources.bound(topic):  # a publisher not taken yet: is it the source?
            node = self.graph.node_of(topic, gid)
            if node is None:  # the graph has not named it yet (a few ms after its first message): not yet
                self.stats["unverified"] += 1
                return None
            if node != source:
                field = "odom_source" if source != self.config.state_source else "state_source"
                self._foreign(topic, gid, what, f"only {source}'s are acted on (parameter {field})")
                return None
        verdict = self.odom_sources.check(topic, gid, self._now_s(), lambda: self.graph.publisher_gids(topic))
        if verdict == FOREIGN:
            self._foreign(topic, gid, what)
            return None
        return verdict

    def _description_key(self, name: str) -> str:
        """How ``name``'s description is named in tables, counters and warnings: ``/ward/descriptions[name]``
        (``<ward>/ward/descriptions[name]`` in a pushed ward)."""
        return f"{self.names.ward_descriptions}[{name}]"

    def _on_shared_description(self, data: bytes, gid: bytes) -> None:
        """A description on /ward/descriptions: whose it is says its header.frame_id; whether its publisher
        may say so, :meth:`_settle` (the same check as for a description of its own topic)."""
        topic = self.names.ward_descriptions
        try:  # parsed once for the agents of a container (the same bytes)
            name, desc = shared_description(data, topic, self.config.params.inputs)
        except ConfigError as exc:
            self._warn(f"{exc.source}: {exc.field}", f"ignoring description: {exc}")
            return
        if name == self.agent_name:
            return  # its own (or a stranger's claim to be it: the simulator polices its cmd_vel)
        self.descriptions.add(name, gid, desc)
        if name in self._followed:  # else settled when the graph shows it (_discover)
            self._settle(name, arrived=gid)

    def _verified(self, name: str, gid: bytes) -> bool:
        """The publisher ``gid`` of ``name``'s description is who it should be: the node the convention
        gives ``name``'s agent (``/<name>/agent``), announcing a cmd_vel publisher the graph shows for
        that node; the state source (the simulator speaks for the bodies nobody controls); or the one
        node that publishes ``/<name>/odom`` (e.g. a person tracker beside the relay). Unknown to the
        graph yet: not verified, and not taken (:meth:`_settle`)."""
        node = self.graph.node_of(self.names.ward_descriptions, gid)
        if node is None:
            return False
        desc = self.descriptions.get(name, gid)
        if (node == self.names.agent_node(name) and desc.cmd_vel_gid
                and self.graph.node_of(self.names.agent_topic(name, "cmd_vel"), desc.cmd_vel_gid) == node):
            return True
        if node == self.config.state_source:
            return True
        return set(self.graph.publishers(self.names.agent_topic(name, "odom")).values()) == {node}

    def _settle(self, name: str, arrived: Optional[bytes] = None) -> None:
        """Take ``name``'s description from the verified publisher :func:`furniture_dsm.sources.choose`
        picks among those heard; the one that just ``arrived``, if another, is foreign (ignored, counted,
        warned). Never from an unverified one: until the graph names a verified publisher the neighbour
        stays undescribed (settled again at every discovery period), and a first answer waits for it."""
        topic, key = self.names.ward_descriptions, self._description_key(name)
        now = self._now_s()
        chosen, bound, verified = self.descriptions.settle(
            name, key, now, lambda g: self._verified(name, g),
            lambda: self.descriptions.table.replaceable(key, now, lambda: self.graph.publisher_gids(topic)),
            unverified=False)
        if chosen is None:
            self.stats["unverified"] += 1
            return
        if chosen != bound and bound is not None:
            self.get_logger().warning(
                f"neighbour {name}: its description is now taken from {self.graph.node_of(topic, chosen)} "
                f"({'verified' if verified else 'the previous publisher is gone'}), not from "
                f"{self.graph.node_of(topic, bound) or gid_text(bound)}")
        if arrived is not None and arrived != chosen:
            self._foreign(topic, arrived, f"a description of {name}",
                          f"{name}'s is taken from {self.graph.node_of(topic, chosen) or 'its first publisher'}", key)
            if chosen == bound:
                return
        desc = self.descriptions.get(name, chosen)
        self._expect_states(name)
        try:
            changed = self.peers.describe(name, desc.footprint, desc.priority, key,
                                          replace=chosen != bound and bound is not None)
        except ConfigError as exc:
            self._warn(f"{key}: {exc.field}", f"ignoring description: {exc}")
            return
        if changed:
            # throttled here, before rclpy's logger: every call of it, held back or not, inspects the stack
            # to find its caller (a millisecond; 10 agents of a container hearing 100 neighbours: seconds)
            held = self._neighbour_log("described", self._now_s())
            if held is not None:
                self.get_logger().info(f"neighbour {name}: {desc.footprint.kind}, margin {desc.footprint.margin:g} m, "
                                       f"priority {desc.priority:g}"
                                       + (f" ({held} more neighbours described in the last "
                                          f"{NEIGHBOUR_LOG_PERIOD_S:g} s)" if held else ""))
        ward = self._last_ward
        if ward is not None and self.peers.get(name).pose is None and name in ward.names:
            self._observe(name, ward, ward.names.index(name))  # its state came before its description
        if self.responder.pending_ns is not None and not self._describing:
            self._try_answer()

    def _expect_states(self, name: str) -> None:
        """Tell the peer table whether ``name`` sends states: it is in the last ward state (or none has come
        yet): a described body the ward state does not hold (a stranger's description) is not waited for."""
        self.peers.expect_states(name, self._ward_names is None or name in self._ward_names)

    def _discover(self) -> None:
        """Follow the agents of the ROS graph.

        An agent appears with a ``/<x>/description`` topic that has a publisher. It leaves when
        neither its description nor its odometry has a publisher any more: a body whose agent
        process died but whose odometry is still reported is still there, and still avoided.
        """
        self._drain_descriptions()  # first: a neighbour that just appeared may have described itself already
        self._retry_walls()
        alive = self.graph.agents(known=self._followed, exclude=self.agent_name, publishing=self._publishing)
        for other in sorted(self._followed - alive):
            self._followed.discard(other)
            self.descriptions.forget(other, self._description_key(other))
            if self.peers.forget(other):
                self.get_logger().info(f"neighbour {other} left")
        for other in sorted(alive - self._followed):
            self._followed.add(other)
            for gid in self.descriptions.gids(other):  # what it (and anyone else) said before the graph showed it
                self._settle(other, arrived=gid)
        for other in self.descriptions.unsettled():
            # descriptions from several publishers, or from one not verified yet (the graph learns
            # node names late): settled again, e.g. a stranger's before the agent's, or a restarted agent
            if other in self._followed:
                self._settle(other)
        for other in self.peers.stateless():  # an odometry publisher may have come or gone since
            self._expect_states(other)
        if self.graph.new_scan():
            self._check_publishers()
        if self.responder.pending_ns is not None:
            self._try_answer()

    def _drain_descriptions(self) -> None:
        """Realtime: take the neighbours' descriptions waiting in the inbox; the caller answers after."""
        if self._inbox is None:
            return
        self._describing = True
        try:
            self._inbox.drain_descriptions(self._on_shared_description)
        finally:
            self._describing = False

    def _publishing(self, name: str) -> Optional[bool]:
        """True if the last ward state holds a followed neighbour (a body whose agent died is still there,
        and still avoided); None (ask the graph) otherwise."""
        in_ward = name in self._followed and self._ward_names is not None and name in self._ward_names
        return True if in_ward else None

    def _check_publishers(self) -> None:
        """Report more than one publisher on the own cmd_vel (another node drives this body), odom or the
        ward state."""
        n = self.agent_name
        for topic, key, owner in ((self.names.agent_topic(n, "cmd_vel"), "cmd_vel_publishers_max", self.graph.own_name),
                                  (self.names.agent_topic(n, "odom"), "odom_publishers_max", None),
                                  (self.names.ward_state, "ward_state_publishers_max", self.config.state_source)):
            # the ward state's publishers as at this scan: asked once for the agents of a container
            warning = self.graph.police(topic, owner, per_scan=topic == self.names.ward_state)
            self.stats[key] = self.graph.publishers_max[topic]
            if warning is not None:
                self._say(f"{topic}: publishers", warning)  # misuse, reported; not a message dropped
