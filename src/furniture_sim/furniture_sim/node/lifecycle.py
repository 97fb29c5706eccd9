"""The run's life in the simulator node: its start once every agent is up (:mod:`.start_gate`; refused
when another node publishes a body's odometry), the watch while it runs (wall-time limit, a lockstep
state sent again when an answer is missing), and its end (``/furniture_sim/run`` says why, the agents'
last commands are waited for, the bag is closed and the trajectory and statistics written).

A concern of :class:`~furniture_sim.node.sim_node.SimNode`, split out of it by concept (a mixin: it
reads the state the node sets up).
"""

from __future__ import annotations

import json
import time

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from furniture_dsm.ros.graph import UNKNOWN_NODE
from furniture_dsm.ros.run_status import RUNNING, ended_text

from ..outputs import atomic_write
from .start_gate import START, STARTUP_TIMEOUT

__all__ = ["SimLifecycle", "READY_POLL_S", "REFUSED", "STALL_REPUBLISH_S", "STALL_WARN_S"]

#: How often the start condition is checked while waiting for the agents (s).
READY_POLL_S = 0.05
#: Why a run never started (exit status 2): another node publishes a body's odometry, or an agent
#: describes another body than the scenario's (:attr:`SimNode.refusal` says which).
REFUSED = "refused"
#: Lockstep: republish the current state when not every agent answered it within this (s of wall time).
STALL_REPUBLISH_S = 2.0
#: Lockstep: at most one warning about the agents that have not answered per this period (s).
STALL_WARN_S = 5.0


class SimLifecycle:
    """The run's start, watch and end (a mixin of :class:`~furniture_sim.node.sim_node.SimNode`; see the
    module docstring)."""

    def not_ready(self) -> list[str]:
        """What the start still waits for (empty: every agent is up and subscribed)."""
        return self.gate.missing()

    def _check_ready(self) -> None:
        if self.started_s is not None or self.done is not None:
            return
        decision = self.gate.poll(time.monotonic(), self.config.startup_timeout_s)
        if decision == START:
            self._refuse_odometry_intruders()
            if self.done is None:
                self._start()
        elif decision == STARTUP_TIMEOUT:
            self.get_logger().error(f"agents did not come up within {self.config.startup_timeout_s:g} s: "
                                    f"{'; '.join(self.not_ready())}")
            self._finish(STARTUP_TIMEOUT)

    def _refuse(self, why: str) -> None:
        """End before the start, for ``why`` (one line; main() prints it and exits 2)."""
        self.refusal = why
        self.get_logger().error(why)
        self._finish(REFUSED)

    def _refuse_odometry_intruders(self) -> bool:
        """Refuse the run (exit 2, one line) if another node publishes a body's odometry; True if refused.
        Asked at the start. The middleware may discover a node that was there before only later (seen:
        0.9 s after a start 1 s after this node), or not name its node for a long time (seen: over 100 s):
        then, as for one that appears during the run, the agents ignore it (they act only on odometry of
        their state source's, a node the graph names) and the simulator polices it."""
        foreign = self._odometry_intruders()
        if not foreign:
            return False
        self._refuse(f"{foreign[0]}: another node publishes this body's odometry (only this simulator may: the "
                     "agents would be steered by it); refusing to start"
                     + (f" ({len(foreign) - 1} more such topics)" if len(foreign) > 1 else ""))
        return True

    def _odometry_intruders(self) -> list[str]:
        """``/<name>/odom: node, ...`` for every body whose odometry another named node than this one
        publishes (a publisher the graph has not named yet is not counted: see the caller)."""
        me, out = self.graph.own_name, []
        for name in self.run.names:
            topic = self.names.agent_topic(name, "odom")
            nodes = {n for n in self.graph.publisher_nodes(topic) if UNKNOWN_NODE not in n} - {me}
            if nodes:
                out.append(f"{topic}: {', '.join(sorted(nodes))}")
        return out

    def _start(self) -> None:
        self.destroy_timer(self._ready_timer)
        self.started_s = time.monotonic()
        self._last_progress_s = self.started_s
        self.get_logger().info(f"every agent is up: {self.config.mode} run starts")
        self._say_run(RUNNING)
        self._publish_state()
        if not self.config.lockstep:
            if self.config.start_hold_s > 0.0:
                self._hold_until_s = self.started_s + self.config.start_hold_s
            self._tick_timer = self.create_timer(self.config.scenario.dt, self._on_tick)

    def holding(self) -> bool:
        """Realtime: the clock is held at state 0 until every agent answered it (``start_hold_s``)."""
        return self._hold_until_s is not None

    def _hold(self, now_s: float) -> bool:
        """Realtime, before the first step: True while the clock is held at state 0 (sent again now).

        Every agent's first answer is its dearest (cold caches, every neighbour described and laid out,
        the middleware's first deliveries): at 200 beds on two cores the first seconds' states were
        answered 1.3-3.4 s late, with the commands applied open-loop meanwhile, and one run overlapped
        there (docs/scale.md). Held, nothing moves until every agent has answered once; state 0 goes
        out again every tick (its odometry keeps the agents' watchdogs fed; an agent answers a state
        once, docs/latency.md), not recorded again. Released when every controlled agent answered, or
        after ``start_hold_s`` (said, naming who did not)."""
        if self._hold_until_s is None:
            return False
        waiting = self.run.waiting_for()
        if waiting and now_s < self._hold_until_s:
            self._republish_state()
            return True
        self._hold_until_s = None
        self.start_hold_s = now_s - self.started_s
        if waiting:
            self.get_logger().warning(f"{len(waiting)} agent(s) did not answer state 0 within "
                                      f"{self.config.start_hold_s:g} s: the clock runs without their answers "
                                      f"({', '.join(waiting[:10])}{' ...' if len(waiting) > 10 else ''})")
        else:
            self.get_logger().info(f"every agent answered state 0 ({self.start_hold_s:.2f} s): the clock runs")
        return False

    def _watch(self) -> None:
        now = time.monotonic()
        if self.done is not None:
            return
        self._review_claims()
        self.find_ghosts()
        if self.started_s is None:
            return
        if self.graph.new_scan():
            self.check_publishers()
        if self.config.timeout_s and now - self.started_s > self.config.timeout_s:
            self.get_logger().warning(f"timeout: {self.config.timeout_s:g} s of wall time")
            self._finish("timeout")
        elif self.config.lockstep and now - self._last_progress_s > STALL_REPUBLISH_S:
            # an agent that (re)started after the state went out never saw it, or an answer was lost
            # (sent before this node matched its publisher): send the state again; an agent that
            # answered it answers again with the same command (counted as a duplicate); not recorded twice
            self._republish_state()
            if now - self._last_warning_s > STALL_WARN_S:
                self.get_logger().warning(f"step {self.run.step_index}: still waiting for "
                                          f"{', '.join(self.run.waiting_for())}")
                self._last_warning_s = now

    def _finish(self, reason: str) -> None:
        if self.done is not None:
            return
        self.run.stop(reason)
        self.done = self.run.stopped_by
        self.ended_s = time.monotonic()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.get_logger().info(self.summary())
        if self.started_s is not None:
            self._say_run(ended_text(self.done))
            self._drain_timer = self.create_timer(READY_POLL_S, lambda: None)  # wakes the executor's done check
        else:
            self._drained = True

    def _say_run(self, text: str) -> None:
        """/furniture_sim/run (latched, recorded): ``running`` or ``ended: <reason>`` (run_status)."""
        msg = String(data=text)
        self._run_pub.publish(msg)
        self._record(self.names.run, serialize_message(msg), None if self.started_s is not None else 0)

    def drained(self) -> bool:
        """The run has ended and every live agent's commands of the run are in (as many received from its
        cmd_vel publisher as its /diagnostics says it sent), or ``end_drain_s`` has passed (said once,
        naming the agents missing). An agent whose cmd_vel publisher left the graph is not waited for."""
        if self._drained or self.done is None:
            return self._drained
        missing = []
        for name in self.run.controlled:
            topic = self.names.agent_topic(name, "cmd_vel")
            gid = self.cmd_sources.bound(topic)
            if gid is None or gid not in self.graph.publisher_gids(topic):
                continue
            want = self._run_commands.get(name)
            if want is None or self._cmd_received.get((name, gid), 0) < want:
                missing.append(name)
        if missing and time.monotonic() - self.ended_s < self.config.end_drain_s:
            return False
        if missing:
            self.get_logger().warning(f"the run ended {self.config.end_drain_s:g} s ago and {', '.join(missing)} "
                                      "did not confirm their commands: the bag may lack their last ones")
        self._drained = True
        return True

    def close(self) -> None:
        """End the run if needed, close the bag, write the trajectory and statistics (idempotent)."""
        if self._closed:
            return
        self._closed = True
        run = getattr(self, "run", None)
        if run is not None and self.done is None:
            self._finish("shutdown" if self.started_s is not None else "startup_abandoned")
        if self.recorder is not None:
            self.recorder.close()
        if run is None:
            return
        if self.config.trajectory_file and run.rows:
            run.trajectory().save(self.config.trajectory_file)
        if self.config.stats_file:  # through a temporary removed on every path (outputs.atomic_output)
            atomic_write(self.config.stats_file, json.dumps(self.timing(), indent=2, allow_nan=True))
