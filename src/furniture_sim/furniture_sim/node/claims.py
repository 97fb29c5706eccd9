"""Who each body's agent is, as the simulator node decides it: the descriptions it hears (recorded
once each), the one it takes per controlled body and the cmd_vel publisher that one announces, the
outside descriptions it flags, the bodies not in the scenario that announce themselves (ghosts), and
the graph's publishers it polices.

A concern of :class:`~furniture_sim.node.sim_node.SimNode`, split out of it by concept (a mixin: it
reads the state the node sets up). The first agent that describes ``<name>`` is its agent
(:meth:`SimClaims._settle`, :func:`furniture_dsm.sources.choose`: a verified one first,
:meth:`SimClaims._verified`: node ``/<name>/agent`` announcing a cmd_vel publisher of its own); another
description is an outside one unless the agent it would replace is gone (:meth:`SimClaims._replaceable`).
"""

from __future__ import annotations

import time
from typing import Optional

from furniture_msgs.msg import AgentDescription
from geometry_msgs.msg import PolygonStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from furniture_dsm.errors import ConfigError
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.graph import UNKNOWN_NODE
from furniture_dsm.ros.identity import gid_text
from furniture_dsm.ros.qos import LATCHED_SUBSCRIPTION_QOS, ODOM_SUBSCRIPTION_QOS

from .config import ANY_OPERATOR

__all__ = ["SimClaims"]


class SimClaims:
    """The simulator's claims of agents, ghosts and publisher policing (a mixin of
    :class:`~furniture_sim.node.sim_node.SimNode`; see the module docstring)."""

    def _on_footprint(self, topic: str, data: bytes) -> None:
        try:
            rc.check_size(data, "footprint", topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"dropping footprint: {exc}")
            return
        self._record(topic, data, 0 if self.started_s is None else None)

    def _on_description(self, name: str, data: bytes, gid: bytes) -> None:
        topic = self.names.agent_topic(name, "description")
        try:
            rc.check_size(data, "description", topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"agent {name}: {exc}")
            return
        seen = self._recorded_descriptions.setdefault(topic, {})
        if seen.get(bytes(gid)) != data:  # an agent repeats its description until the start: recorded once
            seen[bytes(gid)] = bytes(data)
            self._record(topic, data, 0 if self.started_s is None else None)
        try:
            desc = rc.description_from_msg(deserialize_message(data, AgentDescription), name, topic,
                                           self.config.params.inputs)
            if not desc.cmd_vel_gid:
                raise ConfigError(topic, "cmd_vel_publisher_gid", "empty: the agent of a controlled body must "
                                  "announce its cmd_vel publisher; ignored")
        except Exception as exc:  # noqa: BLE001 - bad or malformed: the sender's fault
            bound = self.descriptions.table.bound(topic)
            if bound is not None and gid != bound:  # not even a description: from a stranger, while the agent runs
                self._outside_description(name, gid, bound)
            elif isinstance(exc, ConfigError):
                self._reject(f"{exc.source}: {exc.field}", f"agent {name}: {exc}")
            else:
                self._reject(f"{topic}: malformed", f"agent {name}: {topic}: malformed ({type(exc).__name__})")
            return
        self.descriptions.add(name, gid, desc)
        self._settle(name, arrived=gid)

    def _verified(self, name: str, gid: bytes) -> bool:
        """The description publisher ``gid`` is ``name``'s agent as the graph tells it: node
        ``/<name>/agent``, announcing a cmd_vel publisher of that same node."""
        node = self.graph.node_of(self.names.agent_topic(name, "description"), gid)
        cmd = self.descriptions.get(name, gid).cmd_vel_gid
        return (node == self.names.agent_node(name)
                and self.graph.node_of(self.names.agent_topic(name, "cmd_vel"), cmd) == node)

    def _settle(self, name: str, arrived: Optional[bytes] = None) -> None:
        """Decide who ``name``'s agent is among the publishers of its description
        (:func:`furniture_dsm.sources.choose`: a verified one first; a running agent is replaced only
        once it is gone, :meth:`_replaceable`); its announced cmd_vel publisher is the one obeyed. A
        description that just ``arrived`` from another publisher is an outside one: flagged, ignored."""
        topic, cmd_topic = self.names.agent_topic(name, "description"), self.names.agent_topic(name, "cmd_vel")
        now = time.monotonic()
        silent_s = self.cmd_sources.silent_s(cmd_topic, now)
        chosen, bound, verified = self.descriptions.settle(name, topic, now, lambda g: self._verified(name, g),
                                                           lambda: self._replaceable(name, now))
        if chosen is None:
            return
        if chosen != bound:
            old_cmd = self.cmd_sources.bound(cmd_topic)
            desc = self.descriptions.get(name, chosen)
            cmd_gid = desc.cmd_vel_gid
            if old_cmd != cmd_gid:
                self.cmd_sources.bind(cmd_topic, cmd_gid, now)
                if old_cmd is not None:
                    why = (f"verified: node {self.names.agent_node(name)}"
                           if verified and bound is not None and not self._verified(name, bound)
                           else f"the old one's {gid_text(old_cmd)} silent {silent_s:.1f} s or gone from the graph")
                    self.get_logger().warning(f"agent {name}: its commands now come from {gid_text(cmd_gid)} "
                                              f"({self._node_of(topic, chosen)}; {why})")
            body = self.config.scenario.agent(name).footprint
            if desc.footprint != body and self.started_s is None and self.done is None:
                # one body, one geometry: the neighbours would avoid the described one, this simulator
                # would move the scenario's
                self._refuse(f"{topic}: footprint: agent {name} describes {desc.footprint.describe()}, the scenario "
                             f"{body.describe()}: refusing to start (start the agent with the scenario's geometry)")
                return
            if desc.footprint != body:
                self._reject(f"{topic}: footprint", f"agent {name} describes its footprint unlike the "
                             f"scenario ({desc.footprint}); the simulation keeps the scenario's")
            held = self._held.pop(name, {}).get(cmd_gid)
            if held is not None and self.config.lockstep:
                self._on_cmd(name, held, cmd_gid)  # its answer to the state it got before it was taken
        if arrived is not None and arrived != chosen:
            self._outside_description(name, arrived, chosen)

    def _outside_description(self, name: str, gid: bytes, agent: bytes) -> None:
        """A description of ``name`` from ``gid`` while ``agent`` is its agent: flagged (counted, warned), ignored."""
        topic = self.names.agent_topic(name, "description")
        self._count(self._outside, topic, gid)
        self._warn(f"{topic}: outside", f"outside description of {name} from {self._node_of(topic, gid)}: flagged "
                   f"and ignored ({name}'s agent is {self._node_of(topic, agent)})")

    def _replaceable(self, name: str, now_s: float) -> bool:
        """``name``'s agent may be replaced: its cmd_vel publisher left the graph, or (once the run has
        started) it has been silent for ``source_timeout_s``."""
        topic = self.names.agent_topic(name, "cmd_vel")
        timeout = self.config.source_timeout_s if self.started_s is not None else float("inf")
        return self.cmd_sources.replaceable(topic, now_s, lambda: self.graph.publisher_gids(topic), timeout)

    def _review_claims(self) -> None:
        """Agents described by several publishers, or by one not verified yet (the graph learns node
        names late): settled again (a stranger's description before the agent's, a restarted agent)."""
        for name in self.descriptions.unsettled():
            self._settle(name)

    def _claimed_cmd(self, name: str) -> set:
        """The cmd_vel publishers announced by every description of ``name`` heard."""
        topic = self.names.agent_topic(name, "description")
        out = set()
        for gid in self.descriptions.gids(name):
            out.add(self.descriptions.get(name, gid).cmd_vel_gid)
        out.discard(self.cmd_sources.bound(self.names.agent_topic(name, "cmd_vel")))
        del topic
        return out

    def find_ghosts(self) -> None:
        """Every ``/<x>/description`` of the description type with a publisher, for an ``x`` not in the
        scenario, is a body the agents avoid that the simulator does not simulate: flagged (ERROR in
        /diagnostics), recorded (its description, footprint and odometry) and reported."""
        for topic, types in self.graph.topics.get(self):
            x = self.names.agent_of_topic(topic, "description")
            if x is None or x in self.run.index or rc.DESCRIPTION_TYPE not in types:
                continue
            nodes = self.graph.publisher_nodes(topic)
            named = {p for p in nodes if UNKNOWN_NODE not in p}  # the graph names an endpoint's node late
            if x in self.ghosts:
                self.ghosts[x]["publishers"] = sorted(set(self.ghosts[x]["publishers"]) | named)
            elif nodes:
                self._follow_ghost(x, sorted(named))

    def _follow_ghost(self, name: str, publishers: list) -> None:
        ghost = {"publishers": publishers, "description": 0, "footprint": 0, "odom": 0}
        self.ghosts[name] = ghost
        if self.recorder is not None:
            self.recorder.add_body(name)
        for kind, msg_type, qos in (("description", AgentDescription, LATCHED_SUBSCRIPTION_QOS),
                                    ("footprint", PolygonStamped, LATCHED_SUBSCRIPTION_QOS),
                                    ("odom", Odometry, ODOM_SUBSCRIPTION_QOS)):
            topic = self.names.agent_topic(name, kind)
            self.create_subscription(msg_type, topic, lambda d, t=topic, k=kind: self._on_ghost(name, t, k, d), qos,
                                     raw=True)
        topic = self.names.agent_topic(name, "description")
        self._warn(f"{topic}: not in the scenario",
                     f"a body not in the scenario announces itself: {topic} from "
                     f"{', '.join(publishers) or 'a node the graph does not name yet'}; "
                     "the agents avoid it, the simulator does not move it; flagged and recorded")

    def _on_ghost(self, name: str, topic: str, kind: str, data: bytes) -> None:
        try:
            rc.check_size(data, kind, topic)
        except ConfigError as exc:
            self._reject(f"{topic}: size", f"dropping a message of a body not in the scenario: {exc}")
            return
        self.ghosts[name][kind] += 1
        self._record(topic, data, 0 if self.started_s is None else None)

    def check_publishers(self) -> None:
        """Misuse on the graph: a cmd_vel with more than one publisher (someone else tries to drive the
        body; its commands are ignored, see :meth:`_on_cmd`), an odometry with a publisher other than
        this simulator (spoofed states; the ward state too), a description or footprint of a body from another node than
        its agent (or, for a body nobody controls, this simulator). Counted and warned."""
        me = self.graph.own_name
        topics = []
        for n in self.run.names:
            if n in self.run.controlled:
                cmd, desc = self.names.agent_topic(n, "cmd_vel"), self.names.agent_topic(n, "description")
                agent = (self.graph.node_of(desc, self.descriptions.table.bound(desc) or b"")
                         or self.names.agent_node(n))
                topics += [(cmd, agent), (desc, agent), (self.names.agent_topic(n, "footprint"), agent)]
            else:
                topics += [(self.names.agent_topic(n, "description"), me),
                           (self.names.agent_topic(n, "footprint"), me)]
            topics.append((self.names.agent_topic(n, "odom"), me))
        if self.config.ward_state:
            topics.append((self.names.ward_state, me))  # spoofed ward states: the agents ignore them; the run says so
        operators = set(self.config.allow_teleop)
        for topic, owner in topics:
            allowed = ()
            if operators and topic.endswith("/cmd_vel"):  # an allowed operator is no intruder: said once, INFO
                nodes = set(self.graph.publisher_nodes(topic)) - {owner}
                allowed = nodes if ANY_OPERATOR in operators else nodes & operators
                for node in sorted(allowed - self._operators_said.get(topic, set())):
                    self.get_logger().info(f"operator {node} publishes on {topic} (allowed: its commands replace the "
                                           "agent's while they come, raw control)")
                    self._operators_said.setdefault(topic, set()).add(node)
            warning = self.graph.police(topic, owner, allowed=allowed)
            if warning is not None:
                self._warn(f"{topic}: publishers", warning)
