"""What an agent node reports: its counters, throttled warnings and ``/diagnostics``.

A concern of :class:`~furniture_dsm.ros.agent_node.AgentNode`, split out of it by concept (a mixin:
it reads the state the node sets up). :func:`new_stats` is the table of counters (``agent.stats``);
:meth:`AgentReports._warn` and :meth:`AgentReports._say` warn at most once per kind per
:data:`WARNING_PERIOD_S`; :meth:`AgentReports._publish_diagnostics` sends the agent's health
(:mod:`furniture_dsm.agent.health`) once per :data:`~furniture_dsm.ros.diagnostics.DIAGNOSTICS_PERIOD_S`;
:meth:`AgentReports.stats_line` is the line logged at exit.
"""

from __future__ import annotations

from ..errors import bounded
from .diagnostics import diagnostic_array

__all__ = ["AgentReports", "new_stats", "WARNING_PERIOD_S"]

#: At most one warning per kind of bad input (topic and field) per this period (s).
WARNING_PERIOD_S = 5.0


def new_stats() -> dict:
    """The agent's counters, for tests and diagnostics, all zero: ``rejected`` counts dropped bad messages
    by ``topic: field``; ``foreign`` messages ignored because another publisher than the one the topic is
    taken from sent them, by topic; ``published`` every cmd_vel sent (answers, repeated answers and
    watchdog stops); ``restarts``: new runs (a clock that went back, a new simulator)."""
    return {"answers": 0, "odom": 0, "peer_odom": 0, "duplicates": 0, "deferred": 0, "forced": 0,
            "errors": 0, "published": 0, "watchdog_stops": 0, "out_of_order": 0, "stale_answers": 0,
            "descriptions": 0, "rejected": {}, "foreign": {}, "repeated": 0, "resent": 0, "restarts": 0,
            "cmd_vel_publishers_max": 0, "odom_publishers_max": 0, "ward_state_publishers_max": 0,
            "last_stamp_ns": -1, "horizon_max_s": 0.0, "compensated": 0,
            "horizon_sum_s": 0.0, "too_late": 0, "run_commands": 0, "unverified": 0,
            "bad_input": 0, "operator_commands": 0, "ward_states": 0, "description_repeats": 0,
            "walls": 0, "undescribed_stops": 0}


class AgentReports:
    """The agent's warnings, ``/diagnostics`` and counter line (a mixin of
    :class:`~furniture_dsm.ros.agent_node.AgentNode`)."""

    def _warn(self, key: str, text: str) -> None:
        """A throttled warning about bad input (one per ``key`` per WARNING_PERIOD_S), counted;
        its text bounded (:func:`furniture_dsm.errors.bounded`)."""
        rejected = self.stats["rejected"]
        rejected[key] = rejected.get(key, 0) + 1
        self._say(key, text)

    def _say(self, key: str, text: str) -> None:
        held = self._throttle(key, self._now_s())
        if held is not None:
            self.get_logger().warning(bounded(text) + (f" ({held} more like it in the last {WARNING_PERIOD_S:g} s)"
                                                       if held else ""))

    def _publish_diagnostics(self) -> None:
        """/diagnostics: this agent's health over the last period (:mod:`furniture_dsm.agent.health`)."""
        last_own = self.responder.last_own_s
        status = self.health.report(odometry_age_s=None if last_own is None else self._now_s() - last_own,
                                    watchdog_stopped=self._stopped, stale=self.peers.stale,
                                    priority=self.urgency.priority, base_priority=self.config.priority,
                                    rejected=self.stats["rejected"], foreign=self.stats["foreign"],
                                    restarts=self.stats["restarts"], run_ended=self._run_ended,
                                    run_commands=self.stats["run_commands"],
                                    operator=self.operator.node if self.operator.steering(self._now_s()) else None,
                                    operator_commands=self.stats["operator_commands"])
        self._diagnostics_pub.publish(diagnostic_array([status], self.get_clock().now().nanoseconds))

    def stats_line(self) -> str:
        """One line of counters (``key=value``), logged at exit; scripts/load_test.py parses it."""
        st = self.stats
        rejected = sum(st["rejected"].values())
        foreign = sum(st["foreign"].values())
        return (f"stats: published={st['published']} answers={st['answers']} odom={st['odom']} "
                f"peer_odom={st['peer_odom']} rejected={rejected} foreign={foreign} restarts={st['restarts']} "
                f"watchdog_stops={st['watchdog_stops']} errors={st['errors']} descriptions={st['descriptions']} "
                f"last_stamp_ns={st['last_stamp_ns']} horizon_max_s={st['horizon_max_s']:.3f} "
                f"compensated={st['compensated']} horizon_mean_s={st['horizon_sum_s'] / max(st['answers'], 1):.3f} "
                f"too_late={st['too_late']}")
