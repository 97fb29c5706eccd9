"""What an agent node knows of the walls: ``/ward/walls`` from its state source (issue 26).

The state source (the simulator) publishes the ward's walls once, latched (:mod:`.walls`). An agent
takes them only from that node, as it takes the ward state: a walls message of any other publisher
is ignored, warned about and counted (``foreign_walls``), and one whose publisher the graph has not
named yet is held and looked at again at every discovery period (a latched sample comes once). While
the state source publishes walls the agent has not taken yet, it does not answer (its first command
waits, as it waits for its neighbours' descriptions): a command that ignores a wall could drive into
it. A state source that publishes no walls (a scene without walls: the simulator then has no walls
publisher at all; ``ward_relay``; a test's) means a ward without walls.
"""

from __future__ import annotations

from typing import Optional

from furniture_msgs.msg import Walls

from ..errors import ConfigError
from ..law.walls import NO_WALLS, PackedWalls, pack_walls
from . import convert as rc
from .identity import gid_text
from .qos import LATCHED_SUBSCRIPTION_QOS
from .walls import WALLS_TOPIC, walls_from_msg

__all__ = ["AgentWalls"]


class AgentWalls:
    """The agent's walls (a mixin of :class:`~furniture_dsm.ros.agent_node.AgentNode`; see the module)."""

    #: The walls the law avoids (packed once; none until the state source's arrive).
    walls: PackedWalls = NO_WALLS
    _walls_taken: bool = False
    _walls_held: Optional[tuple] = None
    #: Until when (node clock, s) the graph is asked at every answer whether the state source publishes
    #: walls; None: from the next answer on, for one discovery period.
    _walls_live_until_s: Optional[float] = None
    #: The graph's last answer after that period (asked again every discovery period, :meth:`_retry_walls`).
    _walls_expected: bool = False

    def _wire_walls(self) -> None:
        """Subscribe to the walls (latched; the callback gets the raw message and its publisher)."""
        self._identify(Walls, self.names.topic(WALLS_TOPIC), self._on_walls, LATCHED_SUBSCRIPTION_QOS)

    def _on_walls(self, data: bytes, gid: bytes) -> None:
        """A walls message (the subscription's callback): :meth:`_take_walls`, then the pending answer."""
        if self._take_walls(data, gid) and self.responder.pending_ns is not None:
            self._try_answer()

    def _take_walls(self, data: bytes, gid: bytes) -> bool:
        """Take a walls message from the state source (True); hold it while its publisher is unnamed,
        ignore (and count) a stranger's, drop a bad one (False). Never answers (it is called from the
        answer's own check, :meth:`_walls_pending`)."""
        topic = self.names.topic(WALLS_TOPIC)
        node = self.graph.node_of(topic, gid)
        if node is None:  # the graph names a publisher a little after its first (latched) sample
            self._walls_held = (data, gid)
            self.stats["unverified"] += 1
            return False
        self._walls_held = None
        if node != self.config.state_source:
            self._foreign(topic, gid, "walls", f"only {self.config.state_source}'s are taken (parameter "
                                                     "state_source)")
            return False
        try:
            inputs = self.config.params.inputs
            walls = rc.decode(data, "walls", Walls, topic, lambda m: walls_from_msg(m, topic, inputs))
        except ConfigError as exc:
            self._warn(f"{topic}: {exc.field}", f"dropping the walls: {exc}")
            return False
        self.walls = pack_walls(walls)
        changed = self._walls_taken
        self._walls_taken = True
        self.stats["walls"] = len(walls)
        self.get_logger().info(f"walls {'changed' if changed else 'taken'}: {len(walls)} from {node} "
                               f"(publisher {gid_text(gid)})")
        return True

    def _retry_walls(self, per_scan: bool = True) -> None:
        """Look again at a walls message held for its publisher's name, and ask the graph again whether
        the state source publishes walls (every discovery period; ``per_scan``: as at the topic list's last
        scan, else now)."""
        if self._walls_held is not None:
            self._take_walls(*self._walls_held)
        if not self._walls_taken:
            self._walls_expected = self._state_source_has_walls(per_scan)

    def _state_source_has_walls(self, per_scan: bool = False) -> bool:
        return self.config.state_source in self.graph.publisher_nodes(self.names.topic(WALLS_TOPIC), per_scan)

    def _forget_walls_answer(self) -> None:
        """A new run (or state source): ask the graph at every answer again, for one discovery period."""
        self._walls_live_until_s = None

    def _walls_pending(self) -> bool:
        """The state source publishes walls this agent has not taken yet: do not answer yet.

        The graph is asked at every answer during the first discovery period of a run (it names the
        state source's walls publisher about when its first odometry arrives, and a command that
        ignores a wall could drive into it), then once per discovery period (:meth:`_retry_walls`): a
        graph query costs about 100 us at 100 beds, on every answer of a ward without walls
        (docs/scale.md)."""
        if self._walls_taken:
            return False
        now = self._now_s()
        if self._walls_live_until_s is None:
            self._walls_live_until_s = now + self.config.discovery_period_s
        if now <= self._walls_live_until_s:
            self._retry_walls(per_scan=False)
        return self._walls_expected and not self._walls_taken
