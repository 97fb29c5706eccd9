"""How an agent node answers: once it has its own state and its neighbours' of that stamp, it decides
(:func:`furniture_dsm.agent.decision.decide`) and sends one command on ``/<name>/cmd_vel``.

A concern of :class:`~furniture_dsm.ros.agent_node.AgentNode`, split out of it by concept (a mixin:
it reads the state the node sets up). :meth:`AgentAnswering._try_answer` answers the pending state
when the responder says it may (realtime: after reading the inbox; a state answered too late is
answered with zero, docs/latency.md); the watchdog (:meth:`AgentAnswering._on_watchdog`) forces an
overdue answer and stops the body when the odometry stops; :meth:`AgentAnswering.stop_command` is
the zero command at shutdown.
"""

from __future__ import annotations

import time
import traceback
from typing import Optional

import numpy as np
import rclpy.duration

from ..agent.config import DESCRIPTION_MIN_PERIOD_S
from ..agent.decision import Decision, decide, latency_compensated, too_late
from .cdr import twist_cdr

__all__ = ["AgentAnswering"]

#: The answer while a body of the ward state is not described (:meth:`AgentAnswering._unknown_neighbours`).
_STANDING_STILL = Decision(np.zeros(3), np.zeros(3), False, False, float("inf"), False, ())


class AgentAnswering:
    """The agent's decisions and commands (a mixin of :class:`~furniture_dsm.ros.agent_node.AgentNode`;
    see the module docstring)."""

    def _state_age(self, now_ns: int) -> tuple[float, Optional[float]]:
        """Realtime: ``(horizon_s, age_s)`` of the own state answered now (stamp time, wall time);
        ``(0, None)`` in lockstep or before any own state."""
        if self.config.lockstep or self._own_source_ns is None:
            return 0.0, None
        return self.latency.horizon_s(self._own_source_ns, now_ns), max(now_ns - self._own_source_ns, 0) / 1e9

    def _try_answer(self) -> None:
        if self._run_ended is not None:  # nothing is answered once the simulator ended the run
            if self._retry is not None:
                self._retry.cancel()
            return
        if self.responder.pending_ns is not None and too_late(self.config, self._state_age(time.time_ns())[0]):
            # the answer will be a stop whatever the neighbours say: do not read them (an overloaded
            # machine needs its CPU to catch up) and do not wait for them
            self.responder.force()
        elif self._inbox is not None:
            pending = self.responder.pending_ns
            if pending is None or pending != self._drained_for_ns:
                self._drain_descriptions()  # looking again for the same state: only the ward state can change
                self._drained_for_ns = pending
            self._inbox.drain(self._ward_state)
        if not self._ready_to_answer():
            return
        stamp = self.responder.pending_ns
        priority = self.urgency.priority
        if priority != float(self._own.priority[0]):  # yield-hdsm: it changes at every answer of a stalled agent
            self._own = self._own.replace(priority=[priority])
        self._maybe_publish_priority(priority, stamp)
        now_ns = time.time_ns()
        horizon, age = self._state_age(now_ns)
        compensated = latency_compensated(self.config, stamp, horizon)
        if age is not None:
            self.stats["horizon_max_s"] = max(self.stats["horizon_max_s"], horizon)
            self.stats["horizon_sum_s"] += horizon
            self.stats["compensated"] += compensated
        try:
            predicted = None
            if compensated:
                predicted = self.sent.predict(self._pose, self._own_source_ns, now_ns, self.latency.rate,
                                              self.config.max_latency_s)
            goal = self.operator.goal(self._pose, self._goal, self.config.params, self._now_s())
            if self._unknown_neighbours():
                decision = _STANDING_STILL
            else:
                decision = decide(self.config, self._pose, goal, self.peers, self._own, stamp, horizon, predicted,
                                  self.walls)
            twist = decision.twist_body
            if decision.bad_input:  # never a silent stop: every door checks the same bounds first
                self.stats["bad_input"] += 1
                self._say("bad input", "stopped by the law's input check: a neighbour's state or description is "
                                       f"outside params.inputs (neighbours: {', '.join(decision.neighbours)})")
            if decision.too_late:
                self.stats["too_late"] += 1
                self._say("too late", f"own odometry {horizon:.2f} s old when answered (> max_latency_s "
                                      f"{self.config.max_latency_s:g} s: is the machine overloaded, or the "
                                      "publisher's clock behind this one?): stopping")
        except Exception:  # noqa: BLE001 - a robot that cannot decide stops, and says why
            self.stats["errors"] += 1
            self.get_logger().error(f"cannot compute a command, stopping:\n{traceback.format_exc()}",
                                    throttle_duration_sec=5.0)
            decision, twist = None, np.zeros(3)
        self._publish_command(twist)
        self.sent.sent(time.time_ns(), twist)
        self._last_twist = np.array(twist, float)
        self._answer_subscribers = self._cmd_pub.get_subscription_count()
        now = self._now_s()
        arrival_s = self.responder.pending_since_s
        self.responder.answered(now)
        if self._retry is not None:
            self._retry.cancel()
        self.health.answered(None if arrival_s is None else now - arrival_s,
                             emergency_stop=decision is not None and decision.emergency_stop,
                             error=decision is None, neighbours=() if decision is None else decision.neighbours,
                             state_age_s=age, compensated=compensated,
                             too_late=decision is not None and decision.too_late,
                             bad_input=decision is not None and decision.bad_input)
        self.stats["answers"] += 1
        if self.peers.stale:
            self.stats["stale_answers"] += 1
        self.urgency.update(stamp, self._pose, self._goal)
        self.last_decision = decision

    def _unknown_neighbours(self) -> bool:
        """True while the ward state holds a body not described yet: the answer is then zero.

        Its shape is unknown, so the law cannot avoid it, and a realtime answer is forced after a period
        even while the responder waits for it (the simulator does not wait): at a start of 30 beds in
        containers, an agent that had 7 of its 29 neighbours' descriptions when the run started (the
        other 22 came 2 s later) drove into one of them (-0.57 m, docs/scale.md). Said when it begins
        and when it ends (INFO: a start whose descriptions come late is no fault), counted as
        ``undescribed_stops``."""
        unknown = self.peers.undescribed()
        if unknown != self._unknown_said:
            if unknown:
                self.get_logger().info(f"standing still: {len(unknown)} bodies of the ward state not described "
                                       f"yet ({', '.join(unknown[:5])}{' ...' if len(unknown) > 5 else ''})")
            else:
                self.get_logger().info("every body of the ward state is described: moving")
            self._unknown_said = unknown
        if unknown:
            self.stats["undescribed_stops"] += 1
        return bool(unknown)

    def _ready_to_answer(self) -> bool:
        """A state is pending and everything its answer needs is here: (lockstep) its ward state, the own
        pose and goal, the neighbours the responder waits for, the state source's walls. If not, look
        again shortly (the retry timer), or stop looking when nothing is pending."""
        pending = self.responder.pending_ns
        ward_behind = (self.config.lockstep and pending is not None
                       and (self._last_ward is None or self._last_ward.stamp_ns < pending))
        if not (ward_behind  # lockstep: the neighbours of this state come in its ward state, published with it
                or self._pose is None or self._goal is None or not self.responder.ready(self.peers, self._now_s())
                or self._walls_pending()):
            return True
        if self._retry is not None:
            if self.responder.pending_ns is None:
                self._retry.cancel()
            elif self._retry.is_canceled():
                self._retry.reset()  # look again shortly: the neighbours' states of this stamp are on their way
        return False

    def _maybe_publish_priority(self, priority: float, stamp_ns: int) -> None:
        """yield-hdsm: republish the description when the effective priority changed, at most every
        DESCRIPTION_MIN_PERIOD_S of stamp time (a return to the base priority goes out at once)."""
        if priority == self._published_priority:
            return
        last = self._description_stamp_ns
        if (last is not None and priority != self.config.priority
                and stamp_ns - last < DESCRIPTION_MIN_PERIOD_S * 1e9):
            return
        self._description_stamp_ns = stamp_ns
        self._publish_description(priority, footprint=False)

    def _publish_command(self, twist) -> None:
        """Send ``twist`` (body frame) on /<name>/cmd_vel and count it (``published``; ``run_commands``
        for the run under way). Written as CDR bytes (:func:`~furniture_dsm.ros.cdr.twist_cdr`): every period,
        without a message object."""
        self._cmd_pub.publish(twist_cdr(twist))
        self.stats["published"] += 1
        self.stats["run_commands"] += 1

    def _repeat_answer(self) -> None:
        """The state answered last came again: a lockstep simulator republishes a state it has no
        answer to. If a subscriber matched the command publisher after the answer went out, the answer
        may never have reached it (volatile: a simulator that matched late has not got it): send the same
        command again. Otherwise do not (the simulator has it; a command carries no stamp, so a second
        copy arriving after the step could be taken as the answer to the next state)."""
        self.stats["repeated"] += 1
        subscribers = self._cmd_pub.get_subscription_count()
        if (self._last_twist is not None and self.config.lockstep and subscribers > self._answer_subscribers
                and self._run_ended is None):
            self._publish_command(self._last_twist)
            self._answer_subscribers = subscribers
            self.stats["resent"] += 1

    def _on_watchdog(self) -> None:
        now = self._now_s()
        last_own = self.responder.last_own_s
        if last_own is None or now - last_own >= self.config.period_s:
            self.drain_peers()  # the neighbours' states are at most a period old even without own states
        if self.responder.overdue(now):
            self.stats["forced"] += 1
            self._try_answer()
        elif self.responder.deferred:
            self._try_answer()
        elif not self._stopped and self._odometry_stale(now):
            self._publish_command(np.zeros(3))
            self.sent.sent(time.time_ns(), np.zeros(3))
            self.stats["watchdog_stops"] += 1
            self._stopped = True
            self.get_logger().warning(f"no odometry for {self.config.odom_timeout_s:g} s: stopping")

    def _odometry_stale(self, now_s: float) -> bool:
        """Realtime: no own odometry for ``odom_timeout_s``, counting what waits in the subscription's
        queue. An executor busy for longer than the timeout (a container's agents' first answers at 200
        beds) runs its timers before the messages it queued meanwhile: judged on what it had taken,
        188 of 200 agents stopped in a start whose odometry came every tick (docs/scale.md)."""
        if not self.responder.odometry_stale(now_s, self.config.odom_timeout_s):
            return False
        self._own_odom.deliver_waiting()  # (may answer the state it brings, as its callback would)
        return self.responder.odometry_stale(self._now_s(), self.config.odom_timeout_s)

    def drain_peers(self) -> int:
        """Realtime: record every neighbour odometry waiting in the inbox (e.g. before the counters
        are reported); returns how many."""
        return 0 if self._inbox is None else self._inbox.drain(self._ward_state)

    def stop_command(self, timeout_s: float = 0.5) -> None:
        """Command zero (the node is shutting down: a bed without its controller stands still) and
        wait up to ``timeout_s`` for the simulator to acknowledge it."""
        try:
            self._publish_command(np.zeros(3))
        except Exception as exc:  # noqa: BLE001 - shutting down: the simulator's timeout covers the rest
            self.get_logger().warning(f"zero command at shutdown failed: {exc}")
            return
        if timeout_s > 0.0:
            self.wait_stop_acknowledged(timeout_s)

    def wait_stop_acknowledged(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the simulator to acknowledge the commands sent."""
        try:
            self._cmd_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=timeout_s))
        except Exception as exc:  # noqa: BLE001 - shutting down: the simulator's timeout covers the rest
            self.get_logger().warning(f"zero command at shutdown failed: {exc}")
